"""``fit(cfg)``: train one variant of the world model on one dataset with Lightning (SPEC section 6).

The data are the dataset's training episodes (trajectory-level split, seed ``split_seed``, 10% held
out), every clip start of every training episode once per epoch in a seeded order; actions are
z-scored with the training split's statistics. Optimiser AdamW (preset lr, weight decay 1e-3), gradient
clipping 1.0, linear warm-up + cosine per step, bf16 mixed precision on GPU and float32 on CPU.

``out`` receives ``train_config.json`` at the start, ``epoch_NNN.ckpt`` and a ``losses.csv`` row after
every epoch (through Lightning's logger interface; with ``logger="tensorboard"`` the same rows also go
to TensorBoard event files under ``out/tensorboard``), ``resume.ckpt`` every ``resume_every_steps``
steps and at epoch ends (``dalewm.training.resume``: a rerun of the same configuration continues from
it), and ``train_result.json`` only when all epochs finished: its presence tells a finished job from an
interrupted one (``read_train_result``).

``devices`` > 1 trains one model data-parallel in that many processes of this node
(``dalewm.training.data_parallel`` starts them; Lightning's "ddp" strategy in each, NCCL on GPUs, gloo
on the CPU). ``batch_size`` stays the global batch: each process takes its batch_size / devices clips
of every batch of the one-process order, BatchNorm and SIGReg use the statistics of the global batch,
and DDP's averaging of equal shards' gradients gives the global batch's gradient, so the run trains the
one-process model up to float rounding (and its dropout masks, drawn per process). Only rank 0 writes
``out``; the caller's ``on_epoch`` and ``on_progress`` run in the caller's process.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from dalewm import numerics
from dalewm.data.clips import ClipDataset
from dalewm.data.dataset import Dataset, Split, open_dataset, split_episodes
from dalewm.data.normalization import NormStats
from dalewm.errors import InputError
from dalewm.model.checkpoint import initialise_from, load_checkpoint, save_checkpoint
from dalewm.model.seeding import stream_seed
from dalewm.model.sigreg import SIGReg
from dalewm.model.world_model import LeWorldModel, state_fingerprint
from dalewm.results import Metric, StageResult
from dalewm.training.config import TrainConfig
from dalewm.training.data import train_loader, val_loader
from dalewm.training.data_parallel import run_processes
from dalewm.training.global_batchnorm import use_global_batchnorm
from dalewm.training.module import NonFiniteLossError, WorldModelModule
from dalewm.training.batchnorm import BatchNormRecalibration
from dalewm.training.progress import ProgressReports, StderrProgressBar
from dalewm.training.recorder import CSV_NAME, TENSORBOARD_DIR, EpochRecorder, check_logger, epoch_loggers
from dalewm.training.resume import RESUME_NAME, SaveResumeState, resume_state
from dalewm.version import code_version

RESULT_NAME = "train_result.json"
CONFIG_NAME = "train_config.json"

__all__ = ["TrainConfig", "TrainResult", "NonFiniteLossError", "fit", "read_train_result", "checkpoint_path"]


def checkpoint_path(out: str | os.PathLike, epoch: int) -> Path:
    return Path(out) / f"epoch_{int(epoch):03d}.ckpt"


@dataclass
class TrainResult:
    """What a finished training job hands back (and writes to ``out/train_result.json``)."""

    out: Path
    config: dict                       # the TrainConfig fields
    resolved: dict                     # preset sizes, weights, lr, batch size, steps, device, precision
    checkpoints: dict[int, Path]       # epoch (1..E) -> checkpoint path
    losses: dict[str, list[float]]     # loss name -> one value per epoch (incl. val_loss_pred when validated)
    clips_per_second: float            # training clips per second of training time, over all epochs
    total_steps: int
    steps_per_epoch: list[int]
    stage: StageResult = field(repr=False)

    def to_dict(self) -> dict:
        return {
            "complete": True, "out": str(self.out), "config": self.config, "resolved": self.resolved,
            "checkpoints": {str(k): str(v) for k, v in self.checkpoints.items()},
            "losses": self.losses, "clips_per_second": self.clips_per_second, "total_steps": self.total_steps,
            "steps_per_epoch": self.steps_per_epoch,
            "stage": {"stage": self.stage.stage,
                      "arrays": {k: {"dims": list(d), "values": np.asarray(v).tolist()}
                                 for k, (d, v) in self.stage.arrays.items()},
                      "metrics": {k: m.to_dict() for k, m in self.stage.metrics.items()},
                      "attrs": self.stage.attrs},
        }

    @staticmethod
    def from_dict(d: dict) -> "TrainResult":
        s = d["stage"]
        stage = StageResult(s["stage"], attrs=dict(s["attrs"]))
        for k, a in s["arrays"].items():
            stage.add_array(k, tuple(a["dims"]), np.asarray(a["values"]))
        stage.metrics.update({k: Metric.from_dict(m) for k, m in s["metrics"].items()})
        return TrainResult(
            out=Path(d["out"]), config=dict(d["config"]), resolved=dict(d["resolved"]),
            checkpoints={int(k): Path(v) for k, v in d["checkpoints"].items()},
            losses={k: [float(x) for x in v] for k, v in d["losses"].items()},
            clips_per_second=float(d["clips_per_second"]), total_steps=int(d["total_steps"]),
            steps_per_epoch=[int(x) for x in d["steps_per_epoch"]], stage=stage,
        )


def read_train_result(out: str | os.PathLike) -> TrainResult | None:
    """The result of a finished run in ``out``, or None if there is none (never run, or interrupted)."""
    path = Path(out) / RESULT_NAME
    if not path.is_file():
        return None
    try:
        d = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(str(path), "train result", f"unreadable ({type(exc).__name__})") from exc
    if not d.get("complete"):
        return None
    result = TrainResult.from_dict(d)
    # the run's files are where its result is now (a store moved or mounted elsewhere keeps its runs)
    root = Path(out)
    result.out = root
    result.checkpoints = {e: root / p.name for e, p in result.checkpoints.items()}
    result.stage.attrs["checkpoints"] = {str(e): str(p) for e, p in result.checkpoints.items()}
    return result


def _write_json(path: Path, payload: dict) -> None:
    tmp = path.parent / f".{path.name}.tmp"
    with open(tmp, "w") as f:
        json.dump(payload, f, indent=1, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _run_files(out: Path) -> list[Path]:
    """The files and folders a training run writes into ``out`` (nothing else there is touched)."""
    return [p for p in out.glob("*") if p.name in (RESULT_NAME, CONFIG_NAME, CSV_NAME, TENSORBOARD_DIR, RESUME_NAME,
                                                    f".{RESUME_NAME}.tmp")
            or (p.name.startswith("epoch_") and p.suffix == ".ckpt")] if out.is_dir() else []


def _remove(paths: list[Path]) -> None:
    for p in paths:
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink(missing_ok=True)


def _prepare_out(cfg: TrainConfig) -> tuple[Path, Path | None]:
    """``out`` ready for the run, and the resumable state it continues from (None: from step 0). An
    interrupted run of the same configuration is resumed unless ``resume`` is off; anything else in
    ``out`` is replaced only with ``overwrite``."""
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise InputError(str(out), "out", "exists and is not a directory")
    finished = (out / RESULT_NAME).exists()
    state = resume_state(out, cfg, CONFIG_NAME) if cfg.resume and not finished else None
    if state is not None:
        if not os.access(out, os.W_OK):
            raise InputError(str(out), "out", "directory is not writable")
        return out, state
    ours = _run_files(out)
    if ours and not cfg.overwrite:
        kind = "a finished" if finished else "an interrupted"
        raise InputError(str(out), "out", f"already holds {kind} training run (set overwrite to replace it)")
    _remove(ours)
    out.mkdir(parents=True, exist_ok=True)
    if not os.access(out, os.W_OK):
        raise InputError(str(out), "out", "directory is not writable")
    return out, None


def _device_and_precision(cfg: TrainConfig) -> tuple[str, str]:
    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise InputError("train config", "device", "cuda requested but no CUDA device is available")
    device = cfg.device if cfg.device != "auto" else ("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cuda" and cfg.devices > torch.cuda.device_count():
        raise InputError("train config", "devices", f"{cfg.devices} processes need {cfg.devices} GPUs, "
                                                    f"{torch.cuda.device_count()} visible")
    precision = cfg.precision if cfg.precision != "auto" else ("bf16-mixed" if device == "cuda" else "32")
    return device, precision


@dataclass
class _Inputs:
    """Everything a run needs, checked before anything in ``out`` is touched."""

    ds: Dataset
    split: Split
    stats: NormStats
    train_clips: ClipDataset
    val_clips: ClipDataset | None
    model: LeWorldModel
    device: str
    precision: str


def _check_inputs(cfg: TrainConfig) -> _Inputs:
    check_logger(cfg.logger)
    mcfg = cfg.world_model_config()
    ds = open_dataset(cfg.dataset)
    if ds.resolution != mcfg.resolution:
        raise InputError(cfg.dataset, "resolution",
                         f"dataset frames are {ds.resolution}px but preset {cfg.preset} needs {mcfg.resolution}px")
    split = split_episodes(ds.num_episodes, seed=cfg.split_seed, val_fraction=cfg.val_fraction)
    stats = ds.norm_stats(split.train)
    try:
        train_clips = ClipDataset(ds, split.train, stats)
    except ValueError as exc:
        raise InputError(cfg.dataset, "episode_length", f"no training clip: {exc}") from exc
    global_batch = min(mcfg.batch_size, len(train_clips))
    if global_batch % cfg.devices:
        raise InputError(cfg.dataset, "devices", f"the global batch of {global_batch} clips (batch_size, at most "
                                                 f"the {len(train_clips)} training clips) does not split into "
                                                 f"{cfg.devices} equal per-process batches")
    try:
        val_clips = ClipDataset(ds, split.val, stats) if cfg.max_val_steps != 0 else None
    except ValueError:
        val_clips = None  # held-out episodes too short for a clip: no validation loss
    device, precision = _device_and_precision(cfg)
    model = LeWorldModel(mcfg, ds.raw_action_dim, cfg.objective, seed=cfg.seed)
    if cfg.init_from is not None:
        initialise_from(model, load_checkpoint(cfg.init_from))
    return _Inputs(ds, split, stats, train_clips, val_clips, model, device, precision)


def fit(cfg: TrainConfig, on_epoch: Callable[[dict], None] | None = None,
        on_progress: Callable[[dict], None] | None = None) -> TrainResult:
    """Train ``cfg.objective`` on ``cfg.dataset``; ``on_epoch(row)`` is called with each epoch's summary row,
    ``on_progress({epoch, epochs, step, steps, loss})`` every few seconds (``ProgressReports``)."""
    inputs = _check_inputs(cfg)
    out, state = _prepare_out(cfg)  # only now, after every input check, is anything in ``out`` replaced
    if cfg.devices > 1:
        try:
            return _fit_data_parallel(cfg, out, state, on_epoch, on_progress)
        except InputError:
            _remove(_run_files(out))
            raise
    threads = torch.get_num_threads()
    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)
    try:
        return _train(cfg, inputs, out, state, on_epoch, on_progress)
    except InputError:
        # bad input found mid-run (a corrupt chunk met by the loader): no half-made run may block the rerun
        _remove(_run_files(out))
        raise
    finally:
        torch.set_num_threads(threads)


def _fit_data_parallel(cfg: TrainConfig, out: Path, state: Path | None, on_epoch: Callable[[dict], None] | None,
                       on_progress: Callable[[dict], None] | None) -> TrainResult:
    """``fit`` in ``cfg.devices`` processes; the CPU threads (``threads``, else torch's) are shared out."""
    threads = max(1, (cfg.threads or torch.get_num_threads()) // cfg.devices)
    handlers = {"epoch": on_epoch, "progress": on_progress}

    def on_event(kind: str, payload) -> None:
        if handlers.get(kind) is not None:
            handlers[kind](payload)

    run_processes(_train_process, (cfg, state, threads, on_epoch is not None, on_progress is not None), cfg.devices,
                  on_event)
    result = read_train_result(out)
    if result is None:
        raise KeyboardInterrupt(f"training in {cfg.devices} processes ended without a result")
    return result


def _train_process(rank: int, world: int, emit, cfg: TrainConfig, state: Path | None, threads: int, epochs: bool,
                   progress: bool) -> None:
    """One process of a data-parallel run (``run_processes`` sets its rank's environment)."""
    torch.set_num_threads(threads)
    inputs = _check_inputs(cfg)
    lead = rank == 0
    _train(cfg, inputs, Path(cfg.out), state, (lambda row: emit("epoch", row)) if lead and epochs else None,
           (lambda record: emit("progress", record)) if lead and progress else None, rank=rank, world=world)


def _train(cfg: TrainConfig, inputs: _Inputs, out: Path, state: Path | None,
           on_epoch: Callable[[dict], None] | None, on_progress: Callable[[dict], None] | None, rank: int = 0,
           world: int = 1) -> TrainResult:
    import lightning as L

    ds, split, stats, model = inputs.ds, inputs.split, inputs.stats, inputs.model
    train_clips, val_clips, device, precision = inputs.train_clips, inputs.val_clips, inputs.device, inputs.precision
    objective, mcfg = model.objective, model.cfg
    sigreg = SIGReg(seed=stream_seed(cfg.seed, "sigreg"), over_processes=world > 1) if objective.lambda_sig > 0 else None
    if world > 1:
        use_global_batchnorm(model)
    loader = train_loader(train_clips, mcfg.batch_size, stream_seed(cfg.seed, "data"), cfg.num_workers,
                          rank=rank, world=world)
    steps_per_epoch = len(loader) if cfg.max_steps_per_epoch is None else min(len(loader), cfg.max_steps_per_epoch)
    total_steps = steps_per_epoch * (cfg.schedule_epochs or cfg.epochs)
    warmup_steps = max(1, int(round(mcfg.warmup_fraction * total_steps)))
    module = WorldModelModule(model, sigreg, lr=mcfg.lr, weight_decay=mcfg.weight_decay, warmup_steps=warmup_steps,
                              total_steps=total_steps)
    resolved = {
        "model": mcfg.to_dict(), "weights": objective.weights, "task": ds.task, "dataset": ds.identity(),
        "raw_action_dim": ds.raw_action_dim, "train_clips": len(train_clips),
        "val_clips": len(val_clips) if val_clips is not None else 0, "steps_per_epoch": steps_per_epoch,
        "total_schedule_steps": total_steps, "warmup_steps": warmup_steps, "device": device, "precision": precision,
        "split": split.to_dict(), "code_version": code_version(), "numerics": numerics.path(),
        "init_fingerprint": model.fingerprint(), "head_init_fingerprints": {
            name: state_fingerprint(head.state_dict()) for name, head in model.heads.items()},
    }
    if world > 1:
        resolved["batch_size_per_process"] = loader.batch_size
    if rank == 0:
        _write_json(out / CONFIG_NAME, {"config": cfg.to_dict(), "resolved": resolved})
    train_meta = cfg.to_dict() | {"lr": mcfg.lr, "batch_size": mcfg.batch_size, "weight_decay": mcfg.weight_decay,
                                  "steps_per_epoch": steps_per_epoch, "warmup_steps": warmup_steps,
                                  "total_schedule_steps": total_steps, "device": device, "precision": precision}

    def save(epoch: int, global_step: int, means: dict) -> Path:
        return save_checkpoint(checkpoint_path(out, epoch), model, preset=cfg.preset, norm=stats,
                               dataset=ds.identity(), task=ds.task, epoch=epoch, global_step=global_step,
                               train=train_meta, split=split.to_dict(),
                               sigreg_state=sigreg.state() if sigreg is not None else None, losses=means)

    columns = list(module.terms) + (["val_loss_pred", "val_clips"] if val_clips is not None else [])
    recorder = EpochRecorder(columns, save, on_epoch)
    if state is not None:   # the finished epochs' rows, for losses.csv before Lightning restores the rest
        recorder.load_state_dict(_recorder_state(state))
    recalibration = [BatchNormRecalibration(loader.dataset, mcfg.batch_size, cfg.bn_recalibration_batches,
                                            stream_seed(cfg.seed, "data"), rank, world)] \
        if cfg.bn_recalibration_batches else []
    # the only draws from the global stream: dropout masks (each process its own, rank 0 one process's)
    torch.manual_seed(stream_seed(cfg.seed, "dropout") + rank)
    t0 = time.perf_counter()
    with warnings.catch_warnings(), _quiet_lightning():
        for pattern in (r".*does not have many workers.*", r".*number of training batches.*", r".*LeafSpec.*",
                        r".*limit_val_batches.*", r".*no `val_dataloader`.*"):
            warnings.filterwarnings("ignore", message=pattern)
        trainer = L.Trainer(
            accelerator="gpu" if device == "cuda" else "cpu", **_processes(device, world), precision=precision,
            max_epochs=cfg.epochs,
            limit_train_batches=steps_per_epoch, limit_val_batches=cfg.max_val_steps or 1.0, num_sanity_val_steps=0,
            gradient_clip_val=mcfg.grad_clip, gradient_clip_algorithm="norm",
            logger=epoch_loggers(out, recorder.columns, cfg.logger, recorder.rows) if rank == 0 else False,
            enable_checkpointing=False, enable_model_summary=False, enable_progress_bar=cfg.progress and rank == 0,
            use_distributed_sampler=False,
            callbacks=([StderrProgressBar()] if cfg.progress and rank == 0 else []) + recalibration
            + [recorder] + ([ProgressReports(on_progress)] if on_progress else [])
            + [SaveResumeState(out, cfg.resume_interval())],   # every process: saving is collective
        )
        trainer.fit(module, loader, val_loader(val_clips, mcfg.batch_size, cfg.num_workers) if val_clips else None,
                    ckpt_path=state, weights_only=False)
    if trainer.interrupted or len(recorder.rows) != cfg.epochs:
        raise KeyboardInterrupt(f"training stopped after {len(recorder.rows)} of {cfg.epochs} epochs")
    result = _result(cfg, resolved, recorder, out, time.perf_counter() - t0)
    if rank == 0:
        _write_json(out / RESULT_NAME, result.to_dict())
        (out / RESUME_NAME).unlink(missing_ok=True)   # finished: train_result.json tells this run from now on
    return result


def _recorder_state(state: Path) -> dict:
    """The EpochRecorder part of a resumable state (Lightning keys callback states by type name)."""
    payload = torch.load(state, map_location="cpu", weights_only=False)
    return next(v for k, v in payload["callbacks"].items() if k.startswith("EpochRecorder"))


def _processes(device: str, world: int) -> dict:
    """The Trainer's devices and strategy: one process, or ``world`` processes launched by
    ``run_processes`` (LOCAL_RANK set: Lightning's environment then starts none of its own)."""
    if world == 1:
        return {"devices": 1}
    from lightning.fabric.plugins.environments import LightningEnvironment
    from lightning.pytorch.strategies import DDPStrategy

    return {"devices": world, "strategy": DDPStrategy(cluster_environment=LightningEnvironment(),
                                                      process_group_backend="nccl" if device == "cuda" else "gloo")}


class _quiet_lightning:
    """Silence Lightning's informational lines (accelerator banners) for the duration of a fit."""

    def __enter__(self):
        self.loggers = [logging.getLogger(n) for n in ("lightning.pytorch", "lightning.fabric")]
        self.levels = [lg.level for lg in self.loggers]
        for lg in self.loggers:
            lg.setLevel(logging.WARNING)

    def __exit__(self, *exc):
        for lg, level in zip(self.loggers, self.levels):
            lg.setLevel(level)


def _result(cfg: TrainConfig, resolved: dict, recorder: EpochRecorder, out: Path, wall: float) -> TrainResult:
    rows = recorder.rows
    names = [c for c in recorder.columns if c.startswith("loss_") or c == "val_loss_pred"]
    losses = {n: [float(r[n]) for r in rows if n in r] for n in names}
    steps = [int(r["steps"]) for r in rows]
    resolved = resolved | {"data_order": [r["data_order"] for r in rows]}
    clips = sum(int(r["clips"]) for r in rows)
    train_time = sum(int(r["clips"]) / max(1e-9, float(r["clips_per_second"])) for r in rows)
    stage = StageResult("train", attrs={
        **cfg.objective.to_dict(), "preset": cfg.preset, "seed": cfg.seed,
        "split_seed": cfg.split_seed, "task": resolved["task"], "dataset": resolved["dataset"],
        "code_version": resolved["code_version"], "wall_seconds": wall, "numerics": resolved["numerics"],
        "checkpoints": {str(e): str(p) for e, p in recorder.checkpoints.items()},
        # throughput is a measurement of the machine, not a result: attrs, so reruns store equal arrays
        "epoch_clips_per_second": [float(r["clips_per_second"]) for r in rows],
        "epoch_cpu_seconds": [float(r["cpu_seconds"]) for r in rows],
    })
    stage.add_array("epoch", ("epoch",), np.arange(1, len(rows) + 1))
    stage.add_array("steps", ("epoch",), np.asarray(steps))
    for n, v in losses.items():
        if len(v) == len(rows):
            stage.add_array(n, ("epoch",), np.asarray(v))
            last_n = steps[-1] if n != "val_loss_pred" else int(rows[-1]["val_clips"])
            stage.add_metric(n, v[-1], last_n)
    return TrainResult(out=out, config=cfg.to_dict(), resolved=resolved, checkpoints=dict(recorder.checkpoints),
                       losses=losses, clips_per_second=clips / max(1e-9, train_time), total_steps=sum(steps),
                       steps_per_epoch=steps, stage=stage)
