"""Trainer throughput: training crops/s at 128² (batch 16, the default keypoint net and precision) and
onnxruntime ms per crop at batch 1 and 16 (2 intra-op threads, all graph optimisations).

    .venv/bin/python bench/bench_trainer.py [--threads N] [--steps N]

Prints a table; not a test. Training runs the real loss on random targets of the right shapes.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from binsight.config.schema import load_config
from binsight.train.crops import N_INPUT_CHANNELS
from binsight.train.losses import keypoint_loss
from binsight.train.nets import KeypointExport, KeypointNet
from binsight.train.train import optimisation_step, pick_channels_last, pick_device, pick_precision

GOAL_CROPS_S = 60.0
GOAL_MS = 5.0


def bench_train(cfg, steps: int, batch: int) -> tuple[float, str]:
    device = pick_device(cfg)
    dtype = pick_precision(cfg, device)
    k, s = 11, 128
    net = KeypointNet(k, cfg.net.width, full_res_channels=cfg.net.full_res_channels).to(device)
    # as training decides it (a narrow net would abort in oneDNN's NHWC backward)
    fmt = torch.channels_last if pick_channels_last(cfg, device, {"keypoints": net})[0] else torch.contiguous_format
    net = net.to(memory_format=fmt)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3)
    rng = np.random.default_rng(0)
    mask = (rng.random((batch, s, s)) > 0.5).astype(np.float32)
    heat = rng.random((batch, k, s, s)).astype(np.float32)
    batch_t = {
        "input": torch.randn(batch, N_INPUT_CHANNELS, s, s).contiguous(memory_format=fmt),
        "mask": torch.from_numpy(mask),
        "votes": torch.randn(batch, k, 3, s, s) * 10,
        "depth_valid": torch.ones(batch, s, s),
        "heatmaps": torch.from_numpy(heat / heat.sum((2, 3), keepdims=True)),
        "kp_inside": torch.ones(batch, k),
    }
    times = []
    for i in range(steps + 3):
        t0 = time.perf_counter()
        optimisation_step(net, opt, batch_t, keypoint_loss, cfg, device, dtype)  # exactly what training runs
        if i >= 3:  # warm-up steps excluded
            times.append(time.perf_counter() - t0)
    return batch / float(np.median(times)), "bf16 autocast" if dtype else "fp32"


def bench_ort(cfg, threads: int, reps: int) -> dict[int, float]:
    import onnxruntime as ort

    net = KeypointNet(11, cfg.net.width, full_res_channels=cfg.net.full_res_channels).eval()
    wrap = KeypointExport(net, cfg.loss.vote_scale_px, cfg.loss.vote_depth_scale_mm).eval()
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "k.onnx"
        torch.onnx.export(
            wrap,
            (torch.randn(2, N_INPUT_CHANNELS, 128, 128),),
            str(f),
            input_names=["input"],
            opset_version=cfg.opset,
            dynamo=True,
            external_data=False,
            dynamic_shapes={"x": {0: torch.export.Dim("batch", min=1, max=4096)}},
            verbose=False,
        )
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        sess = ort.InferenceSession(str(f), so, providers=["CPUExecutionProvider"])
    out = {}
    for b in (1, 16):
        x = np.random.default_rng(0).normal(size=(b, N_INPUT_CHANNELS, 128, 128)).astype(np.float32)
        sess.run(None, {"input": x})
        ts = []
        for _ in range(reps if b == 1 else max(3, reps // 8)):
            t0 = time.perf_counter()
            sess.run(None, {"input": x})
            ts.append(time.perf_counter() - t0)
        out[b] = 1000 * float(np.median(ts)) / b
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--reps", type=int, default=40)
    ap.add_argument("--set", dest="sets", action="append", default=[], help="config override, e.g. train.net.width=0.5")
    a = ap.parse_args()
    import logging
    import warnings

    logging.getLogger("torch.onnx").setLevel(logging.ERROR)
    warnings.simplefilter("ignore")
    torch.set_num_threads(a.threads)
    cfg = load_config(None, a.sets).train
    crops_s, prec = bench_train(cfg, a.steps, 16)
    ms = bench_ort(cfg, a.threads, a.reps)
    net = f"width {cfg.net.width}, full-res channels {cfg.net.full_res_channels}"
    print(f"keypoint net: {net}; {a.threads} threads; torch {torch.__version__}")
    print(f"{'measure':<42} {'value':>10} {'goal':>10}")
    print(f"{'training crops/s (128², batch 16, ' + prec + ')':<42} {crops_s:>10.1f} {'>= 60':>10}")
    print(f"{'onnxruntime ms/crop, batch 1':<42} {ms[1]:>10.2f} {'<= 5':>10}")
    print(f"{'onnxruntime ms/crop, batch 16':<42} {ms[16]:>10.2f} {'<= 5':>10}")


if __name__ == "__main__":
    main()
