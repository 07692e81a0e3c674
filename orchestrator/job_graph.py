"""The job graph of a sweep: job kinds, the typed configuration each job carries, expansion and identity.

``expand`` turns a sweep into jobs: collect -> train -> (evaluate, diagnose) per chosen checkpoint ->
aggregate, plus one evaluate job per (dataset, reference) for the references of
``evaluate.references`` (the oracle and the model-free floors of ``dalewm.planning.references``),
which need no training. With a grid of solvers (``evaluate.solver`` a list) a checkpoint has one
evaluate job per solver that plans it and one diagnose job per such sampling solver (the CEM-stage
runs; the first also runs the diagnostics that use no solver), and the oracle one per sampling solver.
A job's configuration holds its one solver, so the ids differ per solver, and a single-solver sweep
makes exactly the jobs (and ids) it made before grids existed.

Every job carries a typed configuration built from dalewm's own (``CollectConfig``, ``TrainSettings``,
``EvaluationConfig`` with its solver's config, ``DiagnosticsConfig``) plus the ids of the jobs it
consumes; the workers receive those same objects. A job's id is the hash of that configuration (every
field that changes its numbers, the ids of the jobs it consumes and the store format), never of
resources or the sweep's name, so a re-run finds its finished jobs and a changed configuration gets
new ids instead of mixing results. Defaults taken from the model preset are resolved before anything is
hashed (``resolve_preset``): a training job holds the values it trains, so an edited preset gives new
ids to the jobs it changes, and to those alone.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from enum import StrEnum

from pydantic import Field

from dalewm.config import Config
from dalewm.data.collect import CollectConfig
from dalewm.diagnostics.config import DIAGNOSTICS, SOLVER_DIAGNOSTICS, DiagnosticsConfig
from dalewm.model.config import ModelConfig
from dalewm.model.objective import Objective
from dalewm.planning.solver_configs import CEMConfig
from dalewm.planning.solvers import SolverConfig, is_sampling
from dalewm.planning.evaluation import EvaluationConfig
from dalewm.training.config import TrainConfig, TrainSettings
from orchestrator.store_format import STORE_FORMAT
from orchestrator.sweep_schema import (DEFAULT_POLICY, AnalysisSection, DiagnosticsSection, EvaluateSection, Sweep,
                                       dataset_value, objectives, preset_resolution, unfit)


class JobKind(StrEnum):
    COLLECT = "collect"
    TRAIN = "train"
    EVALUATE = "evaluate"
    DIAGNOSE = "diagnose"
    AGGREGATE = "aggregate"


class TrainJob(TrainSettings):
    """A training job: the sweep's TrainSettings for one arm (its objective), training seed and dataset,
    with the settings the preset decides resolved to numbers (``resolve_preset``)."""

    objective: Objective
    """the variant and its loss weights: one grid point of the sweep's ``variants``"""
    task: str
    dataset: str
    """the collect job whose dataset is trained on"""
    preset: str
    """the preset's name, for readers; what it resolves to is ``model``"""
    model: ModelConfig
    """the world model trained: the preset's values with this job's learning rate, batch size and weight
    decay (``TrainConfig.world_model_config``). A field of the job rather than a second input of the id,
    so the id keeps hashing the configuration alone and the record shows the values that were trained."""
    seed: int
    split_seed: int

    def train_config(self, dataset: str, out: str) -> TrainConfig:
        """The TrainConfig a worker trains with: these settings on ``dataset`` into ``out``."""
        return TrainConfig(**{k: getattr(self, k) for k in TrainSettings.model_fields}, dataset=dataset, out=out,
                           objective=self.objective, preset=self.preset, seed=self.seed, split_seed=self.split_seed)


class EvaluateJob(EvaluationConfig):
    """An online evaluation of one checkpoint (``train``, ``epoch``) or of a ``reference``."""

    task: str
    dataset: str
    """the collect job whose held-out episodes are played"""
    split_seed: int
    train: str | None = None
    """the training job of the checkpoint (None for a reference)"""
    epoch: int | None = None
    reference: str | None = None
    """oracle | greedy | random; None: a checkpoint"""
    solver: SolverConfig | None = Field(default_factory=CEMConfig)
    """the planner; None for a model-free reference (it does not plan)"""

    @property
    def is_reference(self) -> bool:
        return self.reference is not None


