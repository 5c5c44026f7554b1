"""Reader of Tessera's partial-supervision manifest (schemas/tables/manifest.json)."""

from .reader import SceneMasks, expand_anchor_mask, masks_from_row, read_manifest

__all__ = ["SceneMasks", "expand_anchor_mask", "masks_from_row", "read_manifest"]
