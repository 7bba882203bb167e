"""`binsight train`: the keypoint network, then the detector, with exact resume.

Each stage runs AdamW with linear warm-up and a cosine (or constant) schedule, bf16 autocast where the
hardware supports it (else fp32), channels_last, on CUDA when present. RUN/checkpoint.pt is written
every `checkpoint_every` steps, at the end of every epoch and on SIGINT/SIGTERM; it holds both models,
the running stage's optimizer and scheduler, the RNG states, the data position (stage, epoch, batch)
and the metrics so far. The batch order of an epoch and each sample's jitter and augmentation are
functions of (seed, stage, epoch, index), so a resumed run computes exactly the batches the
uninterrupted run would have.
"""

from __future__ import annotations

import io
import math
import os
import random
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from binsight.config.schema import Config, config_to_dict
from binsight.config.train import StageConfig, TrainConfig
from binsight.io import atomic
from binsight.io.errors import BinsightError
from binsight.train import dataset as ds
from binsight.train.losses import detector_loss, keypoint_loss
from binsight.train.metrics import DetectorMetrics, KeypointMetrics, write_metrics
from binsight.train.nets import DET_STRIDE, Detector, DetectorExport, KeypointExport, KeypointNet

CHECKPOINT = "checkpoint.pt"
STAGES = ("keypoints", "detector")
# Settings that may change between an interrupted run and its resume (they do not change the result).
RUNTIME_KEYS = {"progress", "num_threads", "checkpoint_every"}


class TrainingInterrupted(KeyboardInterrupt):
    """SIGINT/SIGTERM during training; the checkpoint has been saved."""


def pick_device(cfg: TrainConfig) -> torch.device:
    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise BinsightError("CUDA requested but not available", field="train.device")
    return torch.device("cuda" if cfg.device != "cpu" and torch.cuda.is_available() else "cpu")


def cpu_supports_bf16() -> bool:
    """oneDNN runs bf16 convolutions fast only with AVX512-BF16 or AMX (else it emulates them slowly)."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported()) and bool(
            torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()
        )
    except (AttributeError, RuntimeError):
        return False


def pick_precision(cfg: TrainConfig, device: torch.device) -> torch.dtype | None:
    """bf16 for autocast, or None for fp32."""
    ok = torch.cuda.is_bf16_supported() if device.type == "cuda" else cpu_supports_bf16()
    if cfg.precision == "bf16" and not ok:
        raise BinsightError(f"bf16 requested but {device.type} does not support it", field="train.precision")
    return torch.bfloat16 if cfg.precision != "fp32" and ok else None


# oneDNN's 1x1 strided convolution, backward to its weights, writes past its workspace in NHWC when the
# input has fewer channels than its block (16 with AVX-512): heap corruption, then an abort
# (uxlfoundation/oneDNN#6035, open). Default-width nets have no such layer; narrow ones do.
ONEDNN_NHWC_MIN_CHANNELS = 16


def channels_last_unsafe(models: dict[str, torch.nn.Module]) -> list[str]:
    """The layers (model.name) that oneDNN's NHWC backward would corrupt memory on, on the CPU."""
    return [
        f"{k}.{n}"
        for k, m in models.items()
        for n, c in m.named_modules()
        if isinstance(c, torch.nn.Conv2d) and c.kernel_size == (1, 1) and max(c.stride) > 1
        and c.in_channels < ONEDNN_NHWC_MIN_CHANNELS
    ]


def pick_channels_last(cfg: TrainConfig, device: torch.device, models: dict[str, torch.nn.Module]
                       ) -> tuple[bool, list[str]]:
    """Whether training runs channels_last, and the layers that turned it off (the CPU only)."""
    unsafe = channels_last_unsafe(models) if cfg.channels_last and device.type == "cpu" else []
    return cfg.channels_last and not unsafe, unsafe


