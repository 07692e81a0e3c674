"""What a sweep costs before it runs: GPU-hours and CPU-hours per job kind, from measured throughputs.

``orchestrator sweep SWEEP.yaml --dry-run`` writes ``render(estimate([graph]))`` to stderr after the job
table (stdout stays the job table);
``python -m orchestrator.cost_estimate A.yaml B.yaml ...`` prints the estimate of several sweep files
run into one store (a job two files share, the same id, is counted once), e.g. ``sweeps/paper/*.yaml``.

The estimate counts each job's work from its typed configuration (episodes and their frames, optimiser
steps and clips, plans x candidates, rollouts of diagnostic pairs, encoded frames) and turns the work into
time with the figures of ``FIGURES``, one declared table in which every number names where it comes from:

- ``measured``: read from the benchmark results ``bench/results/<benchmark>.json`` (the one source of
  every benchmark figure; docs/benchmarks.md is generated from the same files), with the command that
  wrote the file and its date;
- ``data sheet``: a vendor's published peak;
- ``assumption``: a utilisation no run of this code has measured yet (no GPU has run it), printed with
  every estimate beside what it implies (clips/s, ms per plan) and the benchmark figure that replaces it.

GPU time is derived: FLOPs of the job's model work (torch's FLOP counts of one training clip and of one
planning candidate) over the reference card's peak times the assumed utilisation. CPU time is
core-seconds at the measured single-core rates of the simulators, renderers and CPU model work. Only
compute is counted: dataset reads, Ray start-up and the cores a GPU job holds while it waits are not, and
an evaluation episode is taken to plan until its budget is spent (a solved one stops earlier), so the
evaluation figures are upper bounds of their kind.
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import sys
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from dalewm.data.clips import ClipDataset
from dalewm.data.collect import CollectConfig
from dalewm.data.dataset import split_episodes
from dalewm.diagnostics.cem_stage import stage_size
from dalewm.diagnostics.runner import CEM_DIAGNOSTICS, POPULATION_DIAGNOSTICS
from dalewm.planning.actions import FRAMESKIP
from dalewm.planning.solvers import needs_gradient
from orchestrator.job_graph import DiagnoseJob, EvaluateJob, Job, JobGraph, JobKind, TrainJob
from orchestrator.sweep_schema import ResourcesSection

Basis = Literal["measured", "data sheet", "assumption"]


@dataclass(frozen=True)
class Figure:
    """One number the estimate uses, with where it comes from."""

    value: float
    unit: str
    basis: Basis
    source: str


BENCH_RESULTS = Path(__file__).resolve().parents[1] / "bench" / "results"


def _results(name: str) -> dict:
    path = BENCH_RESULTS / f"{name}.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise RuntimeError(f"cost estimate: cannot read the benchmark results {path}: {e}") from None


def measured(results: str, key: str, unit: str, scale: float = 1.0, note: str = "") -> Figure:
    """A figure read from ``bench/results/<results>.json`` (times ``scale``: a unit change or a per-core
    share), its source the command that measured it, the file and the date."""
    data = _results(results)
    try:
        value = float(data["figures"][key]) * scale
    except KeyError:
        raise RuntimeError(f"cost estimate: bench/results/{results}.json has no figure {key!r}") from None
    source = f"{data['command']}: {results}.{key} ({data.get('date') or 'date not recorded'})"
    return Figure(value, unit, "measured", f"{source}; {note}" if note else source)


_PER_CORE = 0.5   # bench_planner times 2 threads: candidates per core-second are half its rate
_runs = _results("runs")["figures"]

FIGURES: dict[str, Figure] = {
    # -- model work: FLOP counts (a property of the model, the same on every device) ---------------------
    **{f"train_flop_per_clip[{p}]": measured("bench_flops", f"{p}_train_gflop_per_clip", "FLOP per training clip", 1e9,
                                             "torch FlopCounterMode over forward + backward of the dalewm loss")
       for p in ("paper", "small", "tiny")},
    **{f"plan_flop_per_candidate[{p}]": measured("bench_flops", f"{p}_plan_gflop_per_candidate",
                                                 "FLOP per candidate, horizon 5", 1e9, "the model's rollout")
       for p in ("paper", "small", "tiny")},
    # -- the reference GPU ----------------------------------------------------------------------------------
    "gpu_peak_bf16": Figure(989e12, "FLOP/s, dense bf16 (H100 SXM)", "data sheet",
                            "NVIDIA H100 SXM data sheet, dense bf16 tensor core (bench/gpu_check.py PEAK_BF16_TFLOPS)"),
    "gpu_peak_fp32": Figure(67e12, "FLOP/s, fp32 (H100 SXM)", "data sheet",
                            "NVIDIA H100 SXM data sheet, FP32 (no TF32: torch's default float32 matmul precision)"),
    "gpu_train_utilisation": Figure(
        0.10, "of the bf16 peak, whole training loop", "assumption",
        "no GPU has run this code; bench/gpu_check.sh measures it as train.mfu (a 192-wide ViT fed by an "
        "in-process loader is far from a card's peak)"),
    "gpu_plan_utilisation": Figure(
        0.30, "of the fp32 peak, batched plans on the model server", "assumption",
        "no GPU has run this code; bench/gpu_check.sh measures server.ms_per_plan (50 concurrent CEM 300 x 30 "
        "plans)"),
    # -- CPU model work (per core) ---------------------------------------------------------------------------
    **{f"cpu_train_clips_per_s[{p}]": measured("bench_train", f"{p}_lightning_clips_per_s",
                                               "training clips per core-second", note="Lightning, one thread")
       for p in ("small", "tiny")},
    "sweep_train_clips_per_s[small]": Figure(
        _runs["tworoom_sweep_small_train_steps_per_s"] * _runs["tworoom_sweep_small_train_batch"],
        "training clips/s of each of two trainings on 2 cores", "measured",
        "orchestrator sweep sweeps/tworoom_cpu.yaml: runs.tworoom_sweep_small_train_steps_per_s x its batch, "
        "from the sweep's progress lines (a check on the one-thread rate, not used for the estimate)"),
    **{f"cpu_plan_candidates_per_s[{p}]": measured("bench_planner", f"{p}_model_r20_per_call_candidates_per_s",
                                                   "candidates per core-second", _PER_CORE,
                                                   "2 threads, 20 requests one per call (the CPU default), halved")
       for p in ("paper", "small")},
    # -- simulators and renderers (one core) -----------------------------------------------------------------
    "sim_steps_per_s[pusht]": measured("bench_envs", "pusht_physics_steps_per_s_expert",
                                       "physics steps/s", note="with expert actions"),
    "sim_steps_per_s[tworoom]": measured("bench_envs", "tworoom_steps_per_s", "steps/s"),
    "sim_steps_per_s[reacher]": measured("bench_mujoco_envs", "reacher_steps_per_s", "steps/s"),
    "sim_steps_per_s[cube]": measured("bench_mujoco_envs", "cube_steps_per_s", "steps/s"),
    "oracle_states_per_s[tworoom]": measured("bench_envs", "tworoom_step_batch_states_per_s",
                                             "states/s, step_batch on 300 rows"),
    **{f"step_render_per_s[{t},{r}]": measured("bench_envs", f"{t}_step_render_per_s_{r}", "steps with a frame /s")
       for t in ("pusht", "tworoom") for r in (64, 224)},
    **{f"render_per_s[{t},{r}]": measured("bench_mujoco_envs", f"{t}_render_per_s_{r}", "frames/s")
       for t in ("reacher", "cube") for r in (64, 224)},
    # -- the scripted experts and the PushT oracle -----------------------------------------------------------
    "expert_steps[pusht]": measured("bench_envs", "pusht_expert_steps_per_episode",
                                    "raw steps per episode (it stops at success)"),
    "expert_s_per_episode[pusht]": measured("bench_envs", "pusht_expert_s_per_episode",
                                            "core-seconds per episode (its own planning)"),
    "expert_steps[cube]": measured("bench_mujoco_envs", "cube_expert_steps_per_episode",
                                   "raw steps per episode (it stops when done)"),
    "oracle_s_per_episode[pusht]": Figure(
        _runs["pusht_oracle_minutes"] * 60 / _runs["pusht_oracle_episodes"],
        "core-seconds per episode at CEM 300 x 30, 50 steps", "measured",
        "orchestrator evaluate --model oracle --task pusht --episodes 20 --eval-seeds 0 1 2: "
        "runs.pusht_oracle_minutes for runs.pusht_oracle_episodes episodes in one process"),
}

# the protocol the PushT oracle figure was measured under (docs/science.md, Data: CEM 300 x 30, horizon 5, 50 steps)
_ORACLE_MEASURED = {"candidates": 300 * 30, "horizon": 5, "plans": 2}
_MEASURED_RESOLUTIONS = (64, 224)
_CLIP_DEFAULTS = inspect.signature(ClipDataset.__init__).parameters
CLIP_FRAMES = int(_CLIP_DEFAULTS["num_frames"].default)
CLIP_SPAN = (CLIP_FRAMES - 1) * int(_CLIP_DEFAULTS["frameskip"].default)   # raw steps a training clip covers
FORWARD_SHARE = 1 / 3   # a forward pass as a share of forward + backward (backward ~ twice the forward)

KINDS = (JobKind.COLLECT, JobKind.TRAIN, JobKind.EVALUATE, JobKind.DIAGNOSE, JobKind.AGGREGATE)


def figure(name: str) -> float:
    return FIGURES[name].value


# ---------------------------------------------------------------------------------------------------
# Rates derived from the figures
# ---------------------------------------------------------------------------------------------------

def measured_resolution(resolution: int) -> int:
    """The measured frame size a frame of ``resolution`` px is costed at: the smallest measured one at or
    above it (a 32 px frame at the 64 px rate: an upper bound), else the largest."""
    return min((r for r in _MEASURED_RESOLUTIONS if r >= resolution), default=max(_MEASURED_RESOLUTIONS))


def frame_seconds(task: str, resolution: int) -> float:
    """Core-seconds of one simulator step with a rendered frame."""
    res = measured_resolution(resolution)
    if f"step_render_per_s[{task},{res}]" in FIGURES:
        return 1 / figure(f"step_render_per_s[{task},{res}]")
    return 1 / figure(f"sim_steps_per_s[{task}]") + 1 / figure(f"render_per_s[{task},{res}]")


def train_flop_per_clip(preset: str) -> float:
    return figure(f"train_flop_per_clip[{preset}]")


def encode_flop_per_frame(preset: str) -> float:
    """Derived: the forward share of a training clip over its frames (includes the predictor's share: an
    upper bound on the encoder alone)."""
    return train_flop_per_clip(preset) * FORWARD_SHARE / CLIP_FRAMES


def plan_flop_per_candidate(preset: str, horizon: int) -> float:
    """Measured at horizon 5, scaled linearly in the horizon (the rollout's cost per block grows once its
    3-frame window slides, so a longer horizon costs somewhat more than this)."""
    return figure(f"plan_flop_per_candidate[{preset}]") * horizon / 5


def gpu_train_flops() -> float:
    """FLOP/s a training job achieves on the reference GPU (peak x assumed utilisation)."""
    return figure("gpu_peak_bf16") * figure("gpu_train_utilisation")


def gpu_plan_flops() -> float:
    """FLOP/s the model server achieves on the reference GPU (peak x assumed utilisation)."""
    return figure("gpu_peak_fp32") * figure("gpu_plan_utilisation")


def cpu_train_clips_per_s(preset: str) -> float:
    """Training clips per core-second: measured for small and tiny; for another preset (paper) derived from
    small's by the ratio of FLOPs per clip."""
    key = f"cpu_train_clips_per_s[{preset}]"
    if key in FIGURES:
        return figure(key)
    return figure("cpu_train_clips_per_s[small]") * train_flop_per_clip("small") / train_flop_per_clip(preset)


