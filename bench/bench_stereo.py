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

from binsight.config.schema import StereoConfig, _merge, format_validation_error, parse_set
from binsight.io import bop as bop_io
from binsight.io.bop_scene import scene_dirs
from binsight.io.errors import BinsightError
from binsight.stereo.matching import depth_quality, stereo_depth, view_seed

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


def scene_views(scene: Path) -> list[dict]:
    """Per view, what re-matching needs: the kept IR pair, depth_gt, the part mask, fx, seed, scale."""
    cams = bop_io.read_scene_camera(scene / "scene_camera.json")
    gt = bop_io.read_scene_gt(scene / "scene_gt.json")
    noise_seed = json.loads((scene / "scene_meta.json").read_text())["plan"]["noise"]["seed"]
    views = []
    for v, im in enumerate(sorted(cams)):
        paths = [scene / f"ir_{side}" / f"{im:06d}.png" for side in ("left", "right")]
        if not all(p.exists() for p in paths):
            raise BinsightError("no kept IR images (generate with stereo.keep_ir: true)", file=paths[0])
        g = bop_io.read_exr(bop_io.depth_gt_path(scene, im))
        mask = np.zeros(g.shape, bool)
        for k in range(len(gt[im])):
            mask |= bop_io.read_mask(bop_io.mask_path(scene, im, k, True)) > 0
        views.append({"im": im, "ir": [bop_io.read_rgb(p) for p in paths], "depth_gt": g, "mask": mask,
                      "fx": float(cams[im]["cam_K"][0, 0]), "seed": view_seed(noise_seed, v),
                      "depth_scale": cams[im]["depth_scale"]})
    return views


def start_copy(data: Path, out: Path, split: str, scenes: list[Path]) -> Path:
    """A staging copy of the dataset without depth/, the other split or unchosen scenes (files
    hard-linked where possible); the caller fills depth/ and renames it into place."""
    if out.exists():
        raise BinsightError("already exists; give a new folder", file=out)
    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    others = {s for s in ("train_pbr", "test") if s != split}  # only the re-matched split is complete
    chosen = {sd.name for sd in scenes}

    def link(src: str, dst: str) -> None:
        try:
            os.link(src, dst)
        except OSError:
            shutil.copy2(src, dst)

    def skip(folder: str, names: list[str]) -> set[str]:
        here = Path(folder)
        return {n for n in names if n == "depth" or (here == data and n in others)
                or (here == data / split and n.isdigit() and n not in chosen)}

    shutil.copytree(data, tmp, copy_function=link, ignore=skip)
    return tmp


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--scenes", type=int, default=0, help="0 = all")
    ap.add_argument("--variant", action="append", default=None)
    ap.add_argument("--write", default=None)
    args = ap.parse_args()
    data = Path(args.data)
    tmp = None
    try:
        base = json.loads((data / "dataset_info.json").read_text())["config"]["generate"]["stereo"]
        variants = args.variant or [""]
        cfgs = [variant_config(base, v) for v in variants]
        scenes = scene_dirs(data, args.split, args.scenes)
        if args.write:
            tmp = start_copy(data, Path(args.write), args.split, scenes)
        qs: list[list[dict]] = [[] for _ in cfgs]
        for sd in scenes:  # each scene read once, matched once per variant
            views = scene_views(sd)
            for i, cfg in enumerate(cfgs):
                for view in views:
                    depth = stereo_depth(*view["ir"], view["fx"], cfg, seed=view["seed"])
                    qs[i].append(depth_quality(depth, view["depth_gt"], view["mask"]))
                    if tmp is not None and i == len(cfgs) - 1:
                        dst = tmp / args.split / sd.name / "depth" / f"{view['im']:06d}.png"
                        dst.parent.mkdir(exist_ok=True)
                        bop_io.write_depth_png(dst, depth, view["depth_scale"])
        print(f"{len(scenes)} scenes of {data / args.split}; shares of part pixels, errors of valid ones")
        print(f"{'variant':<44}{'valid':>7}{'median':>8}{'p90':>7}{'<=2mm':>7}{'>5mm':>7}")
        for name, q in zip(variants, qs, strict=True):
            r = {k: float(np.nanmean([x[k] for x in q])) for k in KEYS}
            print(f"{name or '(as generated)':<44}{100 * r['valid_fraction']:>6.1f}%{r['median_abs_error_mm']:>8.2f}"
                  f"{r['p90_abs_error_mm']:>7.2f}{100 * r['within_2mm_fraction']:>6.1f}%"
                  f"{100 * r['beyond_5mm_fraction']:>6.1f}%")
        if tmp is not None:
            os.replace(tmp, args.write)
            print(f"wrote {args.write} (depth/ of: {variants[-1] or 'as generated'})")
    except BinsightError as e:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
