"""The schema of sweep files: their typed sections, each validating its own fields.

A sweep file names a task (or tasks), a model preset, how to collect each task's dataset, the variants
with their parameter grids, training, the online evaluation, the diagnostics and the resources. Its
sections are dalewm's own configurations: ``train`` is ``dalewm.training.config.TrainSettings`` (plus
the training seeds and the checkpoints to evaluate), ``evaluate`` is
``dalewm.planning.evaluation.EvaluationConfig`` with its solver (plus the references; ``solver`` may
also be a list, a grid of solvers evaluated side by side) and ``diagnostics`` is
``dalewm.diagnostics.config.DiagnosticsConfig`` (plus the diagnostics to run), so a new field of those
configs is a sweep key without an edit here. ``sweep_json_schema()`` is the JSON Schema of the file
(``orchestrator sweep --schema``). The schema builds nothing: ``orchestrator.job_graph`` builds each job's
configuration from these sections and ``expand`` turns a sweep into jobs; ``orchestrator.sweep`` reads a
file and checks it whole (what no single section can: the per-task values, the held-out units, that
every job it implies can be built).

Which solver plans which model (``unfit``): every solver plans a trained checkpoint, except one with
``goal_start`` where the arm trains no goal-action head; the oracle reference is planned by every
sampling solver without ``goal_start`` (it is a simulator: no gradient, no heads).
"""

from __future__ import annotations

import itertools
from typing import Annotated, Literal

from pydantic import (Field, NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt, TypeAdapter, WrapValidator,
                      model_validator)

from dalewm.config import Config
from dalewm.diagnostics.config import DIAGNOSTICS, DiagnosticsConfig
from dalewm.envs import TASK_NAMES
from dalewm.model.config import PRESETS
from dalewm.model.objective import SWEEPABLE, VARIANT_NAMES, Objective
from dalewm.planning.solver_configs import CEMConfig
from dalewm.planning.solvers import SolverConfig, needs_gradient
from dalewm.planning.evaluation import EvaluationConfig
from dalewm.planning.references import REFERENCES, ROLES
from dalewm.training.config import TrainSettings

# SPEC section 4: who collects each task's data.
DEFAULT_POLICY = {"pusht": "expert", "tworoom": "expert", "reacher": "random", "cube": "expert"}

NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"

Task = Literal[TASK_NAMES]
Grid = dict[Literal[SWEEPABLE], float | list[float]]

_ONE_SOLVER, _SOLVER_LIST = TypeAdapter(SolverConfig), TypeAdapter(list[SolverConfig])


def _one_or_list(value, handler, info):
    """A solver or a list of them, each validated as ``SolverConfig`` (errors name ``solver.mppi`` or
    ``solver[1].mppi``, never the union's branches); the file is validated strictly."""
    return (_SOLVER_LIST if isinstance(value, list) else _ONE_SOLVER).validate_python(value, strict=True)


SolverGrid = Annotated[SolverConfig | list[SolverConfig], WrapValidator(_one_or_list)]


def unfit(solver, objective: Objective | None) -> str | None:
    """Why ``solver`` cannot plan a model, or None: a trained arm (its ``objective``) or, with None, the
    oracle (a simulator: no gradient, no heads)."""
    if objective is None and needs_gradient(solver):
        return f"the {solver.kind} solver needs a differentiable model, and the oracle plans on the simulator"
    if solver.goal_start and (objective is None or "goal" not in objective.active_heads()):
        return (f"goal_start starts the {solver.kind} proposal at the goal-action head's actions, and "
                f"{'the oracle has' if objective is None else 'this arm trains'} no goal-action head")
    return None


class DatasetSection(Config):
    """How each task's dataset is collected (SPEC section 4). Scalars or {task: value} mappings."""

    episodes: PositiveInt | dict[Task, PositiveInt]
    """episodes to collect (per task with a mapping)"""
    policy: str | dict[Task, str] | None = None
    """collecting policy; default per task: pusht/cube expert, tworoom (noisy) expert, reacher random"""
    resolution: PositiveInt | None = None
    """frame size in pixels; default: the model preset's resolution"""
    seed: NonNegativeInt = 0
    """dataset seed (every episode's seed derives from it)"""
    max_steps: PositiveInt | dict[Task, PositiveInt] | None = None
    """episode step limit; default: the policy's"""
    split_seed: NonNegativeInt = 0
    """seed of the train/validation split (training and evaluation share it)"""