def build_models(cfg: TrainConfig, n_kp: int) -> dict[str, torch.nn.Module]:
    return {
        "keypoints": KeypointNet(
            n_kp, cfg.net.width, full_res_channels=cfg.net.full_res_channels, vote_scale_px=cfg.loss.vote_scale_px
        ),
        "detector": Detector(cfg.net.det_width),
    }


def lr_lambda(sc: StageConfig, total: int) -> Callable[[int], float]:
    warm = min(sc.warmup_steps, total // 2)

    def f(step: int) -> float:
        if step < warm:
            return (step + 1) / warm
        if sc.schedule == "constant":
            return 1.0
        t = (step - warm) / max(total - warm, 1)
        return sc.min_lr_fract + (1 - sc.min_lr_fract) * 0.5 * (1 + math.cos(math.pi * min(t, 1.0)))

    return f


@dataclass
class Prepared:
    obj: ds.ObjectInfo
    images: list[ds.Image]
    train_scenes: list[int]
    val_scenes: list[int]
    kp_data: ds.KeypointData
    det_data: ds.DetectorData
    dataset_hash: str


def prepare(data_dir: Path, cfg: TrainConfig, log: Callable[[str], None] = print) -> Prepared:
    obj = ds.load_object(data_dir, cfg.data.obj_id)
    images = ds.scan(data_dir, obj, cfg)
    train_s, val_s = ds.split_scenes(images, cfg)
    log(
        f"object {obj.obj_id}: {len(obj.keypoints)} keypoints, diameter {obj.diameter:.1f} mm; "
        f"{len(images)} images, {sum(len(i.instances) for i in images)} crops; "
        f"scenes train {train_s}, val {val_s}"
        + (" (single scene: validation on training data)" if train_s == val_s else "")
    )
    patches, dets = ds.build_caches(data_dir, images, obj, cfg, log=log)
    repeat = cfg.data.on_edge_repeat
    if repeat > 1:
        # build_caches keeps scan's order: one patch per instance. Repeats go to the end, train scenes only,
        # so validation and every other patch's index (hence its jitter) stay as they were.
        instances = [inst for img in images for inst in img.instances]
        edge = ds.on_edge(data_dir, obj, instances)
        keep = set(train_s)
        extra = [p for p, e in zip(patches, edge, strict=True) if e and p.scene_id in keep]
        n_train = sum(p.scene_id in keep for p in patches)
        log(f"on edge: {len(extra)} of {n_train} training crops, each drawn {repeat} times per epoch")
        patches = patches + extra * (repeat - 1)
    return Prepared(
        obj,
        images,
        train_s,
        val_s,
        ds.KeypointData(patches, cfg, len(obj.keypoints)),
        ds.DetectorData(dets, cfg, DET_STRIDE),
        ds.dataset_hash(data_dir),
    )


def _indices(items: list[Any], scenes: list[int]) -> np.ndarray:
    keep = set(scenes)
    return np.array([i for i, it in enumerate(items) if it.scene_id in keep], np.int64)


def _to_torch(batch: dict[str, np.ndarray], device: torch.device, channels_last: bool) -> dict[str, torch.Tensor]:
    out = {k: torch.from_numpy(v).to(device) for k, v in batch.items()}
    if channels_last:
        out["input"] = out["input"].contiguous(memory_format=torch.channels_last)
    return out


def save_checkpoint(run: Path, state: dict[str, Any]) -> None:
    buf = io.BytesIO()
    torch.save(state, buf)
    atomic.write_bytes(run / CHECKPOINT, buf.getvalue())


def load_checkpoint(run: Path) -> dict[str, Any]:
    path = run / CHECKPOINT
    if not path.is_file():
        raise BinsightError("no checkpoint to resume from (or to export)", file=path)
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # a cut or foreign file: name it
        raise BinsightError(f"not a readable checkpoint: {e}", file=path) from None


def init_from(src_run: Path, models: dict[str, torch.nn.Module], config: Config, obj: ds.ObjectInfo) -> dict[str, Any]:
    """Loads another run's weights into `models`; refuses a run of another part or architecture."""
    src = load_checkpoint(src_run)
    path = src_run / CHECKPOINT
    if "models" not in src:
        raise BinsightError("the init run's checkpoint holds no weights yet", file=path)
    theirs = Config.model_validate(src["config"]).train
    ours = config.train
    # The networks' shapes and output scaling: everything build_models reads.
    diff = _config_diff(theirs.net.model_dump(), ours.net.model_dump(), "train.net")
    if theirs.loss.vote_scale_px != ours.loss.vote_scale_px:
        diff.append(f"train.loss.vote_scale_px: {theirs.loss.vote_scale_px!r} -> {ours.loss.vote_scale_px!r}")
    if theirs.data.crop_size != ours.data.crop_size:
        diff.append(f"train.data.crop_size: {theirs.data.crop_size!r} -> {ours.data.crop_size!r}")
    if diff:
        raise BinsightError("the init run's networks differ from this config's: " + "; ".join(diff), file=path)
    kp = np.asarray(src["object"]["keypoints"], np.float64)
    if src["object"]["obj_id"] != obj.obj_id or kp.shape != obj.keypoints.shape or not np.allclose(
        kp, obj.keypoints, atol=1e-6
    ):
        raise BinsightError(
            "the init run was trained for other keypoints (another part, or another cad.n_keypoints) "
            "than this dataset's models", file=path)
    for k, m in models.items():
        try:
            m.load_state_dict(src["models"][k])
        except (KeyError, RuntimeError) as e:
            raise BinsightError(f"the init run's {k} network does not fit: {e}", file=path) from None
    return {
        "run": str(src_run.resolve()),
        "global_step": int(src["global_step"]),
        "finished": bool(src["finished"]),
        "dataset_hash": src["dataset_hash"],
        "history": src["history"],
    }


def _config_diff(a: dict[str, Any], b: dict[str, Any], prefix: str = "train") -> list[str]:
    out = []
    for k in sorted(set(a) | set(b)):
        if prefix == "train" and k in RUNTIME_KEYS:
            continue
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _config_diff(va, vb, f"{prefix}.{k}")
        elif va != vb:
            out.append(f"{prefix}.{k}: {va!r} -> {vb!r}")
    return out


class _Signals:
    """Turns SIGINT/SIGTERM into a flag the loop checks after each step (only in the main thread)."""

    def __init__(self) -> None:
        self.caught: int | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        self.caught = signum

    def __exit__(self, *exc: Any) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)


