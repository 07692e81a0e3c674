"""GPU readiness check (issue 15): the figures only a GPU shows, measured in one run and written as JSON.

Three parts, each timed and recorded with its settings:

1. **train**: collect a PushT dataset (``dalewm.data.collect``; at full size in one process per core,
   without Ray: this part needs no Ray), train the ``paper`` preset (``tiny`` with ``--tiny``) with
   ``dalewm.train.fit`` (which picks bf16-mixed on CUDA, float32 on a CPU), and report clips/s
   (``TrainResult.clips_per_second`` and the last epoch's, the steady state) and model FLOP utilisation:
   the FLOPs of one training step (forward and backward of ``LeWorldModel.losses``, the loss
   ``WorldModelModule.training_step`` trains, on one batch, counted by
   ``torch.utils.flop_counter.FlopCounterMode``) times steps/s over the card's dense bf16 peak
   (``PEAK_BF16_TFLOPS``; null on a CPU or an unknown card). A compute-only loop on one device-resident
   batch (no data loading, no Lightning) is timed beside it, so that a low MFU can be told apart as
   data-bound or compute-bound.
2. **server**: the model server (``workers.model_server``) holding the trained checkpoint, N concurrent
   PushT plan requests (start and goal frames 24 steps apart from the dataset; one ``plan`` call per
   request, all in flight together, as N lock-step episodes send them), against the one-request-at-a-time
   loop (``plan_requests`` with one request, sequentially, in this process: the LeWM way) on the same
   device: amortised ms per plan, the server's mean batch size, and the speed-up.
3. **end_to_end**: ``orchestrator evaluate`` and ``orchestrator diagnose`` (plan_real) on the checkpoint and
   the dataset as subprocesses, with exit codes and wall times. Neither command has a device option: both
   put their model server on the GPU when one is visible (evaluate: ``torch.cuda.is_available()``;
   diagnose: a GPU in the Ray runtime it starts). With ``--device cpu`` they run with
   ``CUDA_VISIBLE_DEVICES=""``. On CUDA the device memory in use is sampled while each runs, as evidence
   that the job used the GPU.

The JSON is rewritten after every part, so a run cut short keeps the parts it finished. Exit code 0 when
every part ran and both commands exited 0, 1 otherwise, 2 for bad arguments.

    bash bench/gpu_check.sh                                   # GPU sizes (estimated 4-6 minutes on one H100)
    bash bench/gpu_check.sh --device cpu --tiny --out /tmp/g.json --work /tmp/gw   # CPU, tiny sizes (~2 min)
    bash bench/gpu_check.sh --parts server,e2e                # reuse --work's dataset and checkpoint
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import threading
import time
import traceback
from contextlib import nullcontext
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
# Ray's worker processes and the CLI subprocesses inherit the environment: let them import the project
# where it is not pip-installed (a bare GPU machine with a copy of the tree)
os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep)
                                                         if p and p != str(ROOT)])
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

TASK = "pusht"
PARTS = ("train", "server", "e2e")

# Dense (no sparsity) bf16 tensor-core peaks, TFLOP/s, from NVIDIA's data sheets. Matched on the upper-cased
# torch.cuda.get_device_name(): every string of ``need`` present, none of ``avoid``; first match wins.
PEAK_BF16_TFLOPS = (
    # (need, avoid, TFLOP/s, label)
    (("H100", "PCIE"), (), 756.0, "H100 PCIe"),
    (("H100",), ("NVL", "PCIE"), 989.0, "H100 SXM"),
    (("H200",), ("NVL", "GH200"), 989.0, "H200"),
    (("A100",), (), 312.0, "A100"),
    (("L40S",), (), 362.0, "L40S"),
)

# Sizes per profile: the GPU run (default) and --tiny (CPU scale; what the test runs).
PROFILES = {
    "gpu": dict(
        preset="paper", policy="expert", episodes=100, max_steps=None, collect_workers=None,
        epochs=2, steps=200, val_steps=4, bn_batches=32, flop_warmup=3, flop_steps=10,
        requests=50, samples=300, iterations=30, elites=30, horizon=5, baseline_requests=20, repeats=2,
        e2e_episodes=2, e2e_pairs=4, e2e_candidates=64, e2e_samples=300, e2e_iterations=30, e2e_elites=30,
        e2e_workers=2, e2e_timeout=360,
    ),
    "tiny": dict(
        preset="tiny", policy="random", episodes=20, max_steps=40, collect_workers=1,
        epochs=2, steps=4, val_steps=1, bn_batches=2, flop_warmup=1, flop_steps=3,
        requests=4, samples=16, iterations=2, elites=4, horizon=5, baseline_requests=4, repeats=1,
        e2e_episodes=2, e2e_pairs=2, e2e_candidates=8, e2e_samples=16, e2e_iterations=2, e2e_elites=4,
        e2e_workers=1, e2e_timeout=300,
    ),
}


# -- arguments ---------------------------------------------------------------------------------------

def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="gpu_check", description=__doc__.split("\n\n")[0])
    p.add_argument("--device", choices=["auto", "cuda", "cpu"], default="auto",
                   help="auto: cuda when available (default)")
    p.add_argument("--tiny", action="store_true", help="CPU-scale sizes (tiny preset, 32 px, a few steps)")
    p.add_argument("--out", default="runs/gpu_check/gpu_check.json", help="the JSON file written")
    p.add_argument("--work", default="runs/gpu_check/work", help="directory for the dataset and checkpoints")
    p.add_argument("--parts", default=",".join(PARTS),
                   help="comma-separated of train,server,e2e (without train, --work's dataset and checkpoint "
                        "from an earlier run are used)")
    g = p.add_argument_group("sizes (default: the profile's, GPU or --tiny)")
    g.add_argument("--preset", choices=["tiny", "small", "paper"])
    g.add_argument("--policy", choices=["expert", "random"], help="collecting policy")
    g.add_argument("--episodes", type=int, help="PushT episodes collected")
    g.add_argument("--max-steps", type=int, help="episode step limit (default: the task's)")
    g.add_argument("--collect-workers", type=int, help="collection processes (default: cores - 2, at most 14)")
    g.add_argument("--epochs", type=int)
    g.add_argument("--steps", type=int, help="max_steps_per_epoch of the training run")
    g.add_argument("--val-steps", type=int, help="max_val_steps")
    g.add_argument("--bn-batches", type=int, help="bn_recalibration_batches")
    g.add_argument("--flop-steps", type=int, help="timed steps of the compute-only loop")
    g.add_argument("--requests", type=int, help="concurrent plan requests sent to the model server")
    g.add_argument("--samples", type=int, help="CEM samples (server part)")
    g.add_argument("--iterations", type=int, help="CEM iterations (server part)")
    g.add_argument("--elites", type=int, help="CEM elites (server part)")
    g.add_argument("--horizon", type=int, help="CEM horizon in blocks (server part)")
    g.add_argument("--baseline-requests", type=int,
                   help="of those, how many are planned one at a time for the baseline (GPU default 20)")
    g.add_argument("--repeats", type=int, help="timed rounds of the concurrent burst (the best is reported)")
    g.add_argument("--e2e-episodes", type=int, help="evaluate --episodes")
    g.add_argument("--e2e-pairs", type=int, help="diagnose --plan-real-pairs")
    g.add_argument("--e2e-workers", type=int, help="--workers of both commands")
    g.add_argument("--e2e-timeout", type=int, help="seconds each command may take")
    args = p.parse_args(argv)
    args.parts = [s for s in args.parts.split(",") if s]
    bad = [s for s in args.parts if s not in PARTS]
    if bad or not args.parts:
        p.error(f"--parts: unknown part(s) {', '.join(bad) or '(none given)'}; known: {', '.join(PARTS)}")
    sizes = dict(PROFILES["tiny" if args.tiny else "gpu"])
    for key in list(sizes):
        value = getattr(args, key, None)
        if value is not None:
            sizes[key] = value
    sizes["baseline_requests"] = min(sizes["baseline_requests"], sizes["requests"])
    for key in ("episodes", "epochs", "steps", "requests", "samples", "iterations", "horizon", "repeats",
                "baseline_requests", "e2e_episodes", "e2e_pairs", "e2e_workers", "flop_steps"):
        if int(sizes[key]) < 1:
            p.error(f"--{key.replace('_', '-')}: must be at least 1, got {sizes[key]}")
    sizes["elites"] = min(sizes["elites"], sizes["samples"])
    sizes["e2e_elites"] = min(sizes["e2e_elites"], sizes["e2e_samples"])
    if sizes["elites"] < 2:
        p.error("--samples: the CEM needs at least 2 samples (2 elites)")
    held_out = max(1, int(round(0.1 * sizes["episodes"])))  # the split's 10%: one unit per held-out trajectory
    need = max(sizes["e2e_episodes"], sizes["e2e_pairs"])
    if "e2e" in args.parts and "train" in args.parts and held_out < need:
        p.error(f"--episodes: {sizes['episodes']} episodes hold out {held_out} trajectories, the end-to-end jobs "
                f"need {need} (one per episode or pair): collect at least {10 * need}")
    args.sizes = sizes
    return args


# -- device and environment ---------------------------------------------------------------------------

def resolve_device(choice: str):
    import torch

    if choice == "cuda" and not torch.cuda.is_available():
        print("gpu_check: error: --device cuda, but torch sees no CUDA device "
              f"(torch {torch.__version__}, CUDA build {torch.version.cuda})", file=sys.stderr)
        raise SystemExit(2)
    if choice == "auto":
        choice = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device(choice)


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def device_name(device) -> str:
    import torch

    return torch.cuda.get_device_name(device) if device.type == "cuda" else cpu_model()


def bf16_peak(device) -> dict:
    """The dense bf16 peak used for MFU: TFLOP/s and the table entry, or null with the reason."""
    if device.type != "cuda":
        return {"tflops": None, "matched": None, "note": "no MFU on a CPU"}
    name = device_name(device).upper()
    for need, avoid, tflops, label in PEAK_BF16_TFLOPS:
        if all(s in name for s in need) and not any(s in name for s in avoid):
            return {"tflops": tflops, "matched": label,
                    "note": "dense bf16 tensor-core peak from NVIDIA's data sheet (no sparsity)"}
    known = ", ".join(f"{label} {t:g}" for _, _, t, label in PEAK_BF16_TFLOPS)
    return {"tflops": None, "matched": None,
            "note": f"no dense bf16 peak known for {device_name(device)!r} (table: {known} TFLOP/s); "
                    "MFU left null: divide achieved_tflops by the card's peak"}


def environment(device) -> dict:
    import torch

    from dalewm.version import code_version

    env = {"device": device_name(device), "device_type": device.type, "torch": torch.__version__,
           "cuda_build": torch.version.cuda, "python": platform.python_version(), "host_cpus": os.cpu_count(),
           "cpu": cpu_model(), "code_version": code_version(),
           "float32_matmul_precision": torch.get_float32_matmul_precision()}
    if device.type == "cuda":
        props = torch.cuda.get_device_properties(device)
        env["gpu"] = {"name": props.name, "capability": f"{props.major}.{props.minor}",
                      "memory_gib": round(props.total_memory / 2 ** 30, 1),
                      "multiprocessors": props.multi_processor_count}
    return env


def sync(device) -> None:
    import torch

    if device.type == "cuda":
        torch.cuda.synchronize(device)


_RAY = {"up": False}


def ensure_ray(device) -> None:
    from workers.runtime import init_ray

    if not _RAY["up"]:
        init_ray(num_cpus=os.cpu_count() or 1, num_gpus=1 if device.type == "cuda" else 0)
        _RAY["up"] = True


def stop_ray() -> None:
    from workers.runtime import shutdown_ray

    if _RAY["up"]:
        shutdown_ray()
        _RAY["up"] = False


# -- part 1: training throughput -----------------------------------------------------------------------

def collect(sizes: dict, resolution: int, out: Path) -> dict:
    from dalewm.data.collect import CollectConfig, chunk_indices, collect_range, write_dataset
    from dalewm.data.dataset import open_dataset

    cfg = CollectConfig(task=TASK, policy=sizes["policy"], episodes=sizes["episodes"], resolution=resolution,
                        seed=0, max_steps=sizes["max_steps"])
    workers = sizes["collect_workers"] or max(1, min(14, (os.cpu_count() or 1) - 2))
    t0 = time.perf_counter()
    if workers == 1:  # in this process, for a few tiny episodes
        chunks = ((idx, collect_range(cfg, idx)) for idx in chunk_indices(cfg.episodes, 8))
        write_dataset(cfg, out, chunks, overwrite=True)
    else:
        # processes rather than Ray, so that this part needs no Ray (the same episodes: seeds are per episode)
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {pool.submit(collect_range, cfg, idx): idx for idx in chunk_indices(cfg.episodes, 1)}
            write_dataset(cfg, out, ((futures[f], f.result()) for f in as_completed(futures)), overwrite=True)
    wall = time.perf_counter() - t0
    ds = open_dataset(out)
    return {"path": str(out), "task": TASK, "policy": cfg.policy, "episodes": cfg.episodes, "resolution": resolution,
            "max_steps": cfg.resolved_max_steps(), "workers": workers, "steps": int(ds.attrs["num_steps"]),
            "wall_s": wall}


class _FramesOnDemand:
    """A dataset whose ``pixels`` reads only the rows asked for (``Dataset.frames``), so that one batch
    does not load every frame of a large dataset again; everything else is the dataset's."""

    class _Rows:
        def __init__(self, ds):
            self.ds = ds

        def __getitem__(self, rows):
            import numpy as np

            rows = np.asarray(rows, dtype=np.int64)
            unique, inverse = np.unique(rows.ravel(), return_inverse=True)
            frames = self.ds.frames(unique)[inverse]
            return frames.reshape(*rows.shape, *frames.shape[1:])

    def __init__(self, ds):
        self._ds = ds
        self.pixels = self._Rows(ds)

    def __getattr__(self, name):
        return getattr(self._ds, name)