class TrainSection(TrainSettings):
    """Training jobs, one per variant x parameter setting x training seed: TrainSettings, plus these."""

    seeds: list[NonNegativeInt] = Field(default_factory=lambda: [0], min_length=1)
    """training seeds (randomness is matched across variants per seed)"""
    checkpoints: Literal["last", "all"] | list[PositiveInt] = "last"
    """epochs to evaluate: 'last', 'all' or a list of epochs"""

    @model_validator(mode="after")
    def _check_section(self):
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError("seeds: lists a seed twice")
        if isinstance(self.checkpoints, list):
            if not self.checkpoints:
                raise ValueError("checkpoints: must list at least one epoch")
            for e in self.checkpoints:
                if not 1 <= e <= self.epochs:
                    raise ValueError(f"checkpoints: epoch {e} outside 1..{self.epochs}")
        return self

    def checkpoint_epochs(self) -> list[int]:
        if self.checkpoints == "last":
            return [self.epochs]
        if self.checkpoints == "all":
            return list(range(1, self.epochs + 1))
        return sorted(set(self.checkpoints))


class EvaluateSection(EvaluationConfig):
    """Online closed-loop MPC evaluation (SPEC section 7): EvaluationConfig, plus the references; its solver
    may be a list (a grid: one evaluation per solver of each checkpoint and of the oracle)."""

    solver: SolverGrid = Field(default_factory=CEMConfig)
    """the planner {kind: cem | icem | mppi | gradient, ...its fields}, or a list of planners: every checkpoint
    (and the oracle reference) is then evaluated once with each solver that can plan it; the default is the
    paper's CEM 300 x 30"""
    references: list[Literal[REFERENCES]] = Field(
        default_factory=lambda: list(REFERENCES),
        description="references evaluated once per dataset on the same episodes, of: "
                    + ", ".join(f"{r} ({ROLES[r]})" for r in REFERENCES) + "; [] turns them off")

    @model_validator(mode="after")
    def _check_references(self):
        if len(set(self.references)) != len(self.references):
            raise ValueError("references: names a reference twice")
        solvers = self.solvers
        if not solvers:
            raise ValueError("solver: an empty list (give one solver, or several)")
        for i, s in enumerate(solvers):
            if s in solvers[:i]:
                raise ValueError(f"solver: entry {i} repeats entry {solvers.index(s)} (each solver once)")
        why = [unfit(s, None) for s in solvers]
        if "oracle" in self.references and all(why):
            raise ValueError(f"solver: {'; '.join(dict.fromkeys(why))} (leave oracle out of references, or plan "
                             f"with cem, icem or mppi)")
        return self

    @property
    def solvers(self) -> list:
        """The solver grid: ``solver`` as a list (one entry for a single solver)."""
        return list(self.solver) if isinstance(self.solver, list) else [self.solver]

class DiagnosticsSection(DiagnosticsConfig):
    """Which diagnostics run on every evaluated checkpoint (``run``), and their DiagnosticsConfig. cem_stage
    and elite_geometry plan with each sampling solver of ``evaluate.solver`` that plans the checkpoint (one
    diagnose job each), or with this section's own ``solver`` when the file gives one; without a sampling
    solver in the evaluation, with the default's paper CEM."""

    run: list[Literal[DIAGNOSTICS]] = Field(default_factory=list)
    """diagnostics to run (an empty list: none)"""
    calibration: list[NonNegativeFloat] | dict[str, list[NonNegativeFloat]] = Field(default_factory=list)
    """sigmas of the noisy oracle (the simulator with N(0, sigma^2) error on its predictions, in task-state
    units: px on PushT and TwoRoom, rad on Reacher, m on Cube), each run through every diagnostic of ``run``
    on each task's dataset, so the report reads the models against known errors; a list for every task or
    one per task ({pusht: [0, 1, 2, 4, 8], reacher: [0, 0.05]}); [] runs none"""

    @model_validator(mode="after")
    def _check_run(self):
        if len(set(self.run)) != len(self.run):
            raise ValueError("run: names a diagnostic twice")
        for sigmas in (self.calibration.values() if isinstance(self.calibration, dict) else [self.calibration]):
            if len(set(sigmas)) != len(sigmas):
                raise ValueError("calibration: names a sigma twice")
        if self.calibration and not self.run:
            raise ValueError("calibration: runs the diagnostics of run, which is empty")
        return self

class ResourcesSection(Config):
    """What jobs ask Ray for. Never part of a job's identity: results do not depend on it."""

    sim_workers: PositiveInt = 2
    """CPU simulation workers per evaluation / diagnosis"""
    collect_workers: PositiveInt | None = None
    """CPU simulation workers per collection (default: sim_workers); a dataset does not depend on it, and
    collection runs before anything that could share its CPUs, so a small machine gives it all of them"""
    train_cpus: PositiveInt = 1
    """CPUs per training job"""
    gpus_per_train: float = Field(1.0, ge=0)
    """GPUs per training job (ignored where the cluster has none)"""
    model_server_gpus: float = Field(0.5, ge=0)
    """GPUs for the model server of an evaluation (ignored without GPUs)"""
    train_resources: dict[str, PositiveFloat] = {}
    """custom Ray resources each training job needs, e.g. {accelerator_h100: 1} (nodes must offer them)"""
    model_server_resources: dict[str, PositiveFloat] = {}
    """custom Ray resources the model server of an evaluation or diagnosis needs"""
    job_retries: NonNegativeInt = 2
    """times a job is run again when Ray loses its work (a worker process or node died)"""