def cpu_candidates_per_s(preset: str) -> float:
    """Planning candidates per core-second: measured for paper and small; tiny at small's rate (it does
    less work per candidate, and both are bound by elementwise work on a CPU: an upper bound on time)."""
    key = f"cpu_plan_candidates_per_s[{preset}]"
    return figure(key) if key in FIGURES else figure("cpu_plan_candidates_per_s[small]")


def episode_steps(cfg: CollectConfig) -> float:
    """Raw steps of a collected episode: a scripted expert that stops at its goal takes its measured mean
    (at most the episode limit); every other policy runs to the limit."""
    limit = cfg.resolved_max_steps()
    key = f"expert_steps[{cfg.task}]"
    return min(figure(key), limit) if cfg.policy == "expert" and key in FIGURES else float(limit)


def episode_rows(cfg: CollectConfig) -> float:
    """Rows (frames) of a collected episode: its steps and the first frame."""
    return episode_steps(cfg) + 1


# ---------------------------------------------------------------------------------------------------
# The estimate
# ---------------------------------------------------------------------------------------------------

@dataclass
class KindCost:
    """The jobs of one kind: how many, their GPU and CPU seconds and what work they do."""

    jobs: int = 0
    gpu_s: float = 0.0
    cpu_s: float = 0.0
    work: dict[str, float] = field(default_factory=dict)

    def add(self, gpu_s: float = 0.0, cpu_s: float = 0.0, **work: float) -> None:
        self.gpu_s += gpu_s
        self.cpu_s += cpu_s
        for k, v in work.items():
            self.work[k] = self.work.get(k, 0.0) + v