def _batch_and_model(tcfg, ds_path, device):
    """A fresh model of the run's configuration, its regulariser and the run's first training batch (the
    same seeded order), all on ``device``."""
    import torch

    from dalewm.data.clips import ClipDataset
    from dalewm.data.dataset import open_dataset, split_episodes
    from dalewm.model.seeding import stream_seed
    from dalewm.model.sigreg import SIGReg
    from dalewm.model.world_model import LeWorldModel
    from dalewm.training.data import train_loader

    mcfg, weights = tcfg.world_model_config(), tcfg.objective
    ds = open_dataset(ds_path)
    split = split_episodes(ds.num_episodes, seed=tcfg.split_seed, val_fraction=tcfg.val_fraction)
    clips = ClipDataset(_FramesOnDemand(ds), split.train, ds.norm_stats(split.train))
    model = LeWorldModel(mcfg, ds.raw_action_dim, weights, seed=tcfg.seed).to(device).train()
    sigreg = SIGReg(seed=stream_seed(tcfg.seed, "sigreg")).to(device) if weights.lambda_sig > 0 else None
    batch = next(iter(train_loader(clips, mcfg.batch_size, stream_seed(tcfg.seed, "data"))))
    batch = {k: (v.to(device) if torch.is_tensor(v) else v) for k, v in batch.items()}
    return model, sigreg, batch, mcfg


