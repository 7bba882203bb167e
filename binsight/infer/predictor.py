"""Single-view inference with onnxruntime: what the rust_core fusion consumes.

`Predictor(run).predict(rgb, depth_mm, K, cam_R_w2c, cam_t_w2c)` runs the detector on the letterboxed
image, crops each detection (square, side = max(w, h)·(1 + crop_pad), centred on the box), runs the
keypoint net and returns a dict:

  "width", "height", "K" (3, 3), "cam_R_w2c" (3, 3) | None, "cam_t_w2c" (3,) | None (passed through)
  "detections": list, best score first, of dicts:
    "score"      float, detector centre probability
    "box"        (4,) float64 [x, y, w, h] image px, BOP style (a box exactly covering pixel columns
                 x..x+w−1 and rows y..y+h−1 has these values)
    "crop"       {"x0", "y0", "sx", "sy"}: crop pixel (row i, col j) is the image point
                 (x0 + (j + 0.5)·sx − 0.5, y0 + (i + 0.5)·sy − 0.5), pixel centres at integers
                 (rust_core fusion's CropBox)
    "mask_prob"  (S, S) float32
    "heatmaps"   (K, S, S) float32, each sums to 1 over the crop (same mapping as "crop")
    "candidates" dict of M = (casting pixels × K) rows, pixel-major:
        "kp"         (M,) int32   keypoint index (model card keypoints_mm order; centre = center_index)
        "p"          (M, 3) float64 candidate keypoint, camera frame, mm
        "pixel"      (M,) uint32  source image pixel, flat index row·width + col
        "src"        (M, 3) float64 the source pixel's measured 3D point, camera frame, mm
        "crop_index" (M,) int32   source crop pixel i·S + j
        "mask_prob"  (M,) float32 the source crop pixel's mask probability

Candidates: every crop pixel (i, j) with mask_prob > mask_threshold maps to the image point (u, v) above;
its source pixel is (row, col) = (round(v), round(u)) with measured depth z = depth_mm[row, col]
(pixels outside the image or with z = 0 cast nothing); src = z·K⁻¹(col, row, 1). For keypoint k the
votes give (dx, dy, dz): the voted crop point (j + dx, i + dy) maps to the image point (u_k, v_k), and
the candidate is the point on the ray through it at planar depth z + dz: p = (z + dz)·K⁻¹(u_k, v_k, 1).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from binsight.infer.export import CARD_KEY, ROLE_KEY
from binsight.io.bop import read_utf8
from binsight.io.errors import BinsightError
from binsight.train.crops import CropMap, box_centre_side, make_input, warp
from binsight.train.dataset import letterbox
from binsight.train.det_targets import decode

# Fields of the embedded card that must equal model_card.json's.
_CARD_MATCH = ("obj_id", "n_keypoints", "keypoints_mm", "center_index", "keypoint_net", "detector", "input")


def read_card(run: Path) -> dict[str, Any]:
    path = run / "model_card.json"
    if not path.is_file():
        raise BinsightError("model card not found (run `binsight export --run RUN`)", file=path)
    try:
        card = json.loads(read_utf8(path))
        _ = card["n_keypoints"], card["keypoint_net"]["outputs"], card["detector"]["outputs"]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise BinsightError(f"not a binsight model card: {e}", file=path) from None
    return card


def _shape_ok(got: list[Any], want: list[Any]) -> bool:
    return len(got) == len(want) and all(not isinstance(w, int) or g == w for g, w in zip(got, want, strict=True))


def open_checked(path: Path, card: dict[str, Any], role: str, threads: int = 2):
    """An onnxruntime session for `path`, refused unless it matches the card's spec for `role`."""
    import onnxruntime as ort

    spec = card["keypoint_net" if role == "keypoints" else "detector"]
    if not path.is_file():
        raise BinsightError("ONNX model not found", file=path)
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    try:
        sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own exception types
        raise BinsightError(f"not a loadable ONNX model: {e}", file=path) from None
    meta = sess.get_modelmeta().custom_metadata_map
    if meta.get(ROLE_KEY) != role or CARD_KEY not in meta:
        raise BinsightError(
            f"not a binsight {role} model (metadata {ROLE_KEY}={meta.get(ROLE_KEY)!r})", file=path, field=ROLE_KEY
        )
    emb = json.loads(meta[CARD_KEY])
    for k in _CARD_MATCH:
        if emb.get(k) != card.get(k):
            raise BinsightError(f"embedded model card differs from model_card.json in '{k}'", file=path, field=k)
    ins = sess.get_inputs()
    if len(ins) != 1 or ins[0].name != spec["input"] or not _shape_ok(ins[0].shape, spec["input_shape"]):
        got = [(i.name, i.shape) for i in ins]
        raise BinsightError(
            f"inputs {got} do not match the model card: {spec['input']} {spec['input_shape']}", file=path, field="input"
        )
    outs = {o.name: o.shape for o in sess.get_outputs()}
    if set(outs) != set(spec["outputs"]):
        raise BinsightError(
            f"outputs {sorted(outs)} do not match the model card's {sorted(spec['outputs'])}",
            file=path,
            field="outputs",
        )
    for name, want in spec["outputs"].items():
        if not _shape_ok(outs[name], want):
            raise BinsightError(
                f"output '{name}' has shape {outs[name]}, the model card says {want} "
                f"(n_keypoints {card['n_keypoints']})",
                file=path,
                field=name,
            )
    return sess