@dataclass
class Estimate:
    kinds: dict[str, KindCost]
    presets: list[str]          # the presets the model work is costed at
    gpu_model_work: bool        # whether any model work is costed on the GPU
    cpu_training: bool = False  # whether any training is costed on CPUs

    @property
    def gpu_hours(self) -> float:
        return sum(k.gpu_s for k in self.kinds.values()) / 3600

    @property
    def cpu_hours(self) -> float:
        return sum(k.cpu_s for k in self.kinds.values()) / 3600

    def hours(self, kind: str) -> tuple[float, float]:
        k = self.kinds[kind]
        return k.gpu_s / 3600, k.cpu_s / 3600


class _Context:
    """What costing a job needs besides its configuration: the jobs it consumes and its sweep's resources."""

    def __init__(self, graphs: list[JobGraph]):
        self.jobs: dict[str, Job] = {}
        self.resources: dict[str, ResourcesSection] = {}
        for g in graphs:
            for j in g.jobs:
                self.jobs.setdefault(j.id, j)
                self.resources.setdefault(j.id, g.sweep.resources)

    def collect(self, dataset_id: str) -> CollectConfig:
        return self.jobs[dataset_id].config


def _model_seconds(plan_flops: float, encode_flops: float, preset: str, on_gpu: bool) -> tuple[float, float]:
    """(GPU s, CPU s) of model-server work: rollouts of planning candidates and encodes of frames. On the
    GPU both at the planning rate; on a CPU the rollouts at the measured candidates/s (per horizon-5
    candidate's FLOPs) and the encodes at the measured training rate's FLOP/s."""
    if on_gpu:
        return (plan_flops + encode_flops) / gpu_plan_flops(), 0.0
    per_candidate = plan_flop_per_candidate(preset, 5)
    return 0.0, (plan_flops / (per_candidate * cpu_candidates_per_s(preset))
                 + encode_flops / (train_flop_per_clip(preset) * cpu_train_clips_per_s(preset)))


