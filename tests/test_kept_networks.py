"""The networks kept in bench/networks/ (the benchmark recipe's finished steps, `binsight keep`) still fit
the recipe: each loads as an --init of its recipe's config (configs/bench_paper.yaml, or the one its
network.json names) on the part it was trained for (embedded, or its file under ../shared/cad),
so a change to the preset's networks or to the part's keypoints cannot strand them unnoticed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from binsight.cad.intake import intake
from binsight.config.schema import load_config
from binsight.train.dataset import ObjectInfo
from binsight.train.train import CHECKPOINT, build_models, init_from, load_checkpoint

REPO = Path(__file__).resolve().parents[1]
KEPT = sorted((REPO / "bench" / "networks").glob(f"*/{CHECKPOINT}"))


def test_the_repository_keeps_the_recipes_networks():
    assert KEPT, "bench/networks/ holds no kept network"


@pytest.mark.parametrize("path", KEPT, ids=[p.parent.name for p in KEPT])
def test_kept_network_starts_a_fine_tune_of_the_bench_preset(path):
    state = load_checkpoint(path.parent)
    assert state["finished"] and "kept" in state and "optimizer" not in state
    meta = json.loads((path.parent / "network.json").read_text())
    assert meta["global_step"] == state["global_step"]
    preset = meta.get("config", "configs/bench_paper.yaml")  # the recipe's config it was trained with
    # A part made by others is a file under ../shared/cad, with the units its file leaves open.
    cad = meta.get("cad", {"part": meta["part"], "units": "auto"})
    part = cad["part"] if "/" not in cad["part"] else str(REPO.parent / cad["part"])
    cfg = load_config(str(REPO / preset), [f"generate.part={part}", f"cad.units={cad['units']}"])
    res = intake(part, cfg.cad, log=lambda *_: None)
    obj = ObjectInfo(obj_id=1, keypoints=res.keypoints, center_index=len(res.keypoints) - 1,
                     diameter=float(res.figures.diameter), symmetries_discrete=[], symmetries_continuous=[])
    models = build_models(cfg.train, len(res.keypoints))
    got = init_from(path.parent, models, cfg, obj)  # refuses another network config or other keypoints
    assert got["finished"] and got["global_step"] == meta["global_step"]