def optimisation_step(model, opt, batch: dict[str, torch.Tensor], loss_fn, cfg: TrainConfig, device, dtype) -> float:
    """One forward (autocast when `dtype`), loss in fp32, backward and optimizer step; the loss."""
    with torch.autocast(device.type, dtype=dtype or torch.float32, enabled=dtype is not None):
        out = model(batch["input"])
    loss, _parts = loss_fn(out, batch, cfg.loss)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return loss.item()


def _validate_keypoints(model, data: ds.KeypointData, idx, cfg: TrainConfig, device, dtype, cl) -> dict[str, float]:
    wrap = KeypointExport(model, cfg.loss.vote_scale_px, cfg.loss.vote_depth_scale_mm).to(device)
    m = KeypointMetrics(0.5)
    model.eval()
    with torch.no_grad():
        for s in range(0, len(idx), cfg.keypoints.batch_size):
            batch = ds.stack([data.item(int(i), 0, train=False) for i in idx[s : s + cfg.keypoints.batch_size]])
            x = _to_torch({"input": batch["input"]}, device, cl)["input"]
            with torch.autocast(device.type, dtype=dtype or torch.float32, enabled=dtype is not None):
                mask, votes, heat = wrap(x)
            m.add(mask.float()[:, 0].cpu().numpy(), votes.float().cpu().numpy(), heat.float().cpu().numpy(), batch)
    model.train()
    return m.result()