def _collect(job: Job, ctx: _Context, cost: KindCost) -> None:
    cfg: CollectConfig = job.config
    expert = FIGURES.get(f"expert_s_per_episode[{cfg.task}]") if cfg.policy == "expert" else None
    steps = episode_steps(cfg)
    own = expert.value * steps / figure(f"expert_steps[{cfg.task}]") if expert else 0.0
    per_episode = own + episode_rows(cfg) * frame_seconds(cfg.task, cfg.resolution)
    frames = cfg.episodes * episode_rows(cfg)
    cost.add(cpu_s=cfg.episodes * per_episode, episodes=cfg.episodes, frames=frames,
             pixel_gb=frames * cfg.resolution ** 2 * 3 / 1e9)


def _train(job: Job, ctx: _Context, cost: KindCost) -> None:
    c: TrainJob = job.config
    data = ctx.collect(c.dataset)
    tcfg = c.train_config(dataset="", out="")
    batch = tcfg.world_model_config().batch_size
    split = split_episodes(data.episodes, seed=c.split_seed, val_fraction=tcfg.val_fraction)
    per_episode = max(0.0, episode_rows(data) - CLIP_SPAN)
    train_clips, val_clips = len(split.train) * per_episode, len(split.val) * per_episode
    steps = math.floor(train_clips / batch)
    if c.max_steps_per_epoch is not None:
        steps = min(steps, c.max_steps_per_epoch)
    val_batches = 0 if c.max_val_steps == 0 else math.ceil(val_clips / batch)
    if c.max_val_steps:
        val_batches = min(val_batches, c.max_val_steps)
    trained = c.epochs * steps * batch                                    # forward + backward
    forward = c.epochs * (min(val_clips, val_batches * batch) + c.bn_recalibration_batches * batch)
    on_gpu = ctx.resources[job.id].gpus_per_train > 0
    flops = (trained + forward * FORWARD_SHARE) * train_flop_per_clip(c.preset)
    if on_gpu:
        cost.add(gpu_s=flops / gpu_train_flops(), steps=c.epochs * steps, clips=trained)
    else:
        cost.add(cpu_s=(trained + forward * FORWARD_SHARE) / cpu_train_clips_per_s(c.preset),
                 steps=c.epochs * steps, clips=trained)


