"""Interrupted runs (issue 46): each command killed with SIGKILL (its whole process group) at a seeded
random moment of an uninterrupted run's duration, then run again as a user would; the result must equal
the uninterrupted run's and no temporary file may be left. Prints, per command, the trials, those whose
result equalled the uninterrupted one, those that left a temporary file, and the kill moments' range.

    .venv/bin/python bench/bench_kill_trials.py [--commands generate train validate fit] [--trials 100]

What is compared: generate, every dataset file but the timings and logs (scene_meta.json, blender.log),
bytes; train, the final checkpoint's weights (exactly) and the exported files' presence; validate,
summary.json without its timings and the report's file list; fit, all three. Temporary: a name starting
with '.' anywhere in the output (binsight's staged files and folders) or a file left in the run's TMPDIR.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from abc import ABC, abstractmethod
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
TINY = REPO / "configs" / "ci_tiny.yaml"
TRAIN_TINY = ["train.num_threads=1", "train.progress=false", "train.net.width=0.125", "train.net.det_width=0.125",
              "train.net.full_res_channels=8", "train.data.crop_size=32", "train.data.det_width=160",
              "train.data.det_height=128", "train.keypoints.batch_size=4", "train.detector.batch_size=2",
              "train.keypoints.epochs=2", "train.detector.epochs=2", "train.checkpoint_every=3"]
BINSIGHT = [sys.executable, "-m", "binsight.cli.main"]


def _sets(sets: list[str]) -> list[str]:
    return [a for s in sets for a in ("--set", s)]


def _run(cmd: list[str], tmp: Path, kill_after: float | None = None) -> int:
    """Runs `cmd` in its own process group with TMPDIR=tmp; kills the group after `kill_after` s."""
    env = {**os.environ, "TMPDIR": str(tmp)}
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, start_new_session=True)
    try:
        _, err = p.communicate(timeout=kill_after)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
        return -9
    if p.returncode:
        raise RuntimeError(f"{' '.join(cmd[3:5])} exited {p.returncode}: {err.decode()[-800:]}")
    return 0


def _files(root: Path, skip=("scene_meta.json", "blender.log")) -> dict[str, bytes]:
    return {str(f.relative_to(root)): f.read_bytes() for f in sorted(root.rglob("*"))
            if f.is_file() and f.name not in skip}


def _summary(path: Path, out: Path) -> dict:
    """summary.json without its timings, the output folder's path replaced (the runs write to different ones)."""
    s = json.loads(path.read_text().replace(str(out), "OUT"))
    for key in ("seconds", "recipe_seconds"):
        s.pop(key, None)
    return s


def _weights(run: Path) -> dict:
    import torch

    return torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=False)["models"]


def _same_weights(a: dict, b: dict) -> bool:
    import torch

    return all(torch.equal(t, b[n][k]) for n in a for k, t in a[n].items())


def _temporaries(out: Path, tmp: Path, usual: set[str]) -> list[str]:
    """Staged names in the output, and files in TMPDIR beyond those an uninterrupted run leaves (`usual`:
    torch's and Blender's own, which they leave on every run)."""
    dots = [str(p.relative_to(out)) for p in out.rglob(".*")] if out.exists() else []
    files = {str(p.relative_to(tmp)) for p in tmp.rglob("*") if p.is_file()}
    return dots + sorted(files - usual)


class Command(ABC):
    """One command's uninterrupted run, its rerun after a kill, and the comparison of the two."""

    name = ""

    def __init__(self, work: Path):
        self.work = work

    def prepare(self) -> None:  # noqa: B027 (most commands make their own inputs)
        """Inputs the command reads (none by default)."""

    @abstractmethod
    def cmd(self, out: Path) -> list[str]:
        """The command line that writes `out`."""

    def rerun_cmd(self, out: Path) -> list[str]:
        return self.cmd(out)

    @abstractmethod
    def same(self, out: Path, clean: Path) -> bool:
        """Whether `out` holds what the uninterrupted run wrote to `clean`."""


class Generate(Command):
    name = "generate"

    def cmd(self, out):
        return [*BINSIGHT, "generate", "--config", str(TINY), "--out", str(out), "--scenes", "2"]

    def same(self, out, clean):
        return _files(out) == _files(clean)


