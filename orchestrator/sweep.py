"""Sweep files: the typed schema, loading and validation (one InputError naming file, field and reason).

A sweep file names a task (or tasks), a model preset, how to collect each task's dataset, the variants
with their parameter grids, training, the online evaluation, the diagnostics and the resources. Its
sections are dalewm's own configurations: ``train`` is ``dalewm.training.config.TrainSettings`` (plus
the training seeds and the checkpoints to evaluate), ``evaluate`` is
``dalewm.planning.evaluation.EvaluationConfig`` with its solver (plus the references; ``solver`` may
also be a list, a grid of solvers evaluated side by side) and ``diagnostics`` is
``dalewm.diagnostics.config.DiagnosticsConfig`` (plus the diagnostics to run), so a new field of those
configs is a sweep key without an edit here. ``sweep_json_schema()`` is the JSON Schema of the file
(``orchestrator sweep --schema``). ``orchestrator.job_graph.expand`` turns a sweep into jobs.

Which solver plans which model (``unfit``): every solver plans a trained checkpoint, except one with
``goal_start`` where the arm trains no goal-action head; the oracle reference is planned by every
sampling solver without ``goal_start`` (it is a simulator: no gradient, no heads).
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (Field, NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt, TypeAdapter, ValidationError,
                      WrapValidator, model_validator)

from dalewm.config import Config
from dalewm.diagnostics.config import DIAGNOSTICS, SOLVER_DIAGNOSTICS, DiagnosticsConfig
from dalewm.envs import TASK_NAMES
from dalewm.errors import InputError, input_error
from dalewm.errors import field_named
from dalewm.model.config import PRESETS
from dalewm.model.objective import SWEEPABLE, VARIANT_NAMES, Objective
from dalewm.planning.solver_configs import CEMConfig
from dalewm.planning.solvers import SolverConfig, is_sampling, needs_gradient
from dalewm.planning.evaluation import EvaluationConfig
from dalewm.planning.references import REFERENCES, ROLES
from dalewm.training.config import TrainConfig, TrainSettings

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

    def settings(self) -> TrainSettings:
        """The TrainSettings part (what a training job carries)."""
        return TrainSettings(**{k: getattr(self, k) for k in TrainSettings.model_fields})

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

    def evaluation(self, solver) -> EvaluationConfig:
        """The EvaluationConfig of one evaluation: these settings with ``solver`` (one of ``solvers``)."""
        return EvaluationConfig(**{k: getattr(self, k) for k in EvaluationConfig.model_fields if k != "solver"},
                                solver=solver)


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

    def config(self, solver=None) -> DiagnosticsConfig:
        """The resolved DiagnosticsConfig for the CEM-stage runs of ``solver`` (an evaluation's solver, or
        None): the file's settings, with its own ``solver`` if it gives one, else ``solver`` when it samples
        (planning once per pair: its receding horizon is its horizon), else the default's."""
        given = {k: getattr(self, k) for k in self.model_fields_set if k not in ("run", "calibration")}
        if "solver" not in given and solver is not None and is_sampling(solver):
            given["solver"] = type(solver)(**{**solver.model_dump(), "receding_horizon": solver.horizon})
        return DiagnosticsConfig(**given)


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

    def diagnose_configs(self, objective: Objective) -> list[DiagnosticsConfig]:
        """The DiagnosticsConfig of each diagnose job of a checkpoint trained for ``objective``: one per sampling
        solver of the grid that plans it (the first job also runs the diagnostics that use no solver); one
        when the file names diagnostics.solver, when no solver diagnostic runs (then with the first sampling
        solver, whose horizon plan_real's candidates take) or when the grid has no sampling solver (then
        the diagnostics' default solver)."""
        sampling = [s for s in self.solvers if is_sampling(s) and unfit(s, objective) is None]
        if "solver" in self.diagnostics.model_fields_set or not sampling \
                or not set(self.diagnostics.run) & set(SOLVER_DIAGNOSTICS):
            return [self.diagnostics.config(sampling[0] if sampling else None)]
        return [self.diagnostics.config(s) for s in sampling]

    def diagnostics_config(self) -> DiagnosticsConfig:
        """The first diagnose job's config of the baseline arm (what the pair counts are checked on)."""
        return self.diagnose_configs(objectives(self.baseline, self.variants.get(self.baseline))[0])[0]