def plans_per_episode(budget: int, solver) -> int:
    """The most plans an episode makes: one per ``receding_horizon`` blocks executed until the budget is spent."""
    return math.ceil(budget / (solver.receding_horizon * FRAMESKIP))


def oracle_plan_seconds(task: str, solver) -> float:
    """Core-seconds of one oracle plan: every candidate rolled out in the simulator."""
    raw_steps = solver.candidates_per_plan * solver.horizon * FRAMESKIP
    if task == "pusht":   # measured per episode (pose cost, fresh contact solver per step): per plan, scaled
        m = _ORACLE_MEASURED
        per_plan = figure("oracle_s_per_episode[pusht]") / m["plans"]
        return per_plan * raw_steps / (m["candidates"] * m["horizon"] * FRAMESKIP)
    if f"oracle_states_per_s[{task}]" in FIGURES:
        return raw_steps / figure(f"oracle_states_per_s[{task}]")
    return raw_steps / figure(f"sim_steps_per_s[{task}]")


def _evaluate(job: Job, ctx: _Context, cost: KindCost) -> None:
    c: EvaluateJob = job.config
    data = ctx.collect(c.dataset)
    episodes = c.episodes * len(c.seeds)
    steps = episodes * c.budget
    sim = steps / figure(f"sim_steps_per_s[{c.task}]")
    if c.reference is not None and c.solver is None:   # a model-free controller: steps only
        cost.add(cpu_s=sim, episodes=episodes)
        return
    plans = episodes * plans_per_episode(c.budget, c.solver)
    frames = plans + episodes                           # a start frame per plan, a goal frame per episode
    sim += frames * frame_seconds(c.task, data.resolution)
    if c.reference is not None:                         # the oracle: its candidates are simulator rollouts
        cost.add(cpu_s=sim + plans * oracle_plan_seconds(c.task, c.solver), episodes=episodes, plans=plans)
        return
    preset = ctx.jobs[c.train].config.preset
    backward = 1 / FORWARD_SHARE if needs_gradient(c.solver) else 1   # a gradient plan differentiates its rollouts
    candidates = plans * c.solver.candidates_per_plan
    plan_flops = candidates * plan_flop_per_candidate(preset, c.solver.horizon) * backward
    gpu, cpu = _model_seconds(plan_flops, frames * encode_flop_per_frame(preset), preset,
                              ctx.resources[job.id].model_server_gpus > 0)
    cost.add(gpu_s=gpu, cpu_s=cpu + sim, episodes=episodes, plans=plans, candidates=candidates)


def _diagnose(job: Job, ctx: _Context, cost: KindCost) -> None:
    c: DiagnoseJob = job.config
    cfg, run = c.diagnostics, set(c.run)
    data = ctx.collect(c.dataset)
    rate = figure(f"sim_steps_per_s[{c.task}]")
    if c.is_reference:   # the noisy oracle: every candidate it scores is a simulator rollout
        _diagnose_oracle(c, data, rate, cost)
        return
    preset = ctx.jobs[c.train].config.preset
    candidates = plan_flops = sim = 0.0
    frames, plans = 0.0, 0
    if run & set(POPULATION_DIAGNOSTICS):   # one scored random population of the plan_real pairs, rolled out
        n = cfg.plan_real_pairs * cfg.candidates
        candidates += n
        plan_flops += n * plan_flop_per_candidate(preset, cfg.horizon)
        frames += 2 * cfg.plan_real_pairs
        sim += n * cfg.horizon * FRAMESKIP / rate
    if run & set(CEM_DIAGNOSTICS):          # one CEM run per cem_stage pair, its stage candidates rolled out
        solver = cfg.solver
        n = cfg.cem_pairs * solver.candidates_per_plan
        plans += cfg.cem_pairs
        candidates += n
        plan_flops += n * plan_flop_per_candidate(preset, solver.horizon)
        frames += 2 * cfg.cem_pairs
        sim += cfg.cem_pairs * (2 * stage_size(cfg) + solver.elites) * solver.horizon * FRAMESKIP / rate
    if run & {"probes", "disp_action_spearman"}:   # held-out frames, each encoded once
        held_out = len(split_episodes(data.episodes, seed=c.split_seed).val) * episode_rows(data)
        asked = ((3 * cfg.probe_max_transitions if "probes" in run else 0)
                 + (2 * cfg.disp_max_transitions if "disp_action_spearman" in run else 0))
        frames += min(held_out, asked)
    gpu, cpu = _model_seconds(plan_flops, frames * encode_flop_per_frame(preset), preset,
                              ctx.resources[job.id].model_server_gpus > 0)
    cost.add(gpu_s=gpu, cpu_s=cpu + sim, plans=plans, candidates=candidates, frames=frames)