def _autocast(device, precision: str):
    import torch

    if precision.startswith("bf16"):
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return nullcontext()


def count_step_flops(model, sigreg, batch, device, precision: str) -> float:
    """FLOPs of forward + backward of the training loss on one batch (matmuls, convolutions, attention)."""
    import torch
    from torch.nn.attention import SDPBackend, sdpa_kernel
    from torch.utils.flop_counter import FlopCounterMode

    model.zero_grad(set_to_none=True)
    # the math backend spells attention out as matmuls, which the counter counts on every device (it has no
    # formula for the CPU's fused kernel); the count is a property of the model, not of the kernel
    with sdpa_kernel(SDPBackend.MATH), FlopCounterMode(display=False) as counter:
        with _autocast(device, precision):
            out = model.losses(batch, sigreg)
        out["loss_total"].backward()
    model.zero_grad(set_to_none=True)
    del out
    if device.type == "cuda":
        torch.cuda.empty_cache()
    return float(counter.get_total_flops())


def compute_only_rate(model, sigreg, batch, mcfg, device, precision: str, warmup: int, steps: int) -> dict:
    """Optimiser steps/s on one device-resident batch: the training step without data loading or Lightning
    (AdamW, gradient clipping, the per-step loss read-back the Lightning module does)."""
    import torch

    opt = torch.optim.AdamW(model.parameters(), lr=mcfg.lr, weight_decay=mcfg.weight_decay)

    def step():
        with _autocast(device, precision):
            out = model.losses(batch, sigreg)
        torch.stack([v.detach().float() for v in out.values()]).cpu()
        opt.zero_grad(set_to_none=True)
        out["loss_total"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), mcfg.grad_clip)
        opt.step()

    for _ in range(warmup):
        step()
    sync(device)
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    sync(device)
    wall = time.perf_counter() - t0
    peak_mem = torch.cuda.max_memory_allocated(device) / 2 ** 30 if device.type == "cuda" else None
    return {"warmup_steps": warmup, "steps": steps, "wall_s": wall, "steps_per_second": steps / wall,
            "clips_per_second": steps * int(batch["actions"].shape[0]) / wall, "peak_memory_gib": peak_mem}


