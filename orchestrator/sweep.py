"""Sweep files: the typed schema, loading and validation (one InputError naming file, field and reason).

A sweep file names a task (or tasks), a model preset, how to collect each task's dataset, the variants
with their parameter grids, training, the online evaluation, the diagnostics and the resources. Its
sections are dalewm's own configurations: ``train`` is ``dalewm.training.config.TrainSettings`` (plus
the training seeds and the checkpoints to evaluate), ``evaluate`` is
``dalewm.planning.evaluation.EvaluationConfig`` with its ``CEMConfig`` (plus the references) and
``diagnostics`` is ``dalewm.diagnostics.config.DiagnosticsConfig`` (plus the diagnostics to run), so a
new field of those configs is a sweep key without an edit here. ``sweep_json_schema()`` is the JSON
Schema of the file (``orchestrator sweep --schema``). ``orchestrator.job_graph.expand`` turns a sweep
into jobs.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import Field, NonNegativeInt, PositiveFloat, PositiveInt, ValidationError, model_validator

from dalewm.config import Config
from dalewm.diagnostics.config import DIAGNOSTICS, DiagnosticsConfig
from dalewm.envs import TASK_NAMES
from dalewm.errors import InputError, input_error
from dalewm.model.config import PRESETS, VARIANTS, resolve_weights
from dalewm.planning.cem import CEMConfig
from dalewm.planning.solvers import needs_gradient
from dalewm.planning.evaluation import EvaluationConfig
from dalewm.planning.references import REFERENCES, ROLES
from dalewm.training.config import TrainSettings

# SPEC section 5 (dalewm.model.config.VARIANTS): every weight is passed explicitly to training, so a
# job's id states the objective it trains with. Only these three can be swept.
WEIGHT_NAMES = ("lambda_sig", "alpha", "beta", "reward", "value")
SWEEPABLE = ("alpha", "beta", "lambda_sig")
VARIANT_WEIGHTS: dict[str, dict[str, float]] = {name: w.to_dict() for name, w in VARIANTS.items()}

# SPEC section 4: who collects each task's data.
DEFAULT_POLICY = {"pusht": "expert", "tworoom": "expert", "reacher": "random", "cube": "expert"}

# diagnostics settings that default to the online CEM's (evaluate.solver, kind cem) when the file leaves them out
CEM_SHARED = ("samples", "iterations", "elites", "var_scale", "horizon")

NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"

Task = Literal[TASK_NAMES]
Grid = dict[Literal[SWEEPABLE], float | list[float]]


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
    """Online closed-loop MPC evaluation (SPEC section 7): EvaluationConfig, plus the references."""

    references: list[Literal[REFERENCES]] = Field(
        default_factory=lambda: list(REFERENCES),
        description="references evaluated once per dataset on the same episodes, of: "
                    + ", ".join(f"{r} ({ROLES[r]})" for r in REFERENCES) + "; [] turns them off")

    @model_validator(mode="after")
    def _check_references(self):
        if len(set(self.references)) != len(self.references):
            raise ValueError("references: names a reference twice")
        if needs_gradient(self.solver) and "oracle" in self.references:
            raise ValueError(f"solver: the {self.solver.kind} solver needs a differentiable model, and the oracle "
                             f"reference plans on the simulator (leave oracle out of references, or plan with "
                             f"cem, icem or mppi)")
        return self

    def evaluation(self) -> EvaluationConfig:
        return EvaluationConfig(**{k: getattr(self, k) for k in EvaluationConfig.model_fields})


class DiagnosticsSection(DiagnosticsConfig):
    """Which diagnostics run on every evaluated checkpoint (``run``), and their DiagnosticsConfig sizes;
    the CEM settings (samples, iterations, elites, var_scale, horizon) default to the online solver's when
    it is a CEM (``evaluate.solver``)."""

    run: list[Literal[DIAGNOSTICS]] = Field(default_factory=list)
    """diagnostics to run (an empty list: none)"""

    @model_validator(mode="after")
    def _check_run(self):
        if len(set(self.run)) != len(self.run):
            raise ValueError("run: names a diagnostic twice")
        return self

    def config(self, cem: CEMConfig | None) -> DiagnosticsConfig:
        """The resolved DiagnosticsConfig: the file's settings over the online CEM's over the defaults."""
        values = {k: getattr(cem, k) for k in CEM_SHARED} if cem is not None else {}
        values.update({k: getattr(self, k) for k in self.model_fields_set if k != "run"})
        return DiagnosticsConfig(**values)


class ResourcesSection(Config):
    """What jobs ask Ray for. Never part of a job's identity: results do not depend on it."""

    sim_workers: PositiveInt = 2
    """CPU simulation workers per evaluation / diagnosis / collection"""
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