def _diagnose_oracle(c: DiagnoseJob, data, rate: float, cost: KindCost) -> None:
    """The noisy oracle's diagnoses: the model's and the real world's rollouts are both the simulator."""
    cfg, run = c.diagnostics, set(c.run)
    sim, plans, candidates = 0.0, 0, 0.0
    if run & set(POPULATION_DIAGNOSTICS):   # scored and rolled out: twice the population
        n = cfg.plan_real_pairs * cfg.candidates
        candidates += n
        sim += 2 * n * cfg.horizon * FRAMESKIP / rate
    if run & set(CEM_DIAGNOSTICS):
        solver = cfg.solver
        plans += cfg.cem_pairs
        candidates += cfg.cem_pairs * solver.candidates_per_plan
        sim += cfg.cem_pairs * oracle_plan_seconds(c.task, solver)
        sim += cfg.cem_pairs * (2 * stage_size(cfg) + solver.elites) * solver.horizon * FRAMESKIP / rate
    cost.add(cpu_s=sim, plans=plans, candidates=candidates)


_COSTERS = {JobKind.COLLECT: _collect, JobKind.TRAIN: _train, JobKind.EVALUATE: _evaluate,
            JobKind.DIAGNOSE: _diagnose}


def job_seconds(graphs: Iterable[JobGraph]) -> dict[str, float]:
    """Each job's estimated compute seconds (GPU plus CPU seconds, aggregate 0): the weights the sweep
    orders ready jobs by (``orchestrator.job_priority``)."""
    ctx = _Context(list(graphs))
    seconds = {}
    for job in ctx.jobs.values():
        cost = KindCost()
        _cost_job(job, ctx, cost)
        seconds[job.id] = cost.gpu_s + cost.cpu_s
    return seconds


def _cost_job(job: Job, ctx: _Context, cost: KindCost) -> None:
    coster = _COSTERS.get(job.kind)   # aggregate: reading the store and writing the report, not costed
    if coster is not None:
        coster(job, ctx, cost)


def estimate(graphs: Iterable[JobGraph]) -> Estimate:
    """The cost of every job of ``graphs``, each job (id) once, even when several graphs hold it."""
    graphs = list(graphs)
    ctx = _Context(graphs)
    kinds = {str(k): KindCost() for k in KINDS}
    presets: dict[str, None] = {}
    gpu_work = cpu_training = False
    for job in ctx.jobs.values():
        cost = kinds[str(job.kind)]
        cost.jobs += 1
        _cost_job(job, ctx, cost)
        if job.kind == JobKind.TRAIN:
            presets[job.config.preset] = None
            gpu_work |= ctx.resources[job.id].gpus_per_train > 0
            cpu_training |= ctx.resources[job.id].gpus_per_train == 0
        if job.kind in (JobKind.EVALUATE, JobKind.DIAGNOSE) and getattr(job.config, "reference", None) is None:
            gpu_work |= ctx.resources[job.id].model_server_gpus > 0
    return Estimate(kinds, list(presets), gpu_work, cpu_training)


# ---------------------------------------------------------------------------------------------------
# Printing
# ---------------------------------------------------------------------------------------------------

def _n(x: float) -> str:
    return f"{x:,.0f}"


def _h(x: float) -> str:
    return f"{x:,.2f}" if x < 100 else f"{x:,.0f}"


_WORK = {"episodes": "episodes", "frames": "frames", "pixel_gb": "GB of uint8 pixels", "steps": "optimiser steps",
         "clips": "clips", "plans": "plans", "candidates": "candidates scored"}