def sweep_json_schema() -> dict:
    """The JSON Schema of a sweep file (editors complete and check sweep files with it)."""
    schema = Sweep.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "dalewm sweep file"
    return schema


# ---------------------------------------------------------------------------------------------------
# Loading and validation
# ---------------------------------------------------------------------------------------------------

def _implemented_tasks() -> dict[str, str | None]:
    """task name -> None if it can be built here, else why not."""
    from dalewm.envs import task_class

    out = {}
    for name in TASK_NAMES:
        try:
            task_class(name)
            out[name] = None
        except ModuleNotFoundError as exc:
            out[name] = f"has no implementation in this checkout (module {exc.name} is missing)"
        except ImportError as exc:
            out[name] = f"cannot be imported here ({exc})"
    return out


def preset_resolution(preset: str) -> int:
    """The frame size a model preset trains on (dalewm.model.config.PRESETS)."""
    return int(PRESETS[preset].resolution)


def preset_names() -> tuple[str, ...]:
    return tuple(PRESETS)


def parse_sweep(data: Any, where: str, preset_override: str | None = None) -> Sweep:
    """Validate a parsed YAML document; ``preset_override`` (``--preset``) replaces the preset and the
    sizes it implies (the dataset resolution)."""
    if not isinstance(data, dict):
        raise InputError(where, "", "a sweep file must be a YAML mapping")
    if preset_override is not None:
        if preset_override not in PRESETS:
            raise InputError("--preset", preset_override, f"unknown preset; known: {', '.join(PRESETS)}")
        data = {**data, "preset": preset_override}
        if isinstance(data.get("dataset"), dict):
            data["dataset"] = {k: v for k, v in data["dataset"].items() if k != "resolution"}
    try:
        sweep = Sweep.model_validate(data, strict=True)
    except ValidationError as exc:
        raise input_error(where, exc, model=Sweep) from None
    if (sweep.task is None) == (sweep.tasks is None):
        raise InputError(where, "task", "give exactly one of 'task' and 'tasks'")
    tasks = sweep.task_list
    if not tasks:
        raise InputError(where, "tasks", "must name at least one task")
    if len(set(tasks)) != len(tasks):
        raise InputError(where, "tasks", "names a task twice")
    status = _implemented_tasks()
    for t in tasks:
        if status[t] is not None:
            raise InputError(where, "task" if sweep.task is not None else "tasks", f"task {t!r} {status[t]}")
    _check_dataset(sweep, where)
    _check_train(sweep, where)
    _check_variants(sweep, where)
    _check_solvers(sweep, where)
    _check_diagnostics(sweep, where)
    _check_units(sweep, where)
    return sweep


def _per_task(value, tasks: list[str], where: str, path: str, complete: bool) -> None:
    if isinstance(value, dict):
        for t in value:
            if t not in tasks:
                raise InputError(where, f"{path}.{t}", f"not a task of this sweep ({', '.join(tasks)})")
        missing = [t for t in tasks if t not in value]
        if missing and complete:
            raise InputError(where, path, f"no value for task(s) {', '.join(missing)}")


def _check_dataset(sweep: Sweep, where: str) -> None:
    from dalewm.data.experts import POLICIES, known_policies

    d, tasks = sweep.dataset, sweep.task_list
    _per_task(d.episodes, tasks, where, "dataset.episodes", complete=True)
    _per_task(d.policy, tasks, where, "dataset.policy", complete=False)
    _per_task(d.max_steps, tasks, where, "dataset.max_steps", complete=False)
    for t in tasks:
        if dataset_value(d.episodes, t) < 2:
            raise InputError(where, "dataset.episodes", "must be at least 2 (a train/validation split needs two)")
        policy = dataset_value(d.policy, t) or DEFAULT_POLICY[t]
        if (t, policy) not in POLICIES:
            raise InputError(where, "dataset.policy", f"unknown policy {policy!r} for task {t!r}; "
                                                      f"known task/policy pairs: {', '.join(known_policies())}")
    if d.resolution is not None and d.resolution != preset_resolution(sweep.preset):
        raise InputError(where, "dataset.resolution", f"{d.resolution} px, but preset {sweep.preset} trains on "
                                                      f"{preset_resolution(sweep.preset)} px (leave it out)")


