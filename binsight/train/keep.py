"""`binsight keep`: a finished run's networks without the optimiser's state, small enough to ship or to
commit (the benchmark's networks outlive the machines that train them this way, since a fine-tune
starts from the network before it).

The kept folder holds a checkpoint.pt that `binsight export` and `binsight train --init` read like any
finished run's: the weights (optionally rounded to float16, half the size), the config, the part's
keypoints, the dataset's hash and the training history. What it drops is what only a resume needs
(the optimiser's moments and schedule of a cut run, the random states), so a kept run cannot be resumed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from binsight.io.errors import BinsightError
from binsight.io.eval_files import sha256
from binsight.train.train import CHECKPOINT, load_checkpoint, save_checkpoint

# Everything a resume alone reads; the rest of a checkpoint is what export and --init need.
RESUME_ONLY = ("optimizer", "scheduler", "rng")


def _cast(state: dict[str, torch.Tensor], dtype: torch.dtype) -> dict[str, torch.Tensor]:
    # Only floating tensors are rounded: BatchNorm's num_batches_tracked stays an integer.
    return {n: (t.to(dtype) if t.is_floating_point() else t).contiguous() for n, t in state.items()}


def keep_run(run: str | Path, dest: str | Path, half: bool = False) -> dict[str, Any]:
    """Writes DEST/checkpoint.pt from RUN's finished checkpoint; returns what was kept (the `kept` record
    stored in it: source run, its checkpoint's sha256, weight dtype)."""
    run, dest = Path(run), Path(dest)
    src_path = run / CHECKPOINT
    state = load_checkpoint(run)
    if "models" not in state or not state.get("finished"):
        raise BinsightError("only a finished run can be kept (resume it first: `binsight train --resume`)",
                            file=src_path)
    if (dest / CHECKPOINT).exists():  # also DEST = RUN
        raise BinsightError("DEST already holds a checkpoint; choose an empty folder", file=dest / CHECKPOINT)
    dtype = torch.float16 if half else torch.float32
    kept = {k: v for k, v in state.items() if k not in RESUME_ONLY}
    kept["models"] = {k: _cast(m, dtype) for k, m in state["models"].items()}
    kept["kept"] = {
        "from": str(run.resolve()),
        "checkpoint_sha256": sha256(src_path.read_bytes()),
        "weights_dtype": str(dtype).removeprefix("torch."),
    }
    save_checkpoint(dest, kept)
    return kept["kept"] | {"bytes": (dest / CHECKPOINT).stat().st_size, "global_step": int(state["global_step"])}