def render(est: Estimate) -> str:
    """The estimate as a table (kind, jobs, GPU-hours, CPU-hours, the work counted) and the basis it rests on."""
    jobs = sum(k.jobs for k in est.kinds.values())
    lines = ["", f"cost estimate of these {jobs} jobs (compute only; orchestrator/cost_estimate.py names each figure):",
             f"{'kind':<9}  {'jobs':>5}  {'GPU-hours':>10}  {'CPU-hours':>10}  work"]
    for kind, k in est.kinds.items():
        gpu, cpu = est.hours(kind)
        work = ", ".join(f"{_n(v)} {_WORK[w]}" for w, v in k.work.items() if v) or "-"
        lines.append(f"{kind:<9}  {k.jobs:>5}  {_h(gpu):>10}  {_h(cpu):>10}  {work}")
    lines.append(f"{'total':<9}  {jobs:>5}  {_h(est.gpu_hours):>10}  {_h(est.cpu_hours):>10}")
    lines += _basis(est)
    return "\n".join(lines)


def _basis(est: Estimate) -> list[str]:
    out = []
    if est.gpu_model_work:
        t, p = FIGURES["gpu_train_utilisation"], FIGURES["gpu_plan_utilisation"]
        implied = "; ".join(
            f"{preset}: {gpu_train_flops() / train_flop_per_clip(preset):,.0f} training clips/s, "
            f"{1e3 * 9000 * plan_flop_per_candidate(preset, 5) / gpu_plan_flops():,.1f} ms per CEM 300 x 30 plan"
            for preset in est.presets or ["paper"])
        out += [f"GPU-hours: one NVIDIA H100 SXM, derived from torch's FLOP counts of the model work (training "
                f"in bf16 at {t.value:.0%} of {figure('gpu_peak_bf16') / 1e12:,.0f} TFLOP/s, planning and "
                f"encoding in fp32 at {p.value:.0%} of {figure('gpu_peak_fp32') / 1e12:,.0f} TFLOP/s); {implied}.",
                "  Both utilisations are assumptions, not measurements: no GPU has run this code yet "
                "(bench/gpu_check.sh measures train.mfu and server.ms_per_plan); GPU-hours scale as 1 / utilisation."]
    out += ["CPU-hours: core-hours of simulation, rendering and CPU model work at the measured one-core rates of "
            "bench/bench_envs.py, bench_mujoco_envs.py, bench_train.py and bench_planner.py; dataset reads, Ray "
            "and the cores GPU jobs hold are not counted."]
    if est.cpu_training:
        alone, swept = figure("cpu_train_clips_per_s[small]"), figure("sweep_train_clips_per_s[small]")
        out += [f"  CPU training at bench_train.py's rate of one thread alone (small: {alone:g} clips/s); in "
                f"tworoom_cpu.yaml's sweep two small trainings on 2 cores ran at {swept:.1f} clips/s each, "
                f"{alone / swept:.1f}x longer."]
    out += [
            "Evaluations are upper bounds: every episode plans until its budget is spent (a solved one stops early)."]
    return out


# ---------------------------------------------------------------------------------------------------
# python -m orchestrator.cost_estimate SWEEP.yaml ...
# ---------------------------------------------------------------------------------------------------

class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line and exit code 2, like the orchestrator's commands
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def main(argv: list[str] | None = None) -> int:
    """Print the estimate of several sweep files run into one store (shared jobs once); 2 on bad input."""
    from dalewm.errors import InputError
    from orchestrator.job_graph import expand
    from orchestrator.sweep import load_sweep

    p = _Parser(prog="python -m orchestrator.cost_estimate", description=main.__doc__)
    p.add_argument("sweep_files", metavar="SWEEP.yaml", nargs="+")
    p.add_argument("--preset", default=None, help="cost them at another model preset (as orchestrator sweep --preset)")
    try:
        args = p.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        graphs = [expand(load_sweep(f, preset_override=args.preset)) for f in args.sweep_files]
    except InputError as exc:
        sys.stderr.write(f"{p.prog}: error: {exc}\n")
        return 2
    for f, g in zip(args.sweep_files, graphs):
        print(f"{f}: sweep {g.sweep.name}, {len(g.jobs)} jobs")
    unique = len({j.id for g in graphs for j in g.jobs})
    print(f"{unique} distinct jobs in all ({sum(len(g.jobs) for g in graphs) - unique} shared between files)")
    print(render(estimate(graphs)).lstrip("\n"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