def _validate_detector(model, data: ds.DetectorData, idx, cfg: TrainConfig, device, dtype, cl) -> dict[str, float]:
    wrap = DetectorExport(model).to(device)
    m = DetectorMetrics(DET_STRIDE, cfg.det_threshold, cfg.det_max_detections)
    model.eval()
    with torch.no_grad():
        for s in range(0, len(idx), cfg.detector.batch_size):
            chunk = [int(i) for i in idx[s : s + cfg.detector.batch_size]]
            batch = ds.stack([data.item(i, 0, train=False) for i in chunk])
            x = _to_torch({"input": batch["input"]}, device, cl)["input"]
            with torch.autocast(device.type, dtype=dtype or torch.float32, enabled=dtype is not None):
                heat, size, off = wrap(x)
            m.add(
                heat.float().cpu().numpy(),
                size.float().cpu().numpy(),
                off.float().cpu().numpy(),
                [data.images[i].boxes for i in chunk],
            )
    model.train()
    return m.result()


@dataclass
class _Run:
    """One training run in progress: its folder, its checkpoint state and what each step needs."""

    run: Path
    state: dict[str, Any]
    models: dict[str, torch.nn.Module]
    cfg: TrainConfig
    prep: Any  # dataset.prepare's result
    device: torch.device
    dtype: torch.dtype | None
    cl: bool
    log: Callable[[str], None]
    on_step: Callable[[str, int], None] | None

    def snapshot(self, opt, sched) -> None:
        state = self.state
        state["models"] = {
            k: {n: t.detach().cpu().clone() for n, t in m.state_dict().items()} for k, m in self.models.items()
        }
        state["optimizer"] = opt.state_dict() if opt is not None else None
        state["scheduler"] = sched.state_dict() if sched is not None else None
        state["rng"] = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
        save_checkpoint(self.run, state)


def train(
    data_dir: str | Path,
    run_dir: str | Path,
    config: Config | None,
    resume: bool = False,
    on_step: Callable[[str, int], None] | None = None,
    log: Callable[[str], None] = print,
    init: str | Path | None = None,
) -> dict[str, Any]:
    """Trains both networks into run_dir; returns the final checkpoint state (export: binsight.infer.export).
    `config` None on resume means: the run's own config. `on_step(stage, global_step)` is a test hook.
    `init`: a run whose weights a new run starts from (more data or more epochs than that run had);
    optimiser and schedule start afresh, a stage with 0 epochs keeps the init run's network."""
    data_dir, run = Path(data_dir), Path(run_dir)
    if not data_dir.is_dir():
        raise BinsightError("dataset folder not found", file=data_dir)
    if init is not None and resume:
        raise BinsightError("--init starts a new run; a resumed run continues from its own checkpoint", file=run)
    config, state = _config_and_state(run, config, resume)
    if run.is_dir():
        atomic.remove_stale(run)  # a checkpoint or log a killed run was writing
    tr = _start(data_dir, run, config, state, init, on_step, log)
    with _Signals() as sig:
        for si, name in enumerate(STAGES):
            if si >= tr.state["stage"]:
                _train_stage(tr, si, name, sig)
    tr.state["finished"] = True
    tr.snapshot(None, None)
    return tr.state


def _config_and_state(run: Path, config: Config | None, resume: bool) -> tuple[Config, dict[str, Any] | None]:
    """The run's config and, on resume, its checkpoint state (refused if the config differs)."""
    if not resume:
        if (run / CHECKPOINT).exists():
            raise BinsightError("already holds a checkpoint: pass --resume or choose another --out", file=run)
        assert config is not None
        return config, None
    state = load_checkpoint(run)
    saved = Config.model_validate(state["config"])
    if config is not None:
        diff = _config_diff(config_to_dict(saved)["train"], config_to_dict(config)["train"])
        if diff:
            raise BinsightError("the config differs from the run's: " + "; ".join(diff), file=run / CHECKPOINT)
        saved = config  # runtime keys (progress, threads) may change
    return saved, state