def part_train(args, device, work: Path, rec: dict) -> dict:
    import torch

    from dalewm.model.config import PRESETS
    from dalewm.train import TrainConfig, fit
    from dalewm.model.objective import VARIANTS

    sizes = args.sizes
    preset = sizes["preset"]
    resolution = PRESETS[preset].resolution
    rec["settings"] = {k: sizes[k] for k in ("preset", "policy", "episodes", "max_steps", "epochs", "steps",
                                             "val_steps", "bn_batches")} | {"variant": "dalewm", "task": TASK}
    rec["collect"] = collect(sizes, resolution, work / TASK)
    tcfg = TrainConfig(dataset=rec["collect"]["path"], out=str(work / "train"), preset=preset,
                       objective=VARIANTS["dalewm"], epochs=sizes["epochs"], max_steps_per_epoch=sizes["steps"], max_val_steps=sizes["val_steps"],
                       bn_recalibration_batches=sizes["bn_batches"], device=device.type, seed=0, overwrite=True)
    t0 = time.perf_counter()
    result = fit(tcfg)
    rec["fit_wall_s"] = time.perf_counter() - t0
    resolved = result.resolved
    batch_size = int(resolved["model"]["batch_size"])
    precision = str(resolved["precision"])
    epoch_rates = [float(x) for x in result.stage.attrs["epoch_clips_per_second"]]
    steady = epoch_rates[-1]
    rec["settings"].update({"batch_size": batch_size, "device": resolved["device"], "precision": precision,
                            "lr": float(resolved["model"]["lr"]), "train_clips": int(resolved["train_clips"])})
    rec.update({
        "checkpoint": str(result.checkpoints[max(result.checkpoints)]), "dataset": rec["collect"]["path"],
        "steps_per_epoch": result.steps_per_epoch, "total_steps": result.total_steps,
        "clips_per_second": float(result.clips_per_second),
        "epoch_clips_per_second": epoch_rates,
        "steady_clips_per_second": steady,
        "steady_steps_per_second": steady / batch_size,
        "steady_note": "the last epoch's rate (the first includes warm-up); clips_per_second is over all epochs "
                       "(TrainResult.clips_per_second); both count data loading and Lightning",
        "final_losses": {k: v[-1] for k, v in result.losses.items() if v},
    })
    del result
    if device.type == "cuda":  # what the Lightning run left cached, before the FLOP count's model
        import gc

        gc.collect()
        torch.cuda.empty_cache()
    peak = bf16_peak(device)
    rec["peak_bf16_tflops"], rec["peak_matched"], rec["peak_note"] = peak["tflops"], peak["matched"], peak["note"]
    try:
        model, sigreg, batch, mcfg = _batch_and_model(tcfg, rec["collect"]["path"], device)
        flops = count_step_flops(model, sigreg, batch, device, precision)
        rec["flops_per_step"] = flops
        rec["flops_note"] = ("torch.utils.flop_counter.FlopCounterMode over forward + backward of "
                             "LeWorldModel.losses (what WorldModelModule.training_step trains) on one batch of "
                             f"{batch_size} clips; matmuls, convolutions and attention (math SDPA backend); "
                             "elementwise work and the optimiser step not counted")
        achieved = flops * rec["steady_steps_per_second"] / 1e12
        rec["achieved_tflops"] = achieved
        rec["mfu"] = achieved / peak["tflops"] if peak["tflops"] else None
        if device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(device)
        co = compute_only_rate(model, sigreg, batch, mcfg, device, precision, args.sizes["flop_warmup"],
                               args.sizes["flop_steps"])
        co["achieved_tflops"] = flops * co["steps_per_second"] / 1e12
        co["mfu"] = co["achieved_tflops"] / peak["tflops"] if peak["tflops"] else None
        co["note"] = "one device-resident batch, AdamW + clipping + loss read-back, no data loading or Lightning"
        rec["compute_only"] = co
        del model, sigreg, batch
    except Exception:  # noqa: BLE001 - the throughput figures above stand without the FLOP count
        rec["flops_error"] = traceback.format_exc()[-3000:]
        rec.setdefault("mfu", None)
    if device.type == "cuda":
        torch.cuda.empty_cache()
    return rec


