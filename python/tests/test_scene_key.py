"""The scene key (message schema version 2) in the Python layout, and the package version tied
to the schema version (schemas/prediction-message.json is the source of truth)."""

import ctypes
import json
import pathlib
import sys
import tomllib
import unittest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "python"))

import numpy as np  # noqa: E402

import tessera_worker  # noqa: E402
from tessera_worker import layout  # noqa: E402

SPEC = json.loads((ROOT / "schemas" / "prediction-message.json").read_text())
DIMS = layout.SceneDims(3, 3, 5, 2, 0, 0, 3)
KEY = "s3://fleet/logs/2026-03-02/drive-17.mcap#frame=4031"


def meta(key: str = "") -> layout.SceneMeta:
    return layout.SceneMeta(4031, 17, 1_700_000_000_000_000, "pnp-v7", (-50.0, 50.0, -50.0, 50.0), key)


class Version(unittest.TestCase):
    def test_major_version_is_the_message_schema_version(self):
        major = int(tessera_worker.__version__.split(".")[0])
        self.assertEqual(major, SPEC["version"])
        self.assertEqual(tessera_worker.SCHEMA_VERSION, SPEC["version"])

    def test_pyproject_reads_the_version_from_layout(self):
        project = tomllib.loads((ROOT / "python" / "pyproject.toml").read_text())
        self.assertEqual(project["project"]["dynamic"], ["version"])
        attr = project["tool"]["setuptools"]["dynamic"]["version"]["attr"]
        self.assertEqual(attr, "tessera_worker.layout.__version__")
        self.assertIn("tessera_manifest", project["tool"]["setuptools"]["packages"])


class KeyLayout(unittest.TestCase):
    def test_the_key_is_the_last_section_and_the_header_names_it(self):
        h = layout.PredictionHeader()
        lay = layout.fill_header(h, meta(KEY), DIMS, worker_id=3)
        # 180 bytes of anchors at 0, the 12-byte embedding at 192, the key at 256 (as in Rust).
        self.assertEqual((lay.scene_embedding.offset, lay.scene_key.offset), (192, 256))
        self.assertEqual((h.scene_key_offset, h.scene_key_len), (256, len(KEY)))
        self.assertEqual(h.payload_len, 256 + len(KEY))
        self.assertEqual(h.schema_version, 2)
        payload = np.zeros(lay.payload_len, dtype=np.uint8)
        layout.write_scene_key(payload, lay, meta(KEY))
        self.assertEqual(payload[256:].tobytes().decode(), KEY)
        self.assertEqual(payload[:256].sum(), 0)

    def test_no_key_is_no_section(self):
        h = layout.PredictionHeader()
        lay = layout.fill_header(h, meta(), DIMS, worker_id=3)
        self.assertEqual((h.scene_key_offset, h.scene_key_len), (0, 0))
        self.assertEqual(lay.payload_len, layout.Layout.of(DIMS).payload_len)

    def test_bad_keys_are_refused(self):
        with self.assertRaisesRegex(layout.SceneKeyError, "NUL byte at byte 2"):
            layout.scene_key_bytes("ab\0c")
        with self.assertRaisesRegex(layout.SceneKeyError, "4097 bytes is longer"):
            layout.scene_key_bytes("k" * 4097)
        self.assertEqual(len(layout.scene_key_bytes("é" * 2048)), 4096)  # bytes, not characters
        with self.assertRaises(layout.SceneKeyError):
            layout.fill_header(layout.PredictionHeader(), meta("x\0"), DIMS, worker_id=3)

    def test_header_fields_match_the_spec(self):
        fields = {f["name"]: f["offset"] for f in SPEC["header"]["fields"]}
        for name in ("scene_key_len", "scene_key_offset"):
            self.assertEqual(getattr(layout.PredictionHeader, name).offset, fields[name], name)
        self.assertEqual(layout.MAX_SCENE_KEY_LEN, 4096)
        self.assertEqual(ctypes.sizeof(layout.PredictionHeader), SPEC["header"]["size"])
        self.assertEqual([s["name"] for s in SPEC["payload"]["sections"]][-1], "scene_key")


if __name__ == "__main__":
    unittest.main()