def _check_train(sweep: Sweep, where: str) -> None:
    """The training settings against the preset they resolve with (a batch the devices cannot split), here
    rather than when the job graph resolves the preset (``orchestrator.job_graph.resolve_preset``)."""
    try:
        TrainConfig(**sweep.train.settings().model_dump(), preset=sweep.preset, dataset="", out="")
    except ValidationError as exc:
        raise input_error(where, exc, prefix="train", model=TrainConfig) from None


def _check_variants(sweep: Sweep, where: str) -> None:
    for name, grid in sweep.variants.items():
        path = f"variants.{name}"
        for key, values in (grid or {}).items():
            vals = values if isinstance(values, list) else [values]
            if not vals:
                raise InputError(where, f"{path}.{key}", "an empty list of values")
            for i, v in enumerate(vals):
                sub = f"{path}.{key}" + (f"[{i}]" if isinstance(values, list) else "")
                try:
                    Objective.of(name, **{key: float(v)})
                except ValidationError as exc:
                    reason = str(exc.errors(include_url=False)[0]["msg"]).removeprefix("Value error, ")
                    raise InputError(where, sub, field_named(reason, Objective.model_fields)[1]) from None
                if float(v) == 0.0 and key != "lambda_sig":
                    raise InputError(where, sub, "0 removes the head: use the variant without it instead")
            if len(set(map(float, vals))) != len(vals):
                raise InputError(where, f"{path}.{key}", "lists a value twice")
    if not sweep.variants:
        if not ((sweep.evaluate is not None and sweep.evaluate.references) or sweep.diagnostics.calibration):
            raise InputError(where, "variants", "no variant: a sweep that trains nothing measures only its "
                                                "references (evaluate.references) and its calibration "
                                                "(diagnostics.calibration), and this one has neither")
        return
    if sweep.baseline not in sweep.variants:
        raise InputError(where, "baseline", f"{sweep.baseline!r} is not one of the sweep's variants")
    if len(objectives(sweep.baseline, sweep.variants[sweep.baseline])) != 1:
        raise InputError(where, "baseline", "the baseline variant must have a single parameter setting")


def _arms(sweep: Sweep) -> list[Objective]:
    """The objective of every arm of the sweep."""
    return [o for v, grid in sweep.variants.items() for o in objectives(v, grid)]


def _check_solvers(sweep: Sweep, where: str) -> None:
    """Every arm is planned by some solver of the grid, and every solver plans something."""
    if sweep.evaluate is None:
        return
    solvers, arms = sweep.solvers, _arms(sweep)
    for arm in arms:
        why = [unfit(s, arm) for s in solvers]
        if all(why):
            raise InputError(where, "evaluate.solver", f"no solver plans variant {arm.variant}: {why[0]}")
    oracle = "oracle" in sweep.evaluate.references
    for i, s in enumerate(solvers):
        if arms and all(unfit(s, arm) for arm in arms) and (not oracle or unfit(s, None)):
            path = f"evaluate.solver[{i}]" if isinstance(sweep.evaluate.solver, list) else "evaluate.solver"
            raise InputError(where, path, f"plans nothing in this sweep: {unfit(s, arms[0])}")


def _check_diagnostics(sweep: Sweep, where: str) -> None:
    """The resolved diagnostics of every arm validate, and a file's own solver plans every arm."""
    d = sweep.diagnostics
    own = "solver" in d.model_fields_set
    for arm in _arms(sweep):
        if own and unfit(d.solver, arm):
            raise InputError(where, "diagnostics.solver", f"cannot plan variant {arm.variant}: {unfit(d.solver, arm)}")
        try:
            sweep.diagnose_configs(arm)
        except ValidationError as exc:
            raise input_error(where, exc, prefix="diagnostics") from None


