"""BOP's test target lists (bop_toolkit's scripts/enumerate_test_targets.py): test_targets_bop19.json,
one entry per (image, object) with the count of its instances visible at least `min_visib_fract`, for
localization, and test_targets_bop24.json, one entry per image, for detection."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from binsight.io import atomic
from binsight.io import bop as bop_io

# bop_toolkit's default: an instance counts as a target when at least 10% of it is visible.
MIN_VISIB_FRACT = 0.1


def enumerate_test_targets(root: Path, split: str = "test", min_visib_fract: float = MIN_VISIB_FRACT
                 ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(bop19 targets, bop24 targets) of the split's complete scenes, in scene and image order."""
    bop19: list[dict[str, Any]] = []
    bop24: list[dict[str, Any]] = []
    for sc in sorted(p for p in (root / split).iterdir() if p.is_dir() and p.name.isdigit()):
        gt = bop_io.read_scene_gt(sc / "scene_gt.json")
        info = bop_io.read_scene_gt_info(sc / "scene_gt_info.json")
        for im_id in sorted(gt):
            bop24.append({"scene_id": int(sc.name), "im_id": im_id})
            counts: dict[int, int] = {}
            for g, entry in zip(gt[im_id], info.get(im_id, []), strict=True):
                if entry["visib_fract"] >= min_visib_fract:
                    counts[g["obj_id"]] = counts.get(g["obj_id"], 0) + 1
            bop19 += [{"scene_id": int(sc.name), "im_id": im_id, "obj_id": o, "inst_count": n}
                      for o, n in sorted(counts.items())]
    return bop19, bop24


def write_test_targets(root: Path, split: str = "test") -> None:
    """Writes both target lists at the dataset root, as bop_toolkit's evaluation expects them."""
    bop19, bop24 = enumerate_test_targets(root, split)
    atomic.write_json(root / "test_targets_bop19.json", bop19)
    atomic.write_json(root / "test_targets_bop24.json", bop24)