# -- part 2: the model server with concurrent plan requests ----------------------------------------------

def plan_requests_from_dataset(ds, n: int, cem, normalizer, seed_base: int = 0) -> list:
    """``n`` requests whose start and goal are dataset frames 24 steps apart (goals as in the evaluation)."""
    import numpy as np

    from dalewm.data.episodes import GOAL_OFFSET
    from dalewm.observations import Observations
    from dalewm.planning.requests import PlanRequest

    eligible = np.flatnonzero(np.asarray(ds.episode_length) > GOAL_OFFSET)
    if not len(eligible):
        raise RuntimeError(f"no episode of {ds.path} is longer than {GOAL_OFFSET} steps")
    rng = np.random.default_rng(seed_base)
    reqs = []
    for i in range(n):
        e = int(eligible[i % len(eligible)])
        start = int(rng.integers(0, int(ds.episode_length[e]) - GOAL_OFFSET))
        rows = np.array([ds.row(e, start), ds.row(e, start + GOAL_OFFSET)])
        pixels, states = ds.frames(rows), ds.state[rows]
        start_obs = Observations(np.ascontiguousarray(pixels[:1]), np.ascontiguousarray(states[:1]))
        goal_obs = Observations(np.ascontiguousarray(pixels[1:]), np.ascontiguousarray(states[1:]))
        # the planner configuration is the fourth field (``cem``, or ``solver`` where several solvers exist)
        reqs.append(PlanRequest(start_obs, goal_obs, seed_base + i, cem, normalizer=normalizer))
    return reqs