class Predictor:
    def __init__(self, run: str | Path, threads: int = 2, det_threshold: float | None = None):
        """`det_threshold` overrides the model card's detector operating point."""
        run = Path(run)
        self.card = read_card(run)
        self.run = run
        self.det_threshold = float(self.card["detector"]["threshold"] if det_threshold is None else det_threshold)
        self.kp = open_checked(run / self.card["keypoint_net"]["file"], self.card, "keypoints", threads)
        self.det = open_checked(run / self.card["detector"]["file"], self.card, "detector", threads)
        self.size = int(self.card["keypoint_net"]["crop_size"])
        self.pad = float(self.card["keypoint_net"]["crop_pad"])
        self.depth_norm = float(self.card["input"]["depth_norm_mm"])
        self.mask_threshold = float(self.card["keypoint_net"]["mask_threshold"])
        _, _, self.det_h, self.det_w = self.card["detector"]["input_shape"]

    def detect(self, rgb: np.ndarray, depth_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, 4) boxes [x, y, w, h] in image px (BOP style) and (n,) scores."""
        rgb_d, depth_d, s = letterbox(rgb, depth_mm, self.det_w, self.det_h)
        x = make_input(rgb_d, depth_d, self.depth_norm)[None]
        heat, size, off = self.det.run(None, {"input": x})
        d = self.card["detector"]
        boxes, scores = decode(heat[0], size[0], off[0], d["stride"], self.det_threshold, d["max_detections"])
        return boxes.astype(np.float64) * s, scores

    def run_crops(self, inputs: np.ndarray) -> dict[str, np.ndarray]:
        """The keypoint net on (N, 5, S, S) inputs → {"mask_prob", "votes", "heatmaps"}."""
        names = [o.name for o in self.kp.get_outputs()]
        return dict(zip(names, self.kp.run(None, {"input": inputs.astype(np.float32)}), strict=True))

    def predict(
        self,
        rgb: np.ndarray,
        depth_mm: np.ndarray,
        K: np.ndarray,
        cam_R_w2c: np.ndarray | None = None,
        cam_t_w2c: np.ndarray | None = None,
        boxes: np.ndarray | None = None,
        seconds: dict[str, float] | None = None,
    ) -> dict[str, Any]:
        """See the module docstring. `boxes` (n, 4) skips the detector (scores are then 1). `seconds`, if
        given, gains each stage's time: detector, crops, keypoint network, candidates."""
        clock = _Clock(seconds)
        h, w = depth_mm.shape
        if rgb.shape[:2] != (h, w):
            raise BinsightError(f"RGB {rgb.shape[:2]} and depth {depth_mm.shape} sizes differ", field="rgb")
        if boxes is None:
            boxes, scores = self.detect(rgb, depth_mm)
            clock.lap("detector")
        else:
            boxes, scores = np.asarray(boxes, np.float64).reshape(-1, 4), np.ones(len(boxes), np.float32)
        view: dict[str, Any] = {
            "width": w,
            "height": h,
            "K": np.asarray(K, np.float64),
            "cam_R_w2c": cam_R_w2c,
            "cam_t_w2c": cam_t_w2c,
            "detections": [],
        }
        if len(boxes) == 0:
            return view
        maps = [CropMap.around(*box_centre_side(b, self.pad), self.size) for b in boxes]
        inputs = np.stack(
            [
                make_input(
                    warp(rgb, m, self.size, nearest=False), warp(depth_mm, m, self.size, nearest=True), self.depth_norm
                )
                for m in maps
            ]
        )
        clock.lap("crops")
        out = self.run_crops(inputs)
        clock.lap("keypoint network")
        Kinv = np.linalg.inv(view["K"])
        for n, m in enumerate(maps):
            view["detections"].append(
                {
                    "score": float(scores[n]),
                    "box": boxes[n],
                    "crop": m.as_dict(),
                    "mask_prob": out["mask_prob"][n, 0],
                    "heatmaps": out["heatmaps"][n],
                    "candidates": candidates(
                        out["mask_prob"][n, 0], out["votes"][n], m, depth_mm, Kinv, self.mask_threshold
                    ),
                }
            )
        clock.lap("candidates")
        return view