def _check_units(sweep: Sweep, where: str) -> None:
    """Every evaluation episode and diagnostic pair comes from its own held-out trajectory (across
    evaluation seeds too), so the held-out split must hold enough of them. This counts held-out
    episodes, an upper bound; the jobs check again on the collected data (episodes too short for a
    goal 24 rows ahead do not count)."""
    from dalewm.data.dataset import split_episodes
    from dalewm.data.episodes import trajectories_needed
    from dalewm.diagnostics.runner import pair_sets

    d = sweep.dataset
    needs = []
    if sweep.evaluate is not None:
        n, seed = sweep.evaluate.episodes, max(sweep.evaluate.seeds)
        needs.append(("evaluate.episodes", trajectories_needed(n, seed),
                      f"{n} episodes for each of the evaluation seeds up to {seed}"))
    cfg = sweep.diagnostics_config()
    for purpose, field_name, n in pair_sets(sweep.diagnostics.run, cfg):
        needs.append((f"diagnostics.{field_name}", trajectories_needed(n, cfg.seed), f"{n} {purpose} pairs"))
    for task in sweep.task_list:
        episodes = dataset_value(d.episodes, task)
        held_out = len(split_episodes(episodes, seed=d.split_seed).val)
        for field_name, needed, what in needs:
            if needed > held_out:
                raise InputError(where, field_name, f"{what} need {needed} held-out trajectories (one per unit), but "
                                                    f"{episodes} {task} episodes hold out {held_out}: raise "
                                                    f"dataset.episodes to at least "
                                                    f"{-(-needed * episodes // max(held_out, 1))}")


class _DuplicateKeyError(yaml.constructor.ConstructorError):
    """A key given twice in one mapping of a YAML file."""

    def __init__(self, key, at: tuple[int, int], first: tuple[int, int], mark):
        super().__init__(None, None, f"duplicate key {key!r} (first at {_place(first, at)})", mark)
        self.key, self.at, self.first = key, at, first

    @property
    def where(self) -> str:
        """``line 12`` or, for two keys on one line (a flow mapping), ``line 12, column 30``."""
        return _place(self.at, self.first)

    @property
    def first_where(self) -> str:
        return _place(self.first, self.at)


def _place(mark: tuple[int, int], other: tuple[int, int]) -> str:
    """``line L`` of a (line, column) mark, with its column when ``other`` is on the same line."""
    return f"line {mark[0]}" + (f", column {mark[1]}" if mark[0] == other[0] else "")


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing duplicate keys: PyYAML keeps the last value silently, so a
    repeated ``beta:`` would quietly drop the grid written first."""

    def construct_mapping(self, node, deep=False):
        first: dict = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":  # ``<<: *base`` keys may be overridden
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                seen = first.get(key)
            except TypeError:  # an unhashable key: the base constructor says so
                continue
            mark = (key_node.start_mark.line + 1, key_node.start_mark.column + 1)
            if seen is not None:
                raise _DuplicateKeyError(key, mark, seen, key_node.start_mark)
            first[key] = mark
        return super().construct_mapping(node, deep=deep)


def load_sweep(path: str | Path, preset_override: str | None = None) -> Sweep:
    """Read and validate a sweep file; any problem is one InputError naming the file and field."""
    where = str(path)
    p = Path(path)
    if not p.is_file():
        raise InputError(where, "", "no such sweep file")
    try:
        data = yaml.load(p.read_text(), Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
    except _DuplicateKeyError as exc:
        raise InputError(where, str(exc.key), f"duplicate key at {exc.where} (first at {exc.first_where}); "
                                              "give each key once") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise InputError(where, "", f"malformed YAML{at}: {getattr(exc, 'problem', None) or exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(where, "", f"cannot read ({exc.__class__.__name__})") from None
    return parse_sweep(data, where, preset_override)


def dataset_value(value, task: str):
    return value.get(task) if isinstance(value, dict) else value


def objectives(variant: str, grid: dict | None) -> list[Objective]:
    """The grid's points (lists are crossed, in file order) as the objectives they train: the variant's
    defaults with each point's weights."""
    grid = grid or {}
    lists = [grid[k] if isinstance(grid[k], list) else [grid[k]] for k in grid]
    return [Objective.of(variant, **dict(zip(grid, point))) for point in itertools.product(*lists)]