class DiagnoseJob(Config):
    """The offline diagnostics of one checkpoint (``train``, ``epoch``), or of the noisy oracle at ``sigma``
    (``reference`` ``noisy_oracle``: the calibration of ``diagnostics.calibration``)."""

    task: str
    dataset: str
    train: str | None = None
    epoch: int | None = None
    split_seed: int
    run: list[str]
    diagnostics: DiagnosticsConfig
    reference: str | None = Field(None, exclude_if=lambda value: value is None)
    """noisy_oracle; None: a checkpoint (left out of the id while None)"""
    sigma: float | None = Field(None, exclude_if=lambda value: value is None)
    """the noisy oracle's prediction error (task-state units)"""

    @property
    def is_reference(self) -> bool:
        return self.reference is not None


class AggregateJob(Config):
    """The paired statistics and report of one sweep; its primary endpoints decide the Holm family."""

    sweep: str
    baseline: str
    analysis: AnalysisSection = Field(default_factory=AnalysisSection)


CONFIG_TYPES: dict[JobKind, type[Config]] = {
    JobKind.COLLECT: CollectConfig, JobKind.TRAIN: TrainJob, JobKind.EVALUATE: EvaluateJob,
    JobKind.DIAGNOSE: DiagnoseJob, JobKind.AGGREGATE: AggregateJob,
}


@dataclass(frozen=True)
class Job:
    """A node of the job graph: its kind, typed configuration, id and the ids it consumes."""

    kind: JobKind
    config: Config               # one of CONFIG_TYPES[kind]; what the id hashes
    deps: tuple[str, ...]        # upstream job ids
    id: str
    label: str                   # short human description for tables and the status view

    def to_dict(self) -> dict:
        return {"kind": str(self.kind), "config": self.config.to_dict(), "deps": list(self.deps), "id": self.id,
                "label": self.label}


def job_config(kind: str, config: dict) -> Config:
    """A stored job's configuration (a record's ``config``) as its typed object."""
    return CONFIG_TYPES[JobKind(kind)].model_validate(config)


def canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def job_id(kind: JobKind, config: Config, deps: tuple[str, ...]) -> str:
    """``<kind>-<16 hex>``: sha256 of the store format, the kind, the resolved config and upstream ids."""
    payload = canonical_json({"format": STORE_FORMAT, "kind": str(kind), "config": config.to_dict(),
                              "deps": sorted(deps)})
    return f"{kind}-{hashlib.sha256(payload.encode()).hexdigest()[:16]}"


def _make(kind: JobKind, config: Config, deps: tuple[str, ...], label: str) -> Job:
    return Job(kind, config, deps, job_id(kind, config, deps), label)


def _value(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v).lower() if isinstance(v, bool) else str(v)


def solver_labels(configs) -> dict[str, str]:
    """Short names of solver configurations (mappings, as ``to_dict`` gives them) that tell them apart:
    canonical JSON of a config -> ``kind``, plus in parentheses ``goal_start`` when it is on and every
    other field whose value differs among the configs of the same kind (``cem``, ``cem(goal_start)``,
    ``cem(samples=100,iterations=90)``). A display name and a query coordinate, never parsed back."""
    unique = {canonical_json(c): c for c in configs}
    by_kind: dict[str, list[dict]] = {}
    for c in unique.values():
        by_kind.setdefault(c["kind"], []).append(c)
    out = {}
    for key, c in unique.items():
        peers = by_kind[c["kind"]]
        parts = ["goal_start"] if c.get("goal_start") else []
        parts += [f"{k}={_value(v)}" for k, v in c.items() if k not in ("kind", "goal_start")
                  and len({canonical_json(p.get(k)) for p in peers}) > 1]
        out[key] = f"{c['kind']}({','.join(parts)})" if parts else c["kind"]
    return out


def solver_label(config, configs) -> str:
    """The label of ``config`` among ``configs`` (typed solver configurations; ``solver_labels``)."""
    return solver_labels([c.to_dict() for c in configs])[canonical_json(config.to_dict())]


@dataclass(frozen=True)
class JobGraph:
    """The jobs of one sweep in dependency order (every job after the jobs it consumes)."""

    sweep: Sweep
    jobs: tuple[Job, ...]
    resolutions: dict[str, int]

    def by_id(self) -> dict[str, Job]:
        return {j.id: j for j in self.jobs}

    def of_kind(self, kind: JobKind) -> list[Job]:
        return [j for j in self.jobs if j.kind == kind]

    def sweep_id(self) -> str:
        """Identity of the sweep's definition: its name and the set of its jobs."""
        payload = canonical_json({"name": self.sweep.name, "jobs": sorted(j.id for j in self.jobs)})
        return hashlib.sha256(payload.encode()).hexdigest()[:12]