class _Clock:
    """Adds the time since the last lap to `seconds[stage]`; does nothing without a dict."""

    def __init__(self, seconds: dict[str, float] | None) -> None:
        self.seconds, self.t = seconds, time.perf_counter()

    def lap(self, stage: str) -> None:
        if self.seconds is not None:
            now = time.perf_counter()
            self.seconds[stage] = self.seconds.get(stage, 0.0) + now - self.t
            self.t = now


def candidates(
    mask_prob: np.ndarray, votes: np.ndarray, cmap: CropMap, depth_mm: np.ndarray, Kinv: np.ndarray, threshold: float
) -> dict[str, np.ndarray]:
    """3D keypoint candidates of one crop (see the module docstring)."""
    s = mask_prob.shape[0]
    k = votes.shape[0]
    h, w = depth_mm.shape
    ii, jj = np.nonzero(mask_prob > threshold)
    uv = cmap.to_image(np.stack([jj, ii], 1).astype(np.float64))
    col, row = np.round(uv[:, 0]).astype(np.int64), np.round(uv[:, 1]).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    ii, jj, col, row = ii[inside], jj[inside], col[inside], row[inside]
    z = depth_mm[row, col].astype(np.float64)
    ok = z > 0
    ii, jj, col, row, z = ii[ok], jj[ok], col[ok], row[ok], z[ok]
    src = z[:, None] * (np.stack([col, row, np.ones_like(col)], 1).astype(np.float64) @ Kinv.T)  # (P, 3)
    v = votes[:, :, ii, jj].astype(np.float64)  # (K, 3, P)
    voted = np.stack([jj[None] + v[:, 0], ii[None] + v[:, 1]], -1)  # (K, P, 2) crop col, row
    uvk = cmap.to_image(voted)
    zk = z[None] + v[:, 2]  # (K, P)
    rays = np.concatenate([uvk, np.ones((*uvk.shape[:2], 1))], -1) @ Kinv.T  # (K, P, 3)
    p = (zk[..., None] * rays).transpose(1, 0, 2).reshape(-1, 3)  # pixel-major
    n_px = len(z)
    return {
        "kp": np.tile(np.arange(k, dtype=np.int32), n_px),
        "p": p,
        "pixel": np.repeat((row * w + col).astype(np.uint32), k),
        "src": np.repeat(src, k, axis=0),
        "crop_index": np.repeat((ii * s + jj).astype(np.int32), k),
        "mask_prob": np.repeat(mask_prob[ii, jj].astype(np.float32), k),
    }
