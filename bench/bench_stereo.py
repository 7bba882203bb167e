"""The simulated sensor's depth under other stereo settings, from a dataset's kept IR images.

    .venv/bin/python bench/bench_stereo.py --data DIR [--split test] [--scenes N] \
        --variant "" --variant "sgbm.pre_filter_cap=15" --variant "sgbm.block_size=11 sgbm.mode=HH" \
        [--write OUT]

DIR must have been generated with `stereo.keep_ir: true`. Each variant is a space-separated list of
overrides of `generate.stereo` on top of the dataset's own resolved config ("" = as generated). SGBM
runs again on every view's IR pair (the dataset's own noise seeds), and the table gives, over part
pixels (the visible masks of all instances): valid share, median and p90 |depth - depth_gt|, and the
shares within 2 mm (usable) and more than 5 mm off (misleading). `--write OUT` writes a copy of the
dataset whose depth/ holds the last variant's depth (every other file hard-linked or copied), to
validate a network on the same scenes with other sensor settings.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from generator import bop_io
from generator.config import StereoConfig, _merge, format_validation_error, parse_set
from generator.errors import BinsightError
from generator.stereo import depth_quality, stereo_depth
from trainer.test_scenes import scene_dirs

KEYS = ("valid_fraction", "median_abs_error_mm", "p90_abs_error_mm", "within_2mm_fraction", "beyond_5mm_fraction")


def variant_config(base: dict, overrides: str) -> StereoConfig:
    data = json.loads(json.dumps(base))
    for item in overrides.split():
        keys, value = parse_set(item)
        _merge(data, keys, value)
    try:
        return StereoConfig.model_validate(data)
    except ValidationError as e:
        raise format_validation_error(e, f"--variant '{overrides}' (generate.stereo)") from None


def scene_depths(scene: Path, cfg: StereoConfig):
    """(im_id, depth, depth_gt, part mask) of every view, the depth from the kept IR pair."""
    cams = bop_io.read_scene_camera(scene / "scene_camera.json")
    gt = bop_io.read_scene_gt(scene / "scene_gt.json")
    meta = json.loads((scene / "scene_meta.json").read_text())
    seed = meta["plan"]["noise"]["seed"]
    for v, im in enumerate(sorted(cams)):
        paths = [scene / f"ir_{side}" / f"{im:06d}.png" for side in ("left", "right")]
        if not all(p.exists() for p in paths):
            raise BinsightError("no kept IR images (generate with stereo.keep_ir: true)", file=paths[0])
        left, right = (bop_io.read_rgb(p) for p in paths)
        # The generator's seed for view v's depth noise (generator/scene_outputs.py).
        depth = stereo_depth(left, right, float(cams[im]["cam_K"][0, 0]), cfg, seed=seed + 1000 + v)
        g = bop_io.read_exr(bop_io.depth_gt_path(scene, im))
        mask = np.zeros(g.shape, bool)
        for k in range(len(gt[im])):
            mask |= bop_io.read_mask(bop_io.mask_path(scene, im, k, True)) > 0
        yield im, depth, g, mask, cams[im]["depth_scale"]


def write_copy(data: Path, out: Path, split: str, scenes: list[Path], cfg: StereoConfig) -> None:
    if out.exists():
        raise BinsightError("already exists; give a new folder", file=out)
    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)

    def link(src: str, dst: str) -> None:
        try:
            os.link(src, dst)
        except OSError:
            shutil.copy2(src, dst)

    others = {s for s in ("train_pbr", "test") if s != split}  # only the re-matched split is complete

    chosen = {sd.name for sd in scenes}

    def skip(folder: str, names: list[str]) -> set[str]:
        here = Path(folder)
        return {n for n in names if n == "depth" or (here == data and n in others)
                or (here == data / split and n.isdigit() and n not in chosen)}

    shutil.copytree(data, tmp, copy_function=link, ignore=skip)
    for sd in scenes:
        dst = tmp / split / sd.name / "depth"
        dst.mkdir(parents=True)
        for im, depth, _, _, scale in scene_depths(sd, cfg):
            bop_io.write_depth_png(dst / f"{im:06d}.png", depth, scale)
    os.replace(tmp, out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--scenes", type=int, default=0, help="0 = all")
    ap.add_argument("--variant", action="append", default=None)
    ap.add_argument("--write", default=None)
    args = ap.parse_args()
    data = Path(args.data)
    try:
        base = json.loads((data / "dataset_info.json").read_text())["config"]["generate"]["stereo"]
        variants = args.variant or [""]
        cfgs = [variant_config(base, v) for v in variants]
        scenes = scene_dirs(data, args.split, args.scenes)
        print(f"{len(scenes)} scenes of {data / args.split}; shares of part pixels, errors of valid ones")
        print(f"{'variant':<44}{'valid':>7}{'median':>8}{'p90':>7}{'<=2mm':>7}{'>5mm':>7}")
        for name, cfg in zip(variants, cfgs, strict=True):
            qs = [depth_quality(d, g, m) for sd in scenes for _, d, g, m, _ in scene_depths(sd, cfg)]
            r = {k: float(np.nanmean([q[k] for q in qs])) for k in KEYS}
            print(f"{name or '(as generated)':<44}{100 * r['valid_fraction']:>6.1f}%{r['median_abs_error_mm']:>8.2f}"
                  f"{r['p90_abs_error_mm']:>7.2f}{100 * r['within_2mm_fraction']:>6.1f}%"
                  f"{100 * r['beyond_5mm_fraction']:>6.1f}%")
        if args.write:
            write_copy(data, Path(args.write), args.split, scenes, cfgs[-1])
            print(f"wrote {args.write} (depth/ of: {variants[-1] or 'as generated'})")
    except BinsightError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
