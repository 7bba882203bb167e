"""Soak (issue 46): one long `generate` and one long `validate`, their memory and file descriptors sampled
from /proc while they run (Linux), and what they leave behind. Prints, per command, the resident memory
(RSS) of the command's process after its first tenth of the scenes and at its end, the growth between the
two, the open file descriptors then, the largest Blender worker of the first and the last ten scenes, and
the temporaries left (names starting with '.' in the output, files in its TMPDIR beyond onnxruntime's
`.ses`, which every import of it writes).

    .venv/bin/python bench/bench_soak.py [--generate-scenes 100] [--validate-scenes 50] [--out DIR]

At CI size (configs/ci_tiny.yaml: 160x128, 2 views, 4 parts); validate runs the kept bracket network
(bench/networks/bracket_84, exported to ONNX first) on its own generated test split, with the oracle.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from binsight.validate.resume import cache_dir

REPO = Path(__file__).resolve().parents[1]
TINY = REPO / "configs" / "ci_tiny.yaml"
BINSIGHT = [sys.executable, "-m", "binsight.cli.main"]
USUAL_TMP = {".ses"}  # onnxruntime writes TMPDIR/.ses on import, every run


def _rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def _fds(pid: int) -> int | None:
    try:
        return len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return None


def watch(cmd: list[str], done, total: int, tmp: Path) -> list[tuple[int, float, int]]:
    """Runs `cmd`; samples (scenes done, RSS MiB, fds) of its process every 0.25 s until it ends."""
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ, "TMPDIR": str(tmp)})
    samples = []
    while p.poll() is None:
        rss, fds = _rss_mb(p.pid), _fds(p.pid)
        if rss is not None and fds is not None:
            samples.append((done(), rss, fds))
        time.sleep(0.25)
    if p.returncode:
        raise RuntimeError(f"{' '.join(cmd[3:5])} exited {p.returncode}: {p.stderr.read().decode()[-800:]}")
    return samples


def _figures(name: str, samples: list[tuple[int, float, int]], total: int) -> dict:
    """RSS and fds after the first tenth of the scenes (warm) and at the end."""
    warm = next((s for s in samples if s[0] >= max(1, total // 10)), samples[0])
    end = max(samples, key=lambda s: s[0])
    last = [s for s in samples if s[0] == end[0]]
    rss_end = max(s[1] for s in last)
    return {"command": name, "scenes": total, "rss_warm": warm[1], "rss_end": rss_end,
            "growth": rss_end / warm[1] - 1, "rss_peak": max(s[1] for s in samples), "fds_warm": warm[2],
            "fds_end": last[-1][2], "fds_peak": max(s[2] for s in samples)}


def _left(out: Path, tmp: Path) -> list[str]:
    dots = [str(p.relative_to(out)) for p in out.rglob(".*")]
    return dots + sorted({str(p.relative_to(tmp)) for p in tmp.rglob("*") if p.is_file()} - USUAL_TMP)


def _scenes(split: Path) -> int:
    return sum(1 for p in split.iterdir() if p.is_dir() and p.name.isdigit()) if split.is_dir() else 0


def _blender_peaks(split: Path) -> tuple[float, float]:
    metas = sorted(split.glob("*/scene_meta.json"))
    peaks = [json.loads(m.read_text())["stats"]["blender_peak_rss_mb"] for m in metas]
    return max(peaks[:10]), max(peaks[-10:])


def soak_generate(work: Path, n: int) -> dict:
    out, tmp = work / "gen", work / "tmp_gen"
    tmp.mkdir()
    cmd = [*BINSIGHT, "generate", "--config", str(TINY), "--out", str(out), "--scenes", str(n)]
    fig = _figures("generate", watch(cmd, lambda: _scenes(out / "train_pbr"), n, tmp), n)
    fig["blender_first10"], fig["blender_last10"] = _blender_peaks(out / "train_pbr")
    fig["left"] = _left(out, tmp)
    return fig


def soak_validate(work: Path, n: int) -> dict:
    data, run, report, tmp = work / "val_data", work / "run", work / "report", work / "tmp_val"
    tmp.mkdir()
    subprocess.run([*BINSIGHT, "generate", "--config", str(TINY), "--out", str(data), "--split", "test",
                    "--scenes", str(n)], check=True, capture_output=True)
    run.mkdir()
    shutil.copyfile(REPO / "bench" / "networks" / "bracket_84" / "checkpoint.pt", run / "checkpoint.pt")
    subprocess.run([*BINSIGHT, "export", "--run", str(run)], check=True, capture_output=True)
    cache = cache_dir(report)  # validate's finished scenes, one file each
    cmd = [*BINSIGHT, "validate", "--data", str(data), "--run", str(run), "--out", str(report), "--config", str(TINY),
           "--set", "validate.write_thresholds=false"]
    done = lambda: len(list(cache.glob("*.json"))) if cache.is_dir() else (n if report.exists() else 0)  # noqa: E731
    fig = _figures("validate", watch(cmd, done, n, tmp), n)
    fig["blender_first10"] = fig["blender_last10"] = None
    fig["left"] = _left(report, tmp) + ([cache.name] if cache.exists() else [])
    return fig


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--generate-scenes", type=int, default=100)
    ap.add_argument("--validate-scenes", type=int, default=50)
    ap.add_argument("--out", default=None, help="work folder (default: a temporary one, removed)")
    args = ap.parse_args()
    work = Path(args.out or tempfile.mkdtemp(prefix="soak_"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        rows = [soak_generate(work, args.generate_scenes), soak_validate(work, args.validate_scenes)]
    finally:
        if args.out is None:
            shutil.rmtree(work, ignore_errors=True)
    print(f"\n{'command':<10}{'scenes':>7}{'RSS warm':>10}{'RSS end':>9}{'growth':>8}{'peak':>7}"
          f"{'fds warm/end/peak':>19}{'Blender first/last 10':>23}  left")
    for r in rows:
        blender = (f"{r['blender_first10']:.0f}/{r['blender_last10']:.0f} MiB" if r["blender_first10"] else "-")
        print(f"{r['command']:<10}{r['scenes']:>7}{r['rss_warm']:>8.0f}Mi{r['rss_end']:>7.0f}Mi"
              f"{100 * r['growth']:>7.1f}%{r['rss_peak']:>5.0f}Mi{r['fds_warm']:>9}/{r['fds_end']}/{r['fds_peak']:<6}"
              f"{blender:>23}  {r['left'] or 'nothing'}")
    return 0 if all(r["growth"] <= 0.10 and not r["left"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