def _start(data_dir: Path, run: Path, config: Config, state: dict[str, Any] | None, init: str | Path | None,
           on_step, log) -> _Run:
    """Data, device and networks of the run, fresh (or from `init`'s weights) or restored from its state."""
    cfg = config.train
    torch.set_num_threads(cfg.num_threads or os.cpu_count() or 1)
    device = pick_device(cfg)
    dtype = pick_precision(cfg, device)
    prep = prepare(data_dir, cfg, log)
    if state is not None and state["dataset_hash"] != prep.dataset_hash:
        raise BinsightError("the dataset changed since this run started (its hash differs)", file=data_dir)
    torch.manual_seed(cfg.seed)
    models = build_models(cfg, len(prep.obj.keypoints))
    cl, unsafe = pick_channels_last(cfg, device, models)
    if unsafe:
        log(f"channels_last off: oneDNN's NHWC backward corrupts memory on {unsafe[0]} "
            f"(1x1 strided, < {ONEDNN_NHWC_MIN_CHANNELS} input channels; oneDNN#6035)")
    log(
        f"device {device}, precision {'bf16 autocast' if dtype else 'fp32'}, channels_last {cl}, "
        f"{torch.get_num_threads()} threads"
    )
    if state is None:
        state = _new_state(config, data_dir, prep)
        if init is not None:
            state["init"] = init_from(Path(init), models, config, prep.obj)
            log(f"initialised from {init} (its step {state['init']['global_step']})")
        run.mkdir(parents=True, exist_ok=True)
        atomic.write_json(run / "config.json", config_to_dict(config))
    else:
        for k, m in models.items():
            m.load_state_dict(state["models"][k])
        torch.set_rng_state(state["rng"]["torch"])
        np.random.set_state(state["rng"]["numpy"])
        random.setstate(state["rng"]["python"])
    for m in models.values():
        m.to(device)
        if cl:
            m.to(memory_format=torch.channels_last)
    return _Run(run, state, models, cfg, prep, device, dtype, cl, log, on_step)


def _new_state(config: Config, data_dir: Path, prep) -> dict[str, Any]:
    return {
        "version": 1,
        "config": config_to_dict(config),
        "dataset_hash": prep.dataset_hash,
        "data_dir": str(data_dir.resolve()),
        "object": prep.obj.__dict__ | {"keypoints": prep.obj.keypoints.tolist()},
        "split": {"train_scenes": prep.train_scenes, "val_scenes": prep.val_scenes},
        "stage": 0,
        "epoch": 0,
        "pos": 0,
        "global_step": 0,
        "optimizer": None,
        "scheduler": None,
        "history": [],
        "finished": False,
    }


def stage_epochs(sc: StageConfig, steps_per_epoch: int) -> int:
    """The stage's epochs: its own, or the fewest that reach its step budget."""
    return sc.epochs if not sc.steps else max(1, math.ceil(sc.steps / max(steps_per_epoch, 1)))