def part_server(args, device, ckpt_path: str, ds_path: str, rec: dict) -> dict:
    import numpy as np
    import ray

    from dalewm.data.dataset import open_dataset
    from dalewm.envs import make
    from dalewm.model.checkpoint import load_checkpoint
    from dalewm.planning.actions import task_normalizer
    from dalewm.planning.cem import CEMConfig
    from dalewm.planning.planner import plan_requests
    from workers.model_server import start_model_server, stop_model_server

    s = args.sizes
    cem = CEMConfig(samples=s["samples"], iterations=s["iterations"], elites=s["elites"], horizon=s["horizon"],
                    receding_horizon=s["horizon"])
    warm_cem = CEMConfig(samples=s["samples"], iterations=1, elites=s["elites"], horizon=s["horizon"],
                         receding_horizon=s["horizon"])  # the same shapes: kernels and allocations warmed
    n, n_base = s["requests"], min(s["baseline_requests"], s["requests"])
    rec["settings"] = {"requests": n, "cem": cem.to_dict(), "baseline_requests": n_base, "repeats": s["repeats"],
                       "checkpoint": ckpt_path, "max_wait_ms": 50.0, "max_batch": max(64, n),
                       "requests_from": "dataset frames: start row and start + 24 of an episode (not MPC episodes)"}
    ds = open_dataset(ds_path)
    ckpt = load_checkpoint(ckpt_path)
    task = make(ds.task, resolution=ds.resolution)
    try:
        normalizer = task_normalizer(task, ckpt.norm)
    finally:
        task.close()
    requests = plan_requests_from_dataset(ds, n, cem, normalizer)
    warm = plan_requests_from_dataset(ds, n, warm_cem, normalizer, seed_base=10 ** 6)

    # (a) N requests in flight together through the model server
    ensure_ray(device)
    t0 = time.perf_counter()
    server = start_model_server({"model": {"kind": "checkpoint", "path": ckpt_path}},
                                num_gpus=1 if device.type == "cuda" else 0, max_batch=max(64, n), max_wait_ms=50.0)
    try:
        ready = ray.get(server.ready.remote())
        rec["server_start_s"] = time.perf_counter() - t0
        ray.get([server.plan.remote("model", [r]) for r in warm])
        rounds = []
        for _ in range(s["repeats"]):
            before = ray.get(server.stats.remote())
            t = time.perf_counter()
            served = [answer[0] for answer in ray.get([server.plan.remote("model", [r]) for r in requests])]
            wall = time.perf_counter() - t
            after = ray.get(server.stats.remote())
            plans = after["plans_served"] - before["plans_served"]
            batches = after["batches"] - before["batches"]
            hist = {int(k): after["batch_size_histogram"].get(k, 0) - before["batch_size_histogram"].get(k, 0)
                    for k in after["batch_size_histogram"]}
            rounds.append({"wall_s": wall, "ms_per_plan": 1000.0 * wall / n, "plans": plans, "batches": batches,
                           "mean_batch_size": plans / batches if batches else 0.0,
                           "batch_size_histogram": {str(k): v for k, v in sorted(hist.items()) if v},
                           "compute_s": after["compute_s"] - before["compute_s"]})
        stats = ray.get(server.stats.remote())
    finally:
        stop_model_server(server)
    best = min(rounds, key=lambda r: r["wall_s"])
    rec["concurrent"] = {
        "device": ready["device"], "requests_per_call": stats["requests_per_call"].get("model"),
        "ms_per_plan": best["ms_per_plan"], "mean_batch_size": best["mean_batch_size"], "rounds": rounds,
        "server_stats": {k: stats[k] for k in ("plans_served", "batches", "mean_batch_size", "batch_size_histogram",
                                               "latency_p50_s", "latency_p95_s", "compute_s", "serving_s",
                                               "gpu_ids")},
        "note": "ms_per_plan: wall time from sending all N plan calls to the last answer, over N (best round); "
                "plans_served and batches count the warm-up too",
    }

    # (b) one request at a time in this process, the LeWM way
    model = ckpt.world_model(device)
    plan_requests(model, warm[:1])
    times, sequential = [], []
    for r in requests[:n_base]:
        sync(device)
        t = time.perf_counter()
        sequential.extend(plan_requests(model, [r]))
        sync(device)
        times.append(time.perf_counter() - t)
    base_ms = 1000.0 * float(np.mean(times))
    diffs = [float(np.max(np.abs(a.plan - b.plan))) for a, b in zip(served, sequential)]
    rec["sequential"] = {"device": str(model.device), "requests": n_base, "ms_per_plan": base_ms,
                         "ms_per_plan_median": 1000.0 * float(np.median(times)), "wall_s": float(np.sum(times))}
    rec["speedup"] = base_ms / best["ms_per_plan"]
    rec["plans_max_abs_diff"] = max(diffs) if diffs else None
    rec["plans_identical"] = bool(diffs) and max(diffs) == 0.0
    rec["ms_per_plan"], rec["mean_batch_size"] = best["ms_per_plan"], best["mean_batch_size"]
    rec["plans_served"] = stats["plans_served"]
    del model
    if device.type == "cuda":
        import torch

        torch.cuda.empty_cache()
    return rec


# -- part 3: end to end through the CLI ---------------------------------------------------------------

class GpuMemoryWatch:
    """Samples the device's memory in use (all processes: cudaMemGetInfo) while another process runs."""

    def __init__(self, device, interval_s: float = 0.25):
        self.device, self.interval = device, interval_s
        self.before = self.peak = None
        self._stop = threading.Event()
        self._thread = None

    def _used_mib(self) -> float:
        import torch

        free, total = torch.cuda.mem_get_info(self.device)
        return (total - free) / 2 ** 20

    def _run(self):
        while not self._stop.wait(self.interval):
            self.peak = max(self.peak, self._used_mib())

    def __enter__(self):
        if self.device.type == "cuda":
            self.before = self.peak = self._used_mib()
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def record(self) -> dict:
        if self.before is None:
            return {"gpu_memory_note": "not sampled (not on CUDA)"}
        grew = self.peak - self.before
        return {"gpu_memory_used_mib_before": round(self.before, 1), "gpu_memory_used_mib_peak": round(self.peak, 1),
                "ran_on_gpu": grew > 200.0,
                "gpu_memory_note": "device-wide memory in use sampled every 0.25 s while the job ran; over 200 MiB "
                                   "above the level before means another process (its model server) used the GPU"}


