"""The actor-class vocabulary: the Python mirror of ``tessera_core::ClassVocabulary``.

Every Tessera process reads the same list, ``[classes] names`` of ``tessera.toml`` (default
``["vehicle", "pedestrian", "cyclist"]``, the simulator's). A message's ``anchor_classes``
must equal its length, and a detection's ``class`` is an index into it; the aggregator
refuses another count (schemas/transport.md). The rules below are the Rust ones.
"""

from __future__ import annotations

import os
import re
from typing import Mapping, Optional, Sequence, Tuple

MAX_CLASSES = 16
MAX_NAME_LEN = 31
DEFAULT_NAMES: Tuple[str, ...] = ("vehicle", "pedestrian", "cyclist")
ENV = "TESSERA_CLASSES__NAMES"
_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


class VocabularyError(ValueError):
    """A list of names that is not a vocabulary (as ``tessera_core::VocabularyError``)."""


class ClassCountError(ValueError):
    """A scene's class count is not the vocabulary's size."""


def check_names(names: Sequence[str]) -> Tuple[str, ...]:
    """The names as a tuple, or ``VocabularyError`` naming the problem."""
    names = tuple(names)
    if not names:
        raise VocabularyError("classes.names: the class list is empty (at least one class is needed)")
    if len(names) > MAX_CLASSES:
        raise VocabularyError(f"classes.names: {len(names)} classes are more than the most supported, {MAX_CLASSES}")
    seen = {}
    for i, n in enumerate(names):
        if not (isinstance(n, str) and _NAME.match(n) and len(n) <= MAX_NAME_LEN and "__" not in n):
            raise VocabularyError(
                f"classes.names: class name {n!r} (position {i}) must be 1 to {MAX_NAME_LEN} characters "
                '[a-z0-9_], start with a letter and have no "__"'
            )
        if n in seen:
            raise VocabularyError(f"classes.names: class name {n!r} appears twice (positions {seen[n]} and {i})")
        seen[n] = i
    return names


def load_names(config_path: Optional[str] = None, env: Optional[Mapping[str, str]] = None) -> Tuple[str, ...]:
    """``[classes] names`` as the Rust loader resolves it: the defaults, then the file
    (``config_path``, else ``$TESSERA_CONFIG``), then ``$TESSERA_CLASSES__NAMES`` (a TOML array)."""
    import tomllib

    env = os.environ if env is None else env
    names = DEFAULT_NAMES
    path = config_path or env.get("TESSERA_CONFIG")
    if path:
        with open(path, "rb") as f:
            table = tomllib.load(f)
        section = table.get("classes", {})
        unknown = sorted(set(section) - {"names"})
        if unknown:
            raise VocabularyError(f"{path}: classes: unknown key(s) {unknown}")
        names = section.get("names", names)
    if ENV in env:
        names = tomllib.loads(f"v = {env[ENV]}")["v"]
    return check_names(names)


def check_count(anchor_classes: int, names: Sequence[str], scene_id: int) -> None:
    """``ClassCountError`` unless a scene of ``anchor_classes`` classes fits ``names``."""
    if anchor_classes != len(names):
        raise ClassCountError(
            f"scene {scene_id}: the message has {anchor_classes} anchor classes, the configured class "
            f"vocabulary has {len(names)} [{', '.join(names)}] (set [classes] names to the model's classes)"
        )
