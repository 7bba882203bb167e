"""Generator cost at a preset: CPU- and wall-seconds per view by stage, and memory over a long run.

    .venv/bin/python bench/bench_generate.py [--scenes 30] [--config configs/bench_paper.yaml] [--set k=v ...]

Goals (issue 3): all outputs of a view <= 10 CPU-s; RSS growth over 30 scenes <= 10%.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

from binsight.config.schema import load_config
from binsight.render.generate import generate
from binsight.render.heap import fix_mmap_threshold


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=30)
    ap.add_argument("--config", default=None)
    ap.add_argument("--set", dest="sets", action="append", default=[])
    ap.add_argument("--out", default=None, help="keep the dataset here (default: a temporary folder)")
    args = ap.parse_args()
    cfg = load_config(args.config, [*args.sets, f"generate.scenes={args.scenes}"])
    g = cfg.generate
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_gen_"))
    fix_mmap_threshold()  # as `binsight generate` does (binsight/render/heap.py)
    t0, c0 = time.time(), time.process_time()
    rss0 = rss_mb()
    scene_rss: list[float] = []  # the generating process after each scene: growth vs first-scene loading
    reports = generate(cfg, out, "train_pbr", on_scene=lambda _r: scene_rss.append(rss_mb()))
    wall = time.time() - t0
    parent_cpu = time.process_time() - c0
    child = resource.getrusage(resource.RUSAGE_CHILDREN)
    done = [r for r in reports if r.status == "done"]
    views = max(1, len(done) * g.view_plan.views)
    stage_wall: dict[str, float] = {}
    stage_cpu: dict[str, float] = {}
    worker_rss = []
    for r in done:
        for k, v in r.stats["stage_seconds"].items():
            stage_wall[k] = stage_wall.get(k, 0.0) + v
        for k, v in r.stats["blender_cpu_seconds"].items():
            stage_cpu[k.removesuffix("_cpu")] = stage_cpu.get(k.removesuffix("_cpu"), 0.0) + v
        worker_rss.append(r.stats["blender_peak_rss_mb"])
    c = g.camera
    print(f"preset: {c.width}x{c.height}, {g.view_plan.views} views, parts {g.parts.count}, "
          f"{g.render.samples} spp, {len(done)} scenes ({len(reports) - len(done)} not done)")
    print(f"{'stage':<10}{'wall s/view':>14}{'CPU s/view':>14}")
    for k in sorted(stage_wall):
        cpu = stage_cpu.get(k)
        cpu_s = f"{cpu / views:14.2f}" if cpu is not None else f"{'(in parent)':>14}"
        print(f"{k:<10}{stage_wall[k] / views:14.2f}{cpu_s}")
    total_cpu = child.ru_utime + child.ru_stime + parent_cpu
    print(f"{'all':<10}{wall / views:14.2f}{total_cpu / views:14.2f}   (Blender children + parent, per view)")
    if worker_rss:
        growth = (worker_rss[-1] - worker_rss[0]) / worker_rss[0] * 100
        print(f"Blender worker peak RSS: first {worker_rss[0]:.0f} MB, last {worker_rss[-1]:.0f} MB, "
              f"max {max(worker_rss):.0f} MB, growth {growth:+.1f}%")
    print(f"parent RSS: start {rss0:.0f} MB, end {rss_mb():.0f} MB, "
          f"peak {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    if len(scene_rss) > 1:
        # The first scene loads OpenCV's, trimesh's and rust_core's code and buffers once; growth
        # per scene (a leak, or a fragmenting heap) shows from there on.
        growth = (scene_rss[-1] - scene_rss[0]) / scene_rss[0] * 100
        steps = ", ".join(f"{x:.0f}" for x in scene_rss)
        print(f"parent RSS after each scene (MB): {steps}")
        print(f"parent RSS after scene 1: {scene_rss[0]:.0f} MB, after scene {len(scene_rss)}: "
              f"{scene_rss[-1]:.0f} MB, growth {growth:+.1f}%")
    print(json.dumps({"out": str(out)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
