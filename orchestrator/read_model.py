"""The read side's one view of a result store: its sweep definitions and job records, read once, as typed jobs.

Every reader (``orchestrator.query`` and ``compare``, the report and its sections, ``plan_times``,
``open_store().frame()``) works on a ``ReadModel``: the newest definition of every sweep name
(``ResultStore.sweeps``), each of its jobs a ``StoredJob`` (its ``JobKind``, its configuration as its typed
class (``job_graph.job_config``), the ids it consumes, its id, its label and the store's record of it), and
the ``Unit`` of every finished train, evaluate and diagnose job: where its results came from. Readers
compare kinds with ``JobKind`` and read a configuration by its fields, never by keys. ``read(store)`` builds
the model, or passes one through, so that a caller that has read the store (the report) hands that one
view to everything it calls instead of each reading every record again.

A unit's configuration columns come from the typed configurations, the way a trial's config becomes
columns of a results frame: the arm's variant and label, one column per loss weight of the training
objective (``TrainJob.objective``; every field but ``variant``), the task, the preset, the training seed, the
checkpoint epoch and the solver label. A weight's column is its name for the weights the query has always
shown under their names (``KEPT_NAMES``: lambda_sig, alpha, beta) and ``<name>_weight`` for every other
(``reward_weight``, ``value_weight``), so that no weight takes the name of a metric or of a row's
``value``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from pydantic import ValidationError

from dalewm.diagnostics.config import SOLVER_DIAGNOSTICS
from dalewm.errors import InputError
from dalewm.model.objective import WEIGHT_FIELDS, Objective
from orchestrator.job_graph import (DiagnoseJob, EvaluateJob, Job, JobKind, canonical_json, is_reference_job, job_config,
                                    solver_labels)
from orchestrator.store import DONE, ResultStore


KEPT_NAMES = ("lambda_sig", "alpha", "beta")
"""weights whose column is their own name, as the query has always shown them (docs/results-store.md)"""
WEIGHT_COLUMNS: dict[str, str] = {name: name if name in KEPT_NAMES else f"{name}_weight" for name in WEIGHT_FIELDS}
"""loss weight -> its column (``reward`` -> ``reward_weight``: ``reward`` and ``value`` are also metric names,
and ``value`` the column of a row's number)"""


@dataclass
class Unit:
    """Where a result came from: its sweep, its training job's configuration and checkpoint epoch.

    A reference (``oracle``, ``greedy``, ``random``) has its name as variant and arm, and no weights,
    training seed or epoch: it is evaluated once per dataset, beside every variant.
    """

    sweep: str
    task: str
    variant: str
    arm: str
    weights: dict
    arm_value: Objective | None   # the trained arm (variant and weights); None for a reference
    train_seed: int | None
    preset: str
    epoch: int | None
    solver: str | None = None  # the solver label of an evaluation's planner or a diagnosis's CEM-stage runs

    def columns(self) -> dict:
        """The unit's configuration columns (see the module docstring)."""
        return {"sweep": self.sweep, "task": self.task, "variant": self.variant, "arm": self.arm,
                **{column: self.weights.get(name) for name, column in WEIGHT_COLUMNS.items()},
                "train_seed": self.train_seed, "epoch": self.epoch, "solver": self.solver, "preset": self.preset}


UNIT_COLUMNS: tuple[str, ...] = ("sweep", "task", "variant", "arm", *sorted(WEIGHT_COLUMNS.values()), "train_seed",
                                 "epoch", "solver")
"""the configuration columns of a frame row, in the frame's order (the weights by name; ``preset`` is shown last)"""


@dataclass(frozen=True)
class StoredJob(Job):
    """A job of a stored sweep definition, typed as the job graph made it, with the store's record of it."""

    record: dict | None = None
    """the job's committed record (its group's attributes); None while the store holds none"""

    @property
    def done(self) -> bool:
        return self.record is not None and self.record.get("state") == DONE


@dataclass(frozen=True)
class StoredSweep:
    """The newest stored definition of one sweep name, its jobs typed."""

    name: str
    sweep_id: str
    baseline: str
    definition: dict
    """the sweep as its file gave it (description, preset, analysis, ...)"""
    jobs: tuple[StoredJob, ...]

    def by_id(self) -> dict[str, StoredJob]:
        return {j.id: j for j in self.jobs}

    def of_kind(self, kind: JobKind) -> list[StoredJob]:
        return [j for j in self.jobs if j.kind == kind]


def stored_job(job: dict, record: dict | None, where: str) -> StoredJob:
    """A sweep record's job entry as a ``StoredJob``; an entry this code cannot read is an InputError."""
    try:
        kind = JobKind(job["kind"])
        return StoredJob(kind, job_config(kind, job["config"]), tuple(job["deps"]), job["id"], job["label"], record)
    except (KeyError, ValueError, ValidationError) as exc:
        reason = " ".join(str(exc).split())[:200]
        raise InputError(where, str(job.get("id", "")), f"a stored job this code cannot read ({exc.__class__.__name__}: "
                                                        f"{reason}): rerun the sweep into a new store") from None


def solver_coordinates(jobs: Iterable[Job]) -> dict[str, str]:
    """job id -> solver label, for a sweep's evaluate jobs that plan and its diagnose jobs that run a
    solver diagnostic (cem_stage, elite_geometry); each kind's labels tell its own solvers apart."""
    jobs = list(jobs)
    evaluations = {j.id: j.config.solver.to_dict() for j in jobs
                   if isinstance(j.config, EvaluateJob) and j.config.solver is not None}
    diagnoses = {j.id: j.config.diagnostics.solver.to_dict() for j in jobs
                 if isinstance(j.config, DiagnoseJob) and set(j.config.run) & set(SOLVER_DIAGNOSTICS)}
    out = {}
    for configs in (evaluations, diagnoses):
        labels = solver_labels(configs.values())
        out.update({job_id: labels[canonical_json(c)] for job_id, c in configs.items()})
    return out


def primary_solver(sweep: StoredSweep, coordinates: dict[str, str] | None = None) -> str | None:
    """The solver a sweep's variant tables use (and its solver table pairs against): the first solver of its
    grid that plans the baseline variant (its first evaluate job in expansion order), else the first
    CEM-stage solver of the baseline's diagnoses; None when it planned nothing."""
    coordinates = solver_coordinates(sweep.jobs) if coordinates is None else coordinates
    variant = {j.id: j.config.objective.variant for j in sweep.of_kind(JobKind.TRAIN)}
    for kind in (JobKind.EVALUATE, JobKind.DIAGNOSE):
        for job in sweep.of_kind(kind):
            if job.id in coordinates and not is_reference_job(job) and variant.get(job.config.train) == sweep.baseline:
                return coordinates[job.id]
    return None


def reference_arm(config: EvaluateJob | DiagnoseJob) -> str:
    """A reference's arm label: its name, with the noisy oracle's sigma (``noisy_oracle(sigma=2)``)."""
    sigma = config.sigma if isinstance(config, DiagnoseJob) else None
    return config.reference if sigma is None else f"{config.reference}(sigma={float(sigma):g})"


@dataclass
class ReadModel:
    """A result store read once: the newest definition of every sweep with its jobs typed and their records,
    and the units of the finished jobs (``units``: (unit, job) in sweep and expansion order)."""

    store: ResultStore
    records: dict[str, dict]
    sweeps: tuple[StoredSweep, ...]
    solvers: dict[str, dict[str, str]]
    """sweep name -> job id -> solver label (``solver_coordinates``)"""
    units: list[tuple[Unit, StoredJob]]
    cache: dict = field(default_factory=dict)
    """what readers derive from the model once and share (``orchestrator.query.unit_samples``)"""

    def sweep(self, name: str) -> StoredSweep | None:
        return next((s for s in self.sweeps if s.name == name), None)

    def primary_solver(self, name: str) -> str | None:
        """The primary solver of sweep ``name`` (``primary_solver``); None for a sweep the store lacks."""
        sweep = self.sweep(name)
        return None if sweep is None else primary_solver(sweep, self.solvers[sweep.name])

    def arms(self) -> dict:
        """Arm label -> the arm's training objective (variant and weights), for every trained arm: what
        compare and report select and order arms by, so that no label is parsed."""
        return {unit.arm: unit.arm_value for unit, _ in self.units if unit.arm_value is not None}


def read(store: ResultStore | ReadModel) -> ReadModel:
    """The read model of ``store``: read now from a ``ResultStore``, or the model itself when given one."""
    if isinstance(store, ReadModel):
        return store
    records = store.records()
    sweeps = []
    for s in store.sweeps():
        where = f"{store.location}/sweeps/{s['name']}"
        jobs = tuple(stored_job(j, records.get(j.get("id")), where) for j in s["jobs"])
        definition = s.get("definition")
        sweeps.append(StoredSweep(s["name"], s.get("sweep_id", ""), s.get("baseline", "lewm"),
                                  definition if isinstance(definition, dict) else {}, jobs))
    solvers = {s.name: solver_coordinates(s.jobs) for s in sweeps}
    units = [pair for s in sweeps for pair in _units(s, solvers[s.name])]
    return ReadModel(store, records, tuple(sweeps), solvers, units)


def _units(sweep: StoredSweep, solvers: dict[str, str]) -> list[tuple[Unit, StoredJob]]:
    """(unit, job) for every finished train, evaluate and diagnose job of ``sweep``."""
    jobs = sweep.by_id()
    presets = {j.config.task: j.config.preset for j in sweep.of_kind(JobKind.TRAIN)}
    out = []
    for job in sweep.jobs:
        if job.kind not in (JobKind.TRAIN, JobKind.EVALUATE, JobKind.DIAGNOSE) or not job.done:
            continue
        solver = solvers.get(job.id)
        c = job.config
        if is_reference_job(job):
            out.append((Unit(sweep.name, c.task, c.reference, reference_arm(c), {}, None, None, presets.get(c.task),
                             None, solver), job))
            continue
        train = job if job.kind == JobKind.TRAIN else jobs[c.train]
        objective = train.config.objective
        epoch = c.epoch if isinstance(c, (EvaluateJob, DiagnoseJob)) else None
        out.append((Unit(sweep.name, train.config.task, objective.variant, objective.label, objective.weights,
                         objective, int(train.config.seed), train.config.preset, epoch, solver), job))
    return out