def resolve_preset(settings: TrainSettings, preset: str) -> tuple[TrainSettings, ModelConfig]:
    """``settings`` with every value left to the preset (None: lr, batch size, weight decay) replaced by the
    preset's, and the world model they train. Done once, before any id is hashed, as the preset may change
    between runs while its name does not."""
    model = TrainConfig(**settings.model_dump(), preset=preset, dataset="", out="").world_model_config()
    own = {f.name for f in dataclasses.fields(ModelConfig)}
    taken = {k: getattr(model, k) for k in TrainSettings.model_fields if k in own and getattr(settings, k) is None}
    return TrainSettings(**settings.model_dump() | taken), model


def train_settings(sweep: Sweep) -> TrainSettings:
    """The TrainSettings part of the sweep's ``train`` section (what every training job carries), unresolved."""
    return TrainSettings(**sweep.train.model_dump(include=set(TrainSettings.model_fields)))


def evaluation(section: EvaluateSection, solver) -> EvaluationConfig:
    """The EvaluationConfig of one evaluation: the section's settings with ``solver`` (one of its grid)."""
    return EvaluationConfig(**section.model_dump(include=set(EvaluationConfig.model_fields) - {"solver"}), solver=solver)


def diagnostics_config(section: DiagnosticsSection, solver=None) -> DiagnosticsConfig:
    """The resolved DiagnosticsConfig for the CEM-stage runs of ``solver`` (an evaluation's solver, or
    None): the file's settings, with its own ``solver`` if it gives one, else ``solver`` when it samples
    (planning once per pair: its receding horizon is its horizon), else the default's."""
    given = {k: getattr(section, k) for k in section.model_fields_set if k not in ("run", "calibration")}
    if "solver" not in given and solver is not None and is_sampling(solver):
        given["solver"] = type(solver)(**{**solver.model_dump(), "receding_horizon": solver.horizon})
    return DiagnosticsConfig(**given)


def diagnose_configs(sweep: Sweep, objective: Objective) -> list[DiagnosticsConfig]:
    """The DiagnosticsConfig of each diagnose job of a checkpoint trained for ``objective``: one per sampling
    solver of the grid that plans it (the first job also runs the diagnostics that use no solver); one
    when the file names diagnostics.solver, when no solver diagnostic runs (then with the first sampling
    solver, whose horizon plan_real's candidates take) or when the grid has no sampling solver (then
    the diagnostics' default solver)."""
    d = sweep.diagnostics
    sampling = [s for s in sweep.solvers if is_sampling(s) and unfit(s, objective) is None]
    if "solver" in d.model_fields_set or not sampling or not set(d.run) & set(SOLVER_DIAGNOSTICS):
        return [diagnostics_config(d, sampling[0] if sampling else None)]
    return [diagnostics_config(d, s) for s in sampling]


def baseline_diagnostics(sweep: Sweep) -> DiagnosticsConfig:
    """The first diagnose job's config of the baseline arm: the pairs and candidates the noisy-oracle
    calibration shares, and what the file's pair counts are checked on."""
    return diagnose_configs(sweep, objectives(sweep.baseline, sweep.variants.get(sweep.baseline))[0])[0]


def expand(sweep: Sweep) -> JobGraph:
    """collect (per task) -> train (variant x setting x seed) -> evaluate / diagnose (per checkpoint)
    -> aggregate (the sweep's paired statistics and report); and per task one evaluate job per
    reference, on the collected dataset alone (its id does not depend on the variants or seeds)."""
    jobs: list[Job] = []
    resolution = sweep.dataset.resolution or preset_resolution(sweep.preset)
    settings, model = resolve_preset(train_settings(sweep), sweep.preset)
    d = sweep.dataset
    results: list[str] = []
    resolutions = {}
    for task in sweep.task_list:
        resolutions[task] = resolution
        collect = _make(JobKind.COLLECT, CollectConfig(
            task=task, policy=dataset_value(d.policy, task) or DEFAULT_POLICY[task],
            episodes=dataset_value(d.episodes, task), resolution=resolution, seed=d.seed,
            max_steps=_max_steps(dataset_value(d.max_steps, task), task)), (), f"{task} data")
        jobs.append(collect)
        for variant, grid in sweep.variants.items():
            for objective in objectives(variant, grid):
                for seed in sweep.train.seeds:
                    config = TrainJob(**settings.model_dump(), objective=objective, task=task, dataset=collect.id,
                                      preset=sweep.preset, model=model, seed=seed, split_seed=d.split_seed)
                    train = _make(JobKind.TRAIN, config, (collect.id,), f"{task} {objective.label} s{seed}")
                    jobs.append(train)
                    for job in checkpoint_jobs(sweep, train):
                        jobs.append(job)
                        results.append(job.id)
        for job in reference_jobs(sweep, task, collect) + calibration_jobs(sweep, task, collect):
            jobs.append(job)
            results.append(job.id)
    trains = [j.id for j in jobs if j.kind == JobKind.TRAIN]
    jobs.append(_make(JobKind.AGGREGATE, AggregateJob(sweep=sweep.name, baseline=sweep.baseline, analysis=sweep.analysis),
                      tuple(trains + results), f"{sweep.name} aggregate"))
    return JobGraph(sweep, tuple(jobs), resolutions)


