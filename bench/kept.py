"""The benchmarks' shared step: a run folder with a kept network of bench/networks/, exported."""

from __future__ import annotations

import shutil
from pathlib import Path

from binsight.infer.export import export_run

NETWORKS = Path(__file__).resolve().parent / "networks"


def kept_run(given: str | None, out: Path, name: str = "bracket_84") -> Path:
    """`given` if set, else OUT/run holding bench/networks/NAME exported (once)."""
    if given:
        return Path(given)
    run = out / "run"
    if not (run / "model_card.json").exists():
        run.mkdir(parents=True, exist_ok=True)
        shutil.copy(NETWORKS / name / "checkpoint.pt", run / "checkpoint.pt")
        export_run(run)
    return run