def _train_stage(tr: _Run, si: int, name: str, sig: _Signals) -> None:
    """One network's epochs, from where the state says this stage stands."""
    state, cfg, prep = tr.state, tr.cfg, tr.prep
    sc: StageConfig = getattr(cfg, name)
    data = prep.kp_data if name == "keypoints" else prep.det_data
    items = data.patches if name == "keypoints" else data.images
    tr_idx, va_idx = _indices(items, prep.train_scenes), _indices(items, prep.val_scenes)
    if sc.epochs == 0 or len(tr_idx) == 0:
        tr.log(f"{name}: skipped ({'0 epochs' if sc.epochs == 0 else 'no training data'})")
        state.update(stage=si + 1, epoch=0, pos=0, optimizer=None, scheduler=None)
        return
    model = tr.models[name]
    bs = min(sc.batch_size, len(tr_idx))
    steps = len(tr_idx) // bs
    epochs = stage_epochs(sc, steps)
    opt = torch.optim.AdamW(model.parameters(), lr=sc.lr, weight_decay=sc.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_lambda(sc, steps * epochs))
    if state["optimizer"] is not None:
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
    from tqdm import tqdm

    bar = tqdm(total=steps * epochs, initial=state["epoch"] * steps + state["pos"], desc=name, unit="step",
               disable=not cfg.progress, dynamic_ncols=True)
    model.train()
    for epoch in range(state["epoch"], epochs):
        perm = np.random.default_rng([cfg.seed, si, epoch, 99]).permutation(tr_idx)
        losses = _train_epoch(tr, name, model, opt, sched, data, perm[: steps * bs], bs, epoch, bar, sig)
        if (epoch + 1) % cfg.val_every == 0 or epoch + 1 == epochs:
            _validate_epoch(tr, name, model, data, va_idx, epoch, epochs, losses, bar)
        state.update(epoch=epoch + 1, pos=0)
        tr.snapshot(opt, sched)
    bar.close()
    state.update(stage=si + 1, epoch=0, pos=0, optimizer=None, scheduler=None)


def _train_epoch(tr: _Run, name: str, model, opt, sched, data, perm: np.ndarray, bs: int, epoch: int, bar,
                 sig: _Signals) -> list[float]:
    """The epoch's steps from the state's position; a caught signal saves a checkpoint and stops."""
    state, cfg = tr.state, tr.cfg
    loss_fn = keypoint_loss if name == "keypoints" else detector_loss
    losses: list[float] = []
    for pos in range(state["pos"], len(perm) // bs):
        t0 = time.perf_counter()
        chunk = perm[pos * bs : (pos + 1) * bs]
        batch = _to_torch(ds.stack([data.item(int(i), epoch, train=True) for i in chunk]), tr.device, tr.cl)
        losses.append(optimisation_step(model, opt, batch, loss_fn, cfg, tr.device, tr.dtype))
        sched.step()
        state.update(epoch=epoch, pos=pos + 1, global_step=state["global_step"] + 1)
        bar.update(1)
        bar.set_postfix(loss=f"{losses[-1]:.4f}", crops_s=f"{bs / (time.perf_counter() - t0):.1f}")
        if state["global_step"] % cfg.checkpoint_every == 0:
            tr.snapshot(opt, sched)
        if tr.on_step is not None:
            tr.on_step(name, state["global_step"])
        if sig.caught is not None:
            tr.snapshot(opt, sched)
            bar.close()
            tr.log(f"interrupted (signal {sig.caught}): checkpoint saved to {tr.run / CHECKPOINT}")
            raise TrainingInterrupted()
    return losses


def _validate_epoch(tr: _Run, name: str, model, data, va_idx, epoch: int, epochs: int, losses: list[float],
                    bar) -> None:
    """The validation split's metrics after an epoch, into the history and metrics.json."""
    validate = _validate_keypoints if name == "keypoints" else _validate_detector
    val = validate(model, data, va_idx, tr.cfg, tr.device, tr.dtype, tr.cl)
    # A resumed epoch only saw the losses after the resume point; both are honest means.
    row = {
        "stage": name,
        "epoch": epoch + 1,
        "step": tr.state["global_step"],
        "train_loss": float(np.mean(losses)) if losses else float("nan"),
        "val": val,
    }
    tr.state["history"].append(row)
    bar.write(
        f"{name} epoch {epoch + 1}/{epochs}: loss {row['train_loss']:.4f} "
        + " ".join(f"{k} {v:.3f}" for k, v in val.items() if isinstance(v, float))
    )
    write_metrics(tr.run, tr.state["history"])