def _max_steps(value: int | None, task: str) -> int:
    from dalewm.data.experts import episode_limit

    return int(value or episode_limit(task))


def checkpoint_jobs(sweep: Sweep, train: Job) -> list[Job]:
    """The evaluate and diagnose jobs of every chosen checkpoint of ``train``: one evaluate job per solver
    of the grid that plans the arm, one diagnose job per ``diagnose_configs`` entry."""
    c: TrainJob = train.config
    grid = sweep.solvers
    solvers = [s for s in grid if unfit(s, c.objective) is None]
    diagnostics = diagnose_configs(sweep, c.objective) if sweep.diagnostics.run else []
    stage_solvers = [d.solver for d in diagnostics]
    out = []
    for epoch in sweep.train.checkpoint_epochs():
        common = {"task": c.task, "train": train.id, "dataset": c.dataset, "epoch": epoch, "split_seed": c.split_seed}
        for solver in solvers:
            name = f" {solver_label(solver, grid)}" if len(grid) > 1 else ""
            out.append(_make(JobKind.EVALUATE, EvaluateJob(**evaluation(sweep.evaluate, solver).model_dump(), **common),
                             (train.id,), f"{train.label} e{epoch} evaluate{name}"))
        for i, cfg in enumerate(diagnostics):
            run = [n for n in DIAGNOSTICS if n in sweep.diagnostics.run and (i == 0 or n in SOLVER_DIAGNOSTICS)]
            name = f" {solver_label(cfg.solver, stage_solvers)}" if len(diagnostics) > 1 else ""
            out.append(_make(JobKind.DIAGNOSE, DiagnoseJob(**common, run=run, diagnostics=cfg), (train.id,),
                             f"{train.label} e{epoch} diagnose{name}"))
    return out


def reference_jobs(sweep: Sweep, task: str, collect: Job) -> list[Job]:
    """The evaluate jobs of the sweep's references on ``collect``'s dataset: the variants' episodes
    (same episodes per seed, seeds and budget); only the oracle plans, so only its jobs name a solver
    (one per solver of the grid that can plan a simulator) and the warm start."""
    ev = sweep.evaluate
    if ev is None:
        return []
    grid = ev.solvers
    out = []
    for name in ev.references:
        plans = name == "oracle"
        for solver in [s for s in grid if unfit(s, None) is None] if plans else [None]:
            config = EvaluateJob(**evaluation(ev, grid[0]).model_dump(exclude={"solver", "warm_start"}), task=task,
                                 dataset=collect.id, reference=name, split_seed=sweep.dataset.split_seed,
                                 solver=solver, warm_start=ev.warm_start and plans)
            label = f" {solver_label(solver, grid)}" if plans and len(grid) > 1 else ""
            out.append(_make(JobKind.EVALUATE, config, (collect.id,), f"{task} {name} (reference) evaluate{label}"))
    return out


NOISY_ORACLE = "noisy_oracle"


def calibration_jobs(sweep: Sweep, task: str, collect: Job) -> list[Job]:
    """The diagnose jobs of the noisy oracle, one per sigma of ``diagnostics.calibration``: every diagnostic
    of ``diagnostics.run`` on ``collect``'s dataset, with the baseline's (first) diagnostics configuration,
    so its numbers sit on the same pairs and candidates as the models'."""
    d = sweep.diagnostics
    sigmas = dataset_value(d.calibration, task) or []
    if not d.run or not sigmas:
        return []
    cfg = baseline_diagnostics(sweep)
    return [_make(JobKind.DIAGNOSE, DiagnoseJob(task=task, dataset=collect.id, split_seed=sweep.dataset.split_seed,
                                                run=[n for n in DIAGNOSTICS if n in d.run], diagnostics=cfg,
                                                reference=NOISY_ORACLE, sigma=float(sigma)),
                  (collect.id,), f"{task} noisy oracle sigma={sigma:g} diagnose") for sigma in sigmas]


def is_reference_job(job: Job | dict) -> bool:
    """Whether an evaluate or diagnose job measures a reference (no training job behind it)."""
    if isinstance(job, Job):
        return isinstance(job.config, (EvaluateJob, DiagnoseJob)) and job.config.is_reference
    return (job.get("kind") in (JobKind.EVALUATE, JobKind.DIAGNOSE)
            and job.get("config", {}).get("reference") is not None)