class Sweep(Config):
    """One sweep file."""

    name: str = Field(pattern=NAME_PATTERN)
    """sweep name (letters, digits, _ . -; at most 64): rows of the result store carry it"""
    variants: dict[Literal[tuple(VARIANTS)], Grid | None] = Field(min_length=1)
    """variant -> parameter grid, e.g. {dalewm: {beta: [0.03, 0.1, 0.3]}}; lists are crossed"""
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

    @property
    def task_list(self) -> list[str]:
        return list(self.tasks) if self.tasks else [self.task]

    @property
    def online_cem(self) -> CEMConfig | None:
        """The online planner when it is a CEM (the CEM-stage diagnostics then default to its sizes)."""
        solver = self.evaluate.solver if self.evaluate is not None else None
        return solver if isinstance(solver, CEMConfig) else None

    def diagnostics_config(self) -> DiagnosticsConfig:
        return self.diagnostics.config(self.online_cem)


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
    _check_variants(sweep, where)
    try:
        sweep.diagnostics_config()
    except ValidationError as exc:
        raise input_error(where, exc, prefix="diagnostics") from None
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
                    resolve_weights(name, **{key: float(v)}, where=where)
                except InputError as exc:
                    raise InputError(where, sub, exc.reason) from None
                if float(v) == 0.0 and key != "lambda_sig":
                    raise InputError(where, sub, "0 removes the head: use the variant without it instead")
            if len(set(map(float, vals))) != len(vals):
                raise InputError(where, f"{path}.{key}", "lists a value twice")
    if sweep.baseline not in sweep.variants:
        raise InputError(where, "baseline", f"{sweep.baseline!r} is not one of the sweep's variants")
    if len(variant_settings(sweep.baseline, sweep.variants[sweep.baseline])) != 1:
        raise InputError(where, "baseline", "the baseline variant must have a single parameter setting")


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

    def __init__(self, key, line: int, first_line: int, mark):
        super().__init__(None, None, f"duplicate key {key!r} (first at line {first_line})", mark)
        self.key, self.line, self.first_line = key, line, first_line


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
                line = first.get(key)
            except TypeError:  # an unhashable key: the base constructor says so
                continue
            if line is not None:
                raise _DuplicateKeyError(key, key_node.start_mark.line + 1, line, key_node.start_mark)
            first[key] = key_node.start_mark.line + 1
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
        raise InputError(where, str(exc.key), f"duplicate key at line {exc.line} (first at line {exc.first_line}); "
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


def variant_settings(variant: str, grid: dict | None) -> list[dict[str, float | None]]:
    """The grid's points as complete weight settings (defaults of SPEC 5 filled in), in file order."""
    base = dict(VARIANT_WEIGHTS[variant])
    grid = grid or {}
    keys = list(grid)
    lists = [grid[k] if isinstance(grid[k], list) else [grid[k]] for k in keys]
    out = []
    for combo in itertools.product(*lists):
        point = dict(base)
        point.update({k: float(v) for k, v in zip(keys, combo)})
        out.append(point)
    return out
