"""The class vocabulary: the same rules, defaults and file as the Rust side."""

import os
import sys
import tempfile
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from tessera_worker import classes  # noqa: E402
from tessera_worker.classes import ClassCountError, VocabularyError  # noqa: E402


class Vocabulary(unittest.TestCase):
    def test_defaults_are_the_simulators_and_match_the_rust_template(self):
        self.assertEqual(classes.load_names(env={}), ("vehicle", "pedestrian", "cyclist"))
        root = os.path.join(os.path.dirname(__file__), "..", "..")
        template = os.path.join(root, "crates", "config", "src", "tessera.default.toml")
        self.assertEqual(classes.load_names(template, env={}), classes.DEFAULT_NAMES)

    def test_the_file_then_the_environment(self):
        with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
            f.write('[classes]\nnames = ["vehicle", "pedestrian", "cyclist", "truck"]\n')
        try:
            self.assertEqual(classes.load_names(f.name, env={})[-1], "truck")
            env = {"TESSERA_CONFIG": f.name, classes.ENV: '["car", "bus"]'}
            self.assertEqual(classes.load_names(env=env), ("car", "bus"))
        finally:
            os.unlink(f.name)

    def test_bad_lists_are_refused_like_rust(self):
        for names, needle in [
            ([], "empty"),
            ([f"c{i}" for i in range(17)], "17 classes are more than the most supported, 16"),
            (["car", "Truck"], "'Truck' (position 1)"),
            (["car", "a__b"], "position 1"),
            (["car", "car"], "appears twice (positions 0 and 1)"),
        ]:
            with self.assertRaises(VocabularyError) as e:
                classes.check_names(names)
            self.assertIn(needle, str(e.exception))
        classes.check_names([f"c{i}" for i in range(16)])

    def test_a_count_mismatch_names_both(self):
        classes.check_count(4, ("vehicle", "pedestrian", "cyclist", "truck"), 7)
        with self.assertRaises(ClassCountError) as e:
            classes.check_count(3, ("vehicle", "pedestrian", "cyclist", "truck"), 7)
        self.assertIn("3 anchor classes", str(e.exception))
        self.assertIn("has 4", str(e.exception))


if __name__ == "__main__":
    unittest.main()