def _json_tail(text: str):
    """The JSON document the command printed last (stdout may carry other lines before it)."""
    text = text.strip()
    for start in [0] + [i for i, c in enumerate(text) if c == "{" and (i == 0 or text[i - 1] == "\n")]:
        try:
            return json.loads(text[start:])
        except ValueError:
            continue
    return None


def run_cli(name: str, argv: list[str], device, timeout_s: int) -> dict:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    if device.type == "cpu":
        env["CUDA_VISIBLE_DEVICES"] = ""
    cmd = [sys.executable, "-m", "orchestrator.cli", name, *argv]
    rec = {"command": " ".join(["orchestrator", name, *argv]), "device_option": None,
           "device_note": ("no device flag: the command puts its model server on the GPU when one is visible"
                           + (" (run with CUDA_VISIBLE_DEVICES='' for --device cpu)" if device.type == "cpu" else ""))}
    t0 = time.perf_counter()
    with GpuMemoryWatch(device) as watch:
        try:
            proc = subprocess.run(cmd, cwd=str(ROOT), env=env, capture_output=True, text=True, timeout=timeout_s)
            rec["exit_code"] = proc.returncode
            out, err = proc.stdout, proc.stderr
        except subprocess.TimeoutExpired as exc:
            rec["exit_code"], rec["timed_out"] = None, True
            out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
            err = exc.stderr.decode() if isinstance(exc.stderr, bytes) else (exc.stderr or "")
    rec["wall_s"] = time.perf_counter() - t0
    rec.update(watch.record())
    rec["output"] = _json_tail(out)
    if rec["exit_code"] != 0:
        rec["stdout_tail"], rec["stderr_tail"] = out[-2000:], err[-4000:]
    return rec


def part_e2e(args, device, ckpt_path: str, ds_path: str, rec: dict) -> dict:
    s = args.sizes
    common = ["--checkpoint", ckpt_path, "--task", TASK, "--dataset", ds_path, "--workers", str(s["e2e_workers"]),
              "--format", "json"]
    rec["settings"] = {k: s[k] for k in ("e2e_episodes", "e2e_pairs", "e2e_candidates", "e2e_samples",
                                         "e2e_iterations", "e2e_elites", "e2e_workers", "e2e_timeout")}
    stop_ray()  # each command starts its own embedded Ray with --workers CPUs
    if device.type == "cuda":
        import torch

        torch.cuda.empty_cache()
    ev = run_cli("evaluate", common + ["--episodes", str(s["e2e_episodes"]), "--eval-seeds", "0",
                                       "--samples", str(s["e2e_samples"]), "--iterations", str(s["e2e_iterations"]),
                                       "--elites", str(s["e2e_elites"])], device, s["e2e_timeout"])
    if isinstance(ev.get("output"), dict):
        ev["output"] = {k: ev["output"].get(k) for k in ("online_success_mean", "n", "episodes_per_seed", "budget")}
    rec["evaluate"] = ev
    dg = run_cli("diagnose", common + ["--which", "plan_real", "--plan-real-pairs", str(s["e2e_pairs"]),
                                       "--candidates", str(s["e2e_candidates"])], device, s["e2e_timeout"])
    if isinstance(dg.get("output"), dict):
        dg["output"] = {name: entry.get("metrics") for name, entry in dg["output"].items()}
    rec["diagnose"] = dg
    return rec


# -- driver ---------------------------------------------------------------------------------------------

