"""The Python message layout against schemas/prediction-message.json (the source of truth)."""

import ctypes
import json
import pathlib
import sys
import unittest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "python"))

import numpy as np  # noqa: E402

from tessera_worker import layout  # noqa: E402
from tessera_worker.config import EVENT_CONNECTED, TransportConfig  # noqa: E402

SPEC = json.loads((ROOT / "schemas" / "prediction-message.json").read_text())
CTYPES = {
    "uint8": ctypes.c_uint8, "uint16": ctypes.c_uint16, "uint32": ctypes.c_uint32,
    "uint64": ctypes.c_uint64, "int64": ctypes.c_int64, "float32": ctypes.c_float,
}


class HeaderMatchesSpec(unittest.TestCase):
    def test_every_field_name_offset_and_type(self):
        fields = SPEC["header"]["fields"]
        ours = layout.PredictionHeader._fields_
        self.assertEqual([f["name"] for f in fields], [name for name, _ in ours])
        for f, (name, ctype) in zip(fields, ours):
            self.assertEqual(getattr(layout.PredictionHeader, name).offset, f["offset"], name)
            t = f["type"]
            if t.endswith("]"):
                base, n = t[:-1].split("[")
                self.assertEqual(ctype._type_, CTYPES[base], name)
                self.assertEqual(ctype._length_, int(n), name)
            else:
                self.assertEqual(ctype, CTYPES[t], name)

    def test_size_alignment_type_name_constants(self):
        self.assertEqual(ctypes.sizeof(layout.PredictionHeader), SPEC["header"]["size"])
        self.assertEqual(ctypes.alignment(layout.PredictionHeader), SPEC["header"]["align"])
        self.assertEqual(layout.PredictionHeader.type_name(), SPEC["iceoryx2"]["user_header_type_name"])
        self.assertEqual(layout.SCHEMA_VERSION, SPEC["version"])
        self.assertEqual(layout.SECTION_ALIGN, SPEC["payload"]["section_alignment"])
        self.assertEqual(layout.MAGIC.to_bytes(4, "little"), b"TSRA")
        self.assertEqual(SPEC["byte_order"], "little")


class DetectionRecordMatchesSpec(unittest.TestCase):
    def test_fields_offsets_and_size(self):
        rec = SPEC["detection_record"]
        for k in (1, 6, 8):
            dt = layout.detection_dtype(k)
            self.assertEqual(dt.itemsize, rec["fixed_size"] + 4 * k)
            self.assertEqual(list(dt.names), [f["name"] for f in rec["fields"]])
            for f in rec["fields"]:
                sub, offset = dt.fields[f["name"]][:2]
                self.assertEqual(offset, f["offset"], f["name"])
                want = np.dtype("<f4") if f["type"].startswith("float32") else np.dtype("<u4")
                self.assertEqual(sub.base, want, f["name"])
        self.assertEqual(layout.DETECTION_FIXED_SIZE, rec["fixed_size"])


class LayoutFollowsTheRules(unittest.TestCase):
    def test_standard_scene(self):
        lay = layout.Layout.of(layout.STANDARD)
        self.assertEqual((lay.anchors.offset, lay.anchors.len), (0, 480_000))
        self.assertEqual((lay.detections.offset, lay.detections.len), (480_000, 150 * 60))
        self.assertEqual((lay.det_embeddings.offset, lay.det_embeddings.len), (0, 0))
        self.assertEqual((lay.scene_embedding.offset, lay.scene_embedding.len), (489_024, 512))
        self.assertEqual(lay.payload_len, 489_536)

    def test_offsets_are_aligned_ordered_and_within_payload(self):
        for n, d_det, d_scene in [(0, 0, 0), (1, 3, 0), (7, 0, 5), (33, 8, 16)]:
            dims = layout.SceneDims(3, 5, 7, 3, n, d_det, d_scene)
            lay = layout.Layout.of(dims)
            end = 0
            for s in (lay.anchors, lay.detections, lay.det_embeddings, lay.scene_embedding):
                if s.len == 0:
                    self.assertEqual(s.offset, 0)
                    continue
                self.assertEqual(s.offset % 64, 0)
                self.assertGreaterEqual(s.offset, end)
                end = s.end
            self.assertEqual(lay.payload_len, end)

    def test_header_for_a_scene(self):
        h = layout.PredictionHeader()
        meta = layout.SceneMeta(9, 2, 1_700_000_000_000_000, "pnp-v1", (-50.0, 50.0, -40.0, 40.0))
        dims = layout.SceneDims(3, 20, 30, 6, 4, 8, 16)
        lay = layout.fill_header(h, meta, dims, worker_id=7)
        self.assertEqual((h.magic, h.schema_version, h.flags, h.worker_id), (layout.MAGIC, 2, 1, 7))
        self.assertEqual(bytes(h.model_version).rstrip(b"\0"), b"pnp-v1")
        self.assertEqual(h.payload_len, lay.payload_len)
        self.assertEqual(h.det_embeddings_len, 4 * 4 * 8)
        with self.assertRaises(ValueError):
            layout.fill_header(h, layout.SceneMeta(9, 2, 0, "x" * 33, meta.extent), dims, 7)