# metrics a sweep may declare as primary endpoints: online success and the per-pair ranking diagnostics
ENDPOINTS = ("online_success", "plan_real_spearman", "cem_stage_spearman_random", "cem_stage_spearman_mid",
             "cem_stage_spearman_elite", "margin_p", "margin_kappa", "margin_tau_a", "cost_range_ratio",
             "disp_action_spearman")


class AnalysisSection(Config):
    """The claim the sweep tests, declared before it runs: the primary endpoints, and the level and power
    the design is sized for (``--dry-run`` prints the smallest effect the seeds can detect)."""

    primary: list[Literal[ENDPOINTS]] = Field(default_factory=lambda: ["online_success", "plan_real_spearman"],
                                              min_length=1)
    """metrics whose comparisons with the baseline (last epoch, the primary solver, a diagnostic on the task's
    planning cost: the oracle's, ``pose`` on PushT) form each task's Holm family; every other test in the
    report is exploratory"""
    alpha: float = Field(0.05, gt=0, lt=1)
    """two-sided level of the primary tests (family-wise, by Holm's correction)"""
    power: float = Field(0.8, gt=0, lt=1)
    """the power the minimum detectable effect is stated at"""

    @model_validator(mode="after")
    def _check_primary(self):
        if len(set(self.primary)) != len(self.primary):
            raise ValueError("primary: names an endpoint twice")
        return self


class Sweep(Config):
    """One sweep file."""

    name: str = Field(pattern=NAME_PATTERN)
    """sweep name (letters, digits, _ . -; at most 64): rows of the result store carry it"""
    variants: dict[Literal[VARIANT_NAMES], Grid | None]
    """variant -> parameter grid, e.g. {dalewm: {beta: [0.03, 0.1, 0.3]}}; lists are crossed; {} trains
    nothing: the sweep measures each task's references and noisy-oracle calibration alone (is the task
    solvable, where are the floors, what does a known error score) before any model is trained"""
    dataset: DatasetSection
    """dataset collection per task"""
    task: Task | None = None
    """the task (pusht, tworoom, reacher, cube)"""
    tasks: list[Task] | None = None
    """several tasks (cross-environment sweeps); instead of task"""
    preset: Literal[tuple(PRESETS)] = "paper"
    """model preset: paper, small or tiny"""
    baseline: str = "lewm"
    """variant the paired statistics compare against"""
    description: str = ""
    """free text"""
    train: TrainSection = Field(default_factory=TrainSection)
    """training"""
    evaluate: EvaluateSection | None = Field(default_factory=EvaluateSection)
    """online evaluation (null: none)"""
    diagnostics: DiagnosticsSection = Field(default_factory=DiagnosticsSection)
    """offline diagnostics"""
    resources: ResourcesSection = Field(default_factory=ResourcesSection)
    """Ray resources"""
    analysis: AnalysisSection = Field(default_factory=AnalysisSection)
    """the primary endpoints and the level and power of their tests"""

    @property
    def task_list(self) -> list[str]:
        return list(self.tasks) if self.tasks else [self.task]

    @property
    def solvers(self) -> list:
        """The evaluation's solver grid (empty without an evaluation)."""
        return self.evaluate.solvers if self.evaluate is not None else []

def sweep_json_schema() -> dict:
    """The JSON Schema of a sweep file (editors complete and check sweep files with it)."""
    schema = Sweep.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "dalewm sweep file"
    return schema


def preset_resolution(preset: str) -> int:
    """The frame size a model preset trains on (dalewm.model.config.PRESETS)."""
    return int(PRESETS[preset].resolution)


def preset_names() -> tuple[str, ...]:
    return tuple(PRESETS)


def dataset_value(value, task: str):
    return value.get(task) if isinstance(value, dict) else value


def objectives(variant: str, grid: dict | None) -> list[Objective]:
    """The grid's points (lists are crossed, in file order) as the objectives they train: the variant's
    defaults with each point's weights."""
    grid = grid or {}
    lists = [grid[k] if isinstance(grid[k], list) else [grid[k]] for k in grid]
    return [Objective.of(variant, **dict(zip(grid, point))) for point in itertools.product(*lists)]
