"""The Python publisher against a real iceoryx2 service (no subscriber needed)."""

import os
import pathlib
import sys
import unittest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "python"))

import numpy as np  # noqa: E402

from tessera_worker import synthetic  # noqa: E402
from tessera_worker.config import TransportConfig  # noqa: E402
from tessera_worker.config import EVENT_CONNECTED  # noqa: E402
from tessera_worker.publisher import (  # noqa: E402
    NoSubscriberError,
    SceneTooLargeError,
    ScenePublisher,
    TransportError,
    open_services,
)

_N = [0]


def unique_config(**kw) -> TransportConfig:
    _N[0] += 1
    return TransportConfig(service=f"py{os.getpid()}x{_N[0]}", **kw)


class Publisher(unittest.TestCase):
    def test_views_cover_exactly_the_sections(self):
        pub = ScenePublisher(unique_config(), worker_id=3)
        dims = synthetic.dims("small", 1)
        loaned = pub.loan(synthetic.meta(1, 3, 1), dims)
        self.assertEqual(loaned.anchors.shape, (3, 32, 48))
        self.assertEqual(loaned.detections.shape, (dims.num_detections,))
        self.assertEqual(loaned.det_embeddings.shape, (dims.num_detections, 8))
        self.assertEqual(loaned.scene_embedding.shape, (16,))
        self.assertTrue(np.all(loaned.anchors == 0), "the payload starts zeroed")
        self.assertEqual(list(loaned.detections["det_id"]), list(range(dims.num_detections)))
        synthetic.fill(loaned, 1, synthetic.scene_id(3, 1))
        weights = loaned.detections["mixture_weights"]
        self.assertTrue(np.allclose(weights.sum(axis=1), 1.0, atol=0))
        filled = loaned.finish()
        self.assertIsNone(loaned.anchors, "views are dropped at finish()")
        self.assertFalse(hasattr(loaned, "send"), "only a FilledScene can be sent")
        self.assertTrue(hasattr(filled, "send"))

    def test_no_subscriber_times_out_with_a_typed_error(self):
        pub = ScenePublisher(unique_config(publish_timeout_ms=150), worker_id=4)
        loaned = pub.loan(synthetic.meta(1, 4, 0), synthetic.dims("small", 0))
        synthetic.fill(loaned, 1, synthetic.scene_id(4, 0))
        with self.assertRaises(NoSubscriberError) as cm:
            loaned.finish().send()
        self.assertIn("sequence 0", str(cm.exception))
        self.assertEqual(pub.next_sequence, 1)

    def _scene(self, pub, index):
        loaned = pub.loan(synthetic.meta(1, pub.worker_id, index), synthetic.dims("small", index))
        synthetic.fill(loaned, 1, synthetic.scene_id(pub.worker_id, index))
        return loaned.finish()

    def test_issue_15_1_a_send_reaching_no_subscriber_raises_and_never_reports_delivered(self):
        """A subscriber that exists but never confirmed its connection gets nothing (the send
        raises, it does not report delivered=1); after a confirmation a scene is delivered;
        once that subscriber is gone the next send raises again."""
        import iceoryx2 as iox2

        config = unique_config(publish_timeout_ms=300)
        pub = ScenePublisher(config, worker_id=6)
        # The subscriber side of the protocol, by hand: a subscriber port and a notifier on
        # the "connected" event service.
        node, service, _events, connected = open_services(config, "test-subscriber")
        sub = service.subscriber_builder().create()
        self.assertEqual(pub.subscribers, 1)
        with self.assertRaises(NoSubscriberError) as cm:
            self._scene(pub, 0).send()
        self.assertIn("sequence 0", str(cm.exception))
        sub.receive()  # connects to the publisher
        confirm = connected.notifier_builder().create()
        confirm.notify_with_custom_event_id(iox2.EventId.new(EVENT_CONNECTED))
        report = self._scene(pub, 1).send()
        self.assertEqual((report.sequence, report.delivered), (1, 1))
        sample = sub.receive()
        self.assertIsNotNone(sample, "the delivered scene is in the subscriber's buffer")
        sample.delete()
        sub.delete()
        self.assertEqual(pub.subscribers, 0)
        with self.assertRaises(TransportError) as cm:
            self._scene(pub, 2).send()
        self.assertIsInstance(cm.exception, NoSubscriberError)
        self.assertIn("sequence 2", str(cm.exception))
        confirm.delete()
        del node

    def test_an_oversized_scene_is_refused_before_loaning(self):
        pub = ScenePublisher(unique_config(max_slice_len=4096), worker_id=5)
        with self.assertRaises(SceneTooLargeError):
            pub.loan(synthetic.meta(1, 5, 0), synthetic.dims("standard", 0))


class Synthetic(unittest.TestCase):
    def test_mix_is_splitmix64(self):
        self.assertEqual(synthetic.mix(0), 0xE220A8397B1DCDAF)
        arr = synthetic.mix_np(np.array([0, 1, 2**63], dtype=np.uint64))
        self.assertEqual([int(x) for x in arr], [synthetic.mix(0), synthetic.mix(1), synthetic.mix(2**63)])


if __name__ == "__main__":
    unittest.main()
