"""`binsight export`: RUN/checkpoint.pt → RUN/keypoints.onnx, RUN/detector.onnx, RUN/model_card.json.

ONNX with the dynamo exporter (opset ≥ 17, weights inside the file, dynamic batch). The graphs include
the output activations, so the files give probabilities and physical units:

keypoints.onnx  input  (N, 5, S, S) float32 (see binsight.train.crops for the channels)
                mask_prob (N, 1, S, S)   sigmoid of the mask logit
                votes     (N, K, 3, S, S) per pixel and keypoint: dx, dy in crop px (to the keypoint's
                                          projection), dz in mm (keypoint z − the pixel's measured z)
                heatmaps  (N, K, S, S)   per keypoint a probability map (softmax over the S² pixels)
detector.onnx   input  (N, 5, H, W) float32: the letterboxed full image (binsight.train.dataset.letterbox)
                center_prob (N, 1, H/4, W/4), box_size (N, 2, H/4, W/4) w, h in input px,
                center_offset (N, 2, H/4, W/4) in cells (see binsight.train.det_targets)

The model card (model_card.json) is also embedded in both files as metadata_props
"binsight_model_card" (JSON text), with "binsight_role" = keypoints | detector.
"""

from __future__ import annotations

import json
import logging
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from binsight.config.schema import Config
from binsight.io import atomic
from binsight.train.crops import N_INPUT_CHANNELS, RGB_MEAN, RGB_STD
from binsight.train.nets import DET_STRIDE, DetectorExport, KeypointExport
from binsight.train.train import build_models, load_checkpoint

KP_OUTPUTS = ("mask_prob", "votes", "heatmaps")
DET_OUTPUTS = ("center_prob", "box_size", "center_offset")
CARD_KEY = "binsight_model_card"
ROLE_KEY = "binsight_role"


def model_card(state: dict[str, Any]) -> dict[str, Any]:
    cfg = Config.model_validate(state["config"]).train
    obj = state["object"]
    k, s = len(obj["keypoints"]), cfg.data.crop_size
    h, w = cfg.data.det_height, cfg.data.det_width
    last = {}
    # A stage skipped in a run started with --init keeps the init run's network, and its metrics.
    for row in state.get("init", {}).get("history", []):
        last[row["stage"]] = row["val"] | {"epoch": row["epoch"], "from_init": True}
    for row in state["history"]:
        last[row["stage"]] = row["val"] | {"epoch": row["epoch"]}
    return {
        "format": "binsight-model-card",
        "version": 1,
        "obj_id": obj["obj_id"],
        "n_keypoints": k,
        "keypoints_mm": obj["keypoints"],
        "center_index": obj["center_index"],
        "keypoint_frame": "model frame (BOP models/, mm); the centre is keypoints_mm[center_index]",
        "diameter_mm": obj["diameter"],
        "symmetries_discrete": obj["symmetries_discrete"],
        "symmetries_continuous": obj["symmetries_continuous"],
        "input": {
            "channels": ["r", "g", "b", "depth", "depth_valid"],
            "rgb": f"(value / 255 - {RGB_MEAN}) / {RGB_STD}",
            "depth": "(z_mm - median of the valid z_mm of the crop or image) / depth_norm_mm; 0 where z = 0",
            "depth_valid": "1 where the sensor depth is valid (z > 0), else 0",
            "depth_norm_mm": cfg.data.depth_norm_mm,
            "resampling": "RGB bilinear, depth nearest (every value is one sensor pixel's)",
        },
        "keypoint_net": {
            "file": "keypoints.onnx",
            "input": "input",
            "input_shape": ["batch", N_INPUT_CHANNELS, s, s],
            "outputs": {
                "mask_prob": ["batch", 1, s, s],
                "votes": ["batch", k, 3, s, s],
                "heatmaps": ["batch", k, s, s],
            },
            "crop_size": s,
            "crop_pad": cfg.data.crop_pad,
            "crop_mapping": "crop pixel (row i, col j) = image point "
            "(x0 + (j + 0.5) sx - 0.5, y0 + (i + 0.5) sy - 0.5)",
            "mask_threshold": cfg.mask_threshold,
        },
        "detector": {
            "file": "detector.onnx",
            "input": "input",
            "input_shape": ["batch", N_INPUT_CHANNELS, h, w],
            "outputs": {
                "center_prob": ["batch", 1, h // DET_STRIDE, w // DET_STRIDE],
                "box_size": ["batch", 2, h // DET_STRIDE, w // DET_STRIDE],
                "center_offset": ["batch", 2, h // DET_STRIDE, w // DET_STRIDE],
            },
            "stride": DET_STRIDE,
            "letterbox": "image shrunk by s = max(W / width, H / height), top-left aligned, zero padded",
            "threshold": cfg.det_threshold,
            "max_detections": cfg.det_max_detections,
        },
        "dataset": {"path": state["data_dir"], "hash": state["dataset_hash"], **state["split"]},
        "metrics": last,
        "training": {"global_step": state["global_step"], "finished": state["finished"]}
        | ({"init": {k: state["init"][k] for k in ("run", "global_step", "dataset_hash")}} if "init" in state else {})
        | ({"kept": state["kept"]} if "kept" in state else {}),  # weights from `binsight keep`
        "config": state["config"]["train"],
    }


def _export(
    module: torch.nn.Module,
    example: torch.Tensor,
    names: tuple[str, ...],
    path: Path,
    opset: int,
    card: dict[str, Any],
    role: str,
) -> None:
    import onnx

    module.eval()
    quiet = logging.getLogger("torch.onnx")  # the exporter's opset and torchvision notices are noise here
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = Path(tmp) / "model.onnx"
        torch.onnx.export(
            module,
            (example,),
            str(f),
            input_names=["input"],
            output_names=list(names),
            opset_version=opset,
            dynamo=True,
            external_data=False,
            dynamic_shapes={"x": {0: torch.export.Dim("batch", min=1, max=4096)}},
            verbose=False,
        )
        model = onnx.load(str(f))
    quiet.setLevel(level)
    del model.metadata_props[:]
    for key, value in ((CARD_KEY, json.dumps(card, sort_keys=True)), (ROLE_KEY, role)):
        p = model.metadata_props.add()
        p.key, p.value = key, value
    onnx.checker.check_model(model)
    atomic.write_bytes(path, model.SerializeToString())


def export_run(run: str | Path, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Writes the two ONNX files and the model card from RUN/checkpoint.pt; returns the card."""
    run = Path(run)
    state = load_checkpoint(run)
    atomic.remove_stale(run)  # an ONNX file or card a killed export was writing
    cfg = Config.model_validate(state["config"]).train
    card = model_card(state)
    models = build_models(cfg, card["n_keypoints"])
    for k, m in models.items():
        m.load_state_dict(state["models"][k])
        m.eval()
    s, h, w = cfg.data.crop_size, cfg.data.det_height, cfg.data.det_width
    kp = KeypointExport(models["keypoints"], cfg.loss.vote_scale_px, cfg.loss.vote_depth_scale_mm)
    _export(
        kp, torch.randn(2, N_INPUT_CHANNELS, s, s), KP_OUTPUTS, run / "keypoints.onnx", cfg.opset, card, "keypoints"
    )
    det = DetectorExport(models["detector"])
    _export(
        det, torch.randn(2, N_INPUT_CHANNELS, h, w), DET_OUTPUTS, run / "detector.onnx", cfg.opset, card, "detector"
    )
    atomic.write_json(run / "model_card.json", card)
    log(f"wrote {run / 'keypoints.onnx'}, {run / 'detector.onnx'} and {run / 'model_card.json'}")
    return card