class Train(Command):
    name = "train"

    def prepare(self):
        from synthetic_bop import make_dataset

        self.data = make_dataset(self.work / "data", n_scenes=2, n_views=2, size=(160, 128))

    def cmd(self, out):
        return [*BINSIGHT, "train", "--data", str(self.data), "--out", str(out), *_sets(TRAIN_TINY)]

    def rerun_cmd(self, out):
        return self.cmd(out) + (["--resume"] if (out / "checkpoint.pt").exists() else [])

    def same(self, out, clean):
        exported = all((out / f).is_file() for f in ("keypoints.onnx", "detector.onnx", "model_card.json"))
        return exported and _same_weights(_weights(out), _weights(clean))


class Validate(Command):
    name = "validate"

    def prepare(self):
        from synthetic_bop import make_dataset

        self.data = make_dataset(self.work / "data", n_scenes=2, n_views=2, size=(320, 256), split="test",
                                 n_instances=3, seed=4)

    def cmd(self, out):
        return [*BINSIGHT, "validate", "--data", str(self.data), "--oracle-only", "--out", str(out),
                "--set", "validate.min_visib_fract=0.3"]

    def same(self, out, clean):
        names = sorted(p.name for p in out.iterdir()) == sorted(p.name for p in clean.iterdir())
        return names and _summary(out / "summary.json", out) == _summary(clean / "summary.json", clean)


class Fit(Command):
    name = "fit"
    SETS = [*TRAIN_TINY, "recipe.train_scenes=2", "recipe.test_scenes=1", "validate.views_curve=[1, 2]"]

    def cmd(self, out):
        return [*BINSIGHT, "fit", "bracket", "--out", str(out), "--config", str(TINY), *_sets(self.SETS)]

    def same(self, out, clean):
        data = _files(out / "data") == _files(clean / "data")
        return data and _same_weights(_weights(out / "run"), _weights(clean / "run")) and (
            _summary(out / "report" / "summary.json", out) == _summary(clean / "report" / "summary.json", clean))


COMMANDS = {c.name: c for c in (Generate, Train, Validate, Fit)}


def trials(command: type[Command], n: int, seed: int, work: Path) -> dict:
    """`n` kill-and-rerun trials of one command against its uninterrupted run."""
    c = command(work)
    c.prepare()
    clean, tmp = work / "clean", work / "tmp"
    tmp.mkdir()
    t0 = time.time()
    _run(c.cmd(clean), tmp)
    took = time.time() - t0
    usual = {str(p.relative_to(tmp)) for p in tmp.rglob("*") if p.is_file()}
    rng = np.random.default_rng(seed)
    same = leftovers = killed = 0
    moments = []
    for i in range(n):
        out = work / f"trial{i:03d}"
        moment = rng.uniform(0.02, 1.0)
        moments.append(moment)
        shutil.rmtree(tmp)
        tmp.mkdir()
        killed += _run(c.cmd(out), tmp, kill_after=moment * took) == -9  # else it ended before the moment
        _run(c.rerun_cmd(out), tmp)
        same += c.same(out, clean)
        left = _temporaries(out, tmp, usual)
        leftovers += bool(left)
        if left or not c.same(out, clean):
            print(f"  {c.name} trial {i} (killed at {moment:.2f} of {took:.1f} s): "
                  f"{'differs' if not c.same(out, clean) else 'same'}; left {left[:3]}", flush=True)
        shutil.rmtree(out)
    return {"command": c.name, "trials": n, "killed": killed, "same": same, "leftovers": leftovers,
            "seconds": took, "usual": usual, "moments": (min(moments, default=0), max(moments, default=0))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--commands", nargs="+", default=list(COMMANDS), choices=list(COMMANDS))
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=46)
    args = ap.parse_args()
    rows = []
    for name in args.commands:
        with tempfile.TemporaryDirectory(prefix=f"kill_{name}_") as d:
            rows.append(trials(COMMANDS[name], args.trials, args.seed, Path(d)))
        r = rows[-1]
        print(f"{name}: {r['same']}/{r['trials']} equal, {r['leftovers']} left temporaries "
              f"(an uninterrupted run leaves {sorted(r['usual']) or 'nothing'} in TMPDIR)", flush=True)
    print(f"\n{'command':<10}{'trials':>8}{'killed':>8}{'equal':>8}{'left temp':>11}{'run s':>8}  "
          "kill moments (of the run)")
    for r in rows:
        print(f"{r['command']:<10}{r['trials']:>8}{r['killed']:>8}{r['same']:>8}{r['leftovers']:>11}"
              f"{r['seconds']:>8.1f}  {r['moments'][0]:.2f}-{r['moments'][1]:.2f}")
    return 0 if all(r["same"] == r["trials"] and not r["leftovers"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