class ConfigMatchesSpec(unittest.TestCase):
    def test_service_name_and_type_name(self):
        o = TransportConfig().service_options()
        self.assertIn('default "tessera"', SPEC["iceoryx2"]["service_name"])
        self.assertEqual(o["service_name"], "tessera/predictions")
        self.assertTrue(SPEC["iceoryx2"]["service_name"].startswith("<service>/predictions"))
        self.assertEqual(o["header_type_name"], SPEC["iceoryx2"]["user_header_type_name"])
        self.assertFalse(o["enable_safe_overflow"], "safe overflow must be off by default")

    def test_options_are_the_transport_section_of_the_spec(self):
        """Issue 15.1: the Python worker opens what schemas/ specifies for any publisher."""
        t, o = SPEC["transport"], TransportConfig().service_options()
        named = lambda pattern: pattern.replace("<service>", TransportConfig().service)  # noqa: E731
        ps, ev, conn, pub = t["publish_subscribe"], t["event"], t["connected"], t["publisher"]
        self.assertEqual(named(t["file_prefix"]), o["prefix"])
        self.assertEqual((named(ps["name"]), named(conn["name"])), (o["service_name"], o["connected_service_name"]))
        self.assertEqual(ps["user_header_type_name"], o["header_type_name"])
        pairs = {
            "payload_alignment": ps["payload_alignment"], "max_publishers": ps["max_publishers"],
            "max_subscribers": ps["max_subscribers"], "subscriber_max_buffer_size": ps["subscriber_max_buffer_size"],
            "subscriber_max_borrowed_samples": ps["subscriber_max_borrowed_samples"],
            "history_size": ps["history_size"], "enable_safe_overflow": ps["enable_safe_overflow"],
            "max_nodes": ps["max_nodes"], "max_notifiers": ev["max_notifiers"], "max_listeners": ev["max_listeners"],
            "max_slice_len": pub["initial_max_slice_len"], "max_loaned_samples": pub["max_loaned_samples"],
        }
        for key, value in pairs.items():
            self.assertEqual(o[key], value, key)
        self.assertEqual(
            o["event_ids"],
            [ev["sent_event"], ev["notifier_created_event"], ev["notifier_dropped_event"], ev["notifier_dead_event"]],
        )
        self.assertEqual((conn["max_notifiers"], conn["max_listeners"]), (o["max_listeners"], o["max_notifiers"]))
        self.assertEqual(conn["connected_event"], EVENT_CONNECTED)
        self.assertEqual(pub["publish_timeout_ms"], TransportConfig().publish_timeout_ms)

    def test_unknown_fields_and_bad_values_are_refused(self):
        with self.assertRaises(ValueError):
            TransportConfig.from_dict({"max_publisher": 3})
        with self.assertRaises(ValueError):
            TransportConfig.from_dict({"service": "a/b"})
        with self.assertRaises(ValueError):
            TransportConfig.from_dict({"overflow": "sometimes"})
        self.assertEqual(TransportConfig.from_json("{}"), TransportConfig())


if __name__ == "__main__":
    unittest.main()