def _clean(x):
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_json(path: Path, payload: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.tmp"
    tmp.write_text(json.dumps(_clean(payload), indent=1) + "\n")
    os.replace(tmp, path)


def latest_run(work: Path) -> tuple[str, str]:
    ckpts = sorted((work / "train").glob("epoch_*.ckpt"))
    if not (work / TASK / "zarr.json").is_file() or not ckpts:
        print(f"gpu_check: error: --parts without train needs {work / TASK} and {work / 'train'}/epoch_NNN.ckpt "
              "from an earlier run (run the train part first)", file=sys.stderr)
        raise SystemExit(2)
    return str(ckpts[-1]), str(work / TASK)


def _fmt(x, spec: str, none: str = "n/a") -> str:
    return none if x is None else format(x, spec)


def summary(payload: dict, out: Path) -> str:
    lines = [f"gpu_check on {payload['device']} ({payload['device_type']}, torch {payload['torch']}), "
             f"{'tiny' if payload['tiny'] else 'full'} sizes"]
    t = payload.get("train") or {}
    if "error" in t:
        lines.append(f"  train   FAILED: {t['error'].strip().splitlines()[-1]}")
    elif t:
        st = t["settings"]
        peak = (f"{_fmt(t.get('mfu'), '.1%')} of {t['peak_bf16_tflops']:g} TFLOP/s ({t['peak_matched']})"
                if t.get("peak_bf16_tflops") else f"MFU n/a ({t.get('peak_note')})")
        co = t.get("compute_only") or {}
        steps = "/".join(map(str, t["steps_per_epoch"]))
        lines.append(f"  train   {st['preset']}, {st['epochs']} epochs of {steps} steps x {st['batch_size']},"
                     f" {st['precision']} on {st['device']}: {t['clips_per_second']:.1f} clips/s (last epoch "
                     f"{t['steady_clips_per_second']:.1f}); {_fmt(t.get('flops_per_step'), '.3g')} FLOP/step, "
                     f"{_fmt(t.get('achieved_tflops'), '.3g')} TFLOP/s, {peak}; compute only "
                     f"{_fmt(co.get('clips_per_second'), '.1f')} clips/s ({_fmt(co.get('mfu'), '.1%')})")
    s = payload.get("server") or {}
    if "error" in s:
        lines.append(f"  server  FAILED: {s['error'].strip().splitlines()[-1]}")
    elif s:
        c = s["settings"]["cem"]
        lines.append(f"  server  {s['settings']['requests']} concurrent plans, CEM {c['samples']} x {c['iterations']} "
                     f"H{c['horizon']} on {s['concurrent']['device']}: {s['ms_per_plan']:.1f} ms/plan amortised, mean "
                     f"batch {s['mean_batch_size']:.1f}; one at a time {s['sequential']['ms_per_plan']:.1f} ms/plan: "
                     f"{s['speedup']:.2f}x")
    e = payload.get("end_to_end") or {}
    if "error" in e:
        lines.append(f"  e2e     FAILED: {e['error'].strip().splitlines()[-1]}")
    elif e:
        parts = []
        for name in ("evaluate", "diagnose"):
            j = e.get(name) or {}
            gpu = "" if j.get("ran_on_gpu") is None else f", on GPU: {j['ran_on_gpu']}"
            parts.append(f"{name} exit {j.get('exit_code')} in {_fmt(j.get('wall_s'), '.1f')} s{gpu}")
        lines.append("  e2e     " + "; ".join(parts))
    lines.append(f"  total   {payload['total_s']:.1f} s; ok: {payload['ok']}; figures in {out}")
    return "\n".join(lines)


def main(argv=None) -> int:
    t_start = time.perf_counter()
    args = parse_args(argv)
    device = resolve_device(args.device)
    out, work = Path(args.out).resolve(), Path(args.work).resolve()
    work.mkdir(parents=True, exist_ok=True)
    payload = environment(device) | {"tiny": bool(args.tiny), "parts": args.parts, "sizes": args.sizes,
                                     "argv": sys.argv[1:] if argv is None else list(argv),
                                     "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "work": str(work)}
    payload.update({"train": None, "server": None, "end_to_end": None, "total_s": None, "ok": False})
    write_json(out, payload)  # an unwritable --out fails here, before any work
    print(f"gpu_check: {payload['device']} ({device.type}), torch {payload['torch']}, "
          f"{'tiny' if args.tiny else 'full'} sizes, parts {','.join(args.parts)}; work in {work}", flush=True)
    failed = []

    def run_part(key: str, fn, *fn_args):
        rec: dict = {}
        t0 = time.perf_counter()
        print(f"gpu_check: {key} ...", flush=True)
        try:
            fn(args, device, *fn_args, rec)
        except Exception:  # noqa: BLE001 - recorded; the other parts still run
            rec["error"] = traceback.format_exc()[-4000:]
            failed.append(key)
            print(f"gpu_check: {key} failed:\n{rec['error']}", file=sys.stderr, flush=True)
        rec["wall_s"] = time.perf_counter() - t0
        payload[key] = rec
        payload["total_s"] = time.perf_counter() - t_start
        write_json(out, payload)
        return rec

    try:
        ckpt = ds_path = None
        if "train" in args.parts:
            rec = run_part("train", part_train, work)
            ckpt, ds_path = rec.get("checkpoint"), rec.get("dataset")
        else:
            ckpt, ds_path = latest_run(work)
        for key, part, fn in (("server", "server", part_server), ("end_to_end", "e2e", part_e2e)):
            if part not in args.parts:
                continue
            if ckpt is None:
                payload[key] = {"skipped": "no checkpoint: the train part failed"}
                failed.append(key)
                continue
            rec = run_part(key, fn, ckpt, ds_path)
            if key == "end_to_end" and "error" not in rec:
                codes = {n: (rec.get(n) or {}).get("exit_code") for n in ("evaluate", "diagnose")}
                if any(c != 0 for c in codes.values()):
                    failed.append(f"end_to_end ({', '.join(f'{n} exit {c}' for n, c in codes.items())})")
    finally:
        stop_ray()
    payload["total_s"] = time.perf_counter() - t_start
    payload["ok"] = not failed
    payload["failed"] = failed
    write_json(out, payload)
    print(summary(payload, out), flush=True)
    return 0 if not failed else 1


if __name__ == "__main__":
    sys.exit(main())
