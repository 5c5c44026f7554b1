"""Issue 16.1: the Python side of commit acknowledgements against schemas/ (the spec)."""

import json
import pathlib
import struct
import sys
import unittest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "python"))

from tessera_worker import config as cfg  # noqa: E402
from tessera_worker.acks import ACK_COMMITTED, ACK_DUPLICATE, ACK_REFUSED, _Unacked, decode_acks  # noqa: E402

ACKS = json.loads((ROOT / "schemas" / "prediction-message.json").read_text())["transport"]["acks"]


def offset(part: str, name: str) -> int:
    return next(f["offset"] for f in ACKS[part] if f["name"] == name)


def message(instance: int, entries) -> bytes:
    """Bytes laid out from the spec's offsets alone (not from the module under test)."""
    buf = bytearray(ACKS["header_size"] + len(entries) * ACKS["entry_size"])
    struct.pack_into("<I", buf, offset("header", "magic"), int.from_bytes(ACKS["magic"].encode(), "little"))
    struct.pack_into("<H", buf, offset("header", "version"), ACKS["version"])
    struct.pack_into("<I", buf, offset("header", "entry_count"), len(entries))
    struct.pack_into("<Q", buf, offset("header", "instance"), instance)
    for i, (origin, first, worker, count, status) in enumerate(entries):
        base = ACKS["header_size"] + i * ACKS["entry_size"]
        struct.pack_into("<QQ", buf, base + offset("entry", "origin"), origin & (2**64 - 1), origin >> 64)
        struct.pack_into("<Q", buf, base + offset("entry", "first_sequence"), first)
        struct.pack_into("<I", buf, base + offset("entry", "worker_id"), worker)
        struct.pack_into("<I", buf, base + offset("entry", "count"), count)
        struct.pack_into("<B", buf, base + offset("entry", "status"), status)
    return bytes(buf)


class AckWireFormat(unittest.TestCase):
    def test_constants_match_the_spec(self):
        self.assertEqual((cfg.ACK_HEADER_LEN, cfg.ACK_ENTRY_LEN, cfg.ACK_MAX_ENTRIES),
                         (ACKS["header_size"], ACKS["entry_size"], ACKS["max_entries"]))
        self.assertEqual(cfg.EVENT_COMMIT_REQUESTED, ACKS["commit_requested_event"])
        o = cfg.TransportConfig().service_options()
        self.assertEqual(o["ack_service_name"], ACKS["name"].replace("<service>", "tessera"))
        self.assertEqual(o["ack_max_slice_len"], ACKS["initial_max_slice_len"])
        self.assertTrue(o["ack_enable_safe_overflow"])

    def test_a_message_decodes_as_laid_out(self):
        origin = (3 << 64) | 99
        data = message(0xABC, [(origin, 10, 4, 5, ACK_COMMITTED), (7, 0, 1, 1, ACK_REFUSED)])
        self.assertEqual(decode_acks(data), (0xABC, [(origin, 10, 4, 5, 1), (7, 0, 1, 1, 3)]))
        self.assertEqual(decode_acks(message(5, [])), (5, []), "a heartbeat")
        with self.assertRaises(ValueError):
            decode_acks(data[:40])
        with self.assertRaises(ValueError):
            decode_acks(b"XXXX" + data[4:])


class UnackedBuffer(unittest.TestCase):
    def test_any_sequence_a_scene_was_sent_under_settles_it_once_and_bytes_are_bounded(self):
        u = _Unacked(limit=2 * (100 + 192))
        a = u.insert(b"h", 10, b"x" * 100)
        b = u.insert(b"h", 11, b"y" * 100)
        self.assertFalse(u.fits(1))
        u.sent(a, 0, 7)
        u.sent(b, 1, 7)
        u.sent(a, 2, 9)  # resent to a new instance under a new number
        self.assertEqual(u.new_instance(9), 1, "only b was last sent to another instance")
        u.ack(0, 1, ACK_COMMITTED)
        u.ack(2, 1, ACK_DUPLICATE)  # a late ack of the resend finds nothing left
        u.ack(1, 1, ACK_REFUSED)
        self.assertEqual((u.committed, u.duplicates, u.refused, u.bytes), (1, 0, 1, 0))
        self.assertEqual(u.refused_scenes, ["scene 11 (sequence 1)"])
        self.assertTrue(u.fits(10**9), "an empty buffer takes any scene")

    def test_the_oldest_wait_is_the_age_of_the_oldest_unsettled_scene(self):
        u = _Unacked(limit=1 << 20)
        self.assertEqual(u.oldest_wait(100.0), 0.0, "none waits")
        a = u.insert(b"h", 1, b"x")
        b = u.insert(b"h", 2, b"y")
        u.entries[a]["kept"], u.entries[b]["kept"] = 10.0, 11.0
        self.assertEqual(u.oldest_wait(12.5), 2.5)
        u.sent(a, 0, 1)
        u.ack(0, 1, ACK_COMMITTED)
        self.assertEqual(u.oldest_wait(12.5), 1.5, "the next oldest once the first is settled")
        self.assertEqual(u.oldest_wait(10.0), 0.0, "never negative")


class IdleCommitRequests(unittest.TestCase):
    """wait_acked asks for a commit only once the oldest unacknowledged scene has waited 1 s
    (5 s with other publishers), then at most every 500 ms: the Rust publisher's rule
    (crates/transport/src/acked.rs), with the constants of schemas/transport.md rule 4."""

    def publisher(self, publishers):
        from types import SimpleNamespace

        from tessera_worker.publisher import ScenePublisher

        p = ScenePublisher.__new__(ScenePublisher)
        p._service = SimpleNamespace(dynamic_config=SimpleNamespace(number_of_publishers=publishers))
        p._acks = _Unacked(limit=1 << 20)
        p._last_request = 0.0
        p.requests = []
        p._request_commit = lambda every: p.requests.append(every)
        return p

    def test_alone_it_asks_after_one_second(self):
        p = self.publisher(1)
        i = p._acks.insert(b"h", 1, b"x")
        kept = p._acks.entries[i]["kept"]
        p._request_when_idle(kept + 0.99)
        self.assertEqual(p.requests, [], "not before 1 s")
        p._request_when_idle(kept + 1.0)
        self.assertEqual(p.requests, [cfg.IDLE_REQUEST_EVERY_S])
        self.assertEqual((cfg.IDLE_REQUEST_AGE_S, cfg.IDLE_REQUEST_EVERY_S), (1.0, 0.5))

    def test_beside_other_publishers_it_waits_five_seconds(self):
        p = self.publisher(2)
        i = p._acks.insert(b"h", 1, b"x")
        kept = p._acks.entries[i]["kept"]
        p._request_when_idle(kept + 4.9)
        self.assertEqual(p.requests, [])
        p._request_when_idle(kept + 5.0)
        self.assertEqual(p.requests, [0.5])
        self.assertEqual(cfg.IDLE_REQUEST_AGE_SHARED_S, 5.0)

    def test_nothing_unacknowledged_asks_nothing(self):
        p = self.publisher(1)
        p._request_when_idle(1e9)
        self.assertEqual(p.requests, [])


if __name__ == "__main__":
    unittest.main()
