"""Sweep files: the typed YAML schema, its validation, expansion into a job graph, and job identity.

A sweep file names a task (or tasks), a model preset, how to collect each task's dataset, the variants
with their parameter grids, training seeds and epochs, which checkpoints to evaluate, the online
evaluation and the diagnostics with their sizes, resources and the baseline variant. ``load_sweep``
turns the file into a ``Sweep`` (or one InputError naming file, field and reason) and ``expand`` turns
a sweep into jobs: collect -> train -> (evaluate, diagnose) per chosen checkpoint -> aggregate, plus one
evaluate job per (dataset, reference) for the references of ``evaluate.references`` (the oracle and the
model-free floors of ``dalewm.planning.references``), which need no training.

A job's id is the hash of its resolved configuration (every field that changes its numbers, the ids
of the jobs it consumes and the store format), never of resources or the sweep's name, so a re-run
finds its finished jobs and a changed configuration gets new ids instead of mixing results.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import re
import types
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints

import yaml

from dalewm.diagnostics.config import DIAGNOSTICS, DiagnosticsConfig
from dalewm.errors import InputError
from dalewm.model.config import PRESETS, VARIANTS, resolve_weights
from dalewm.planning.cem import CEMConfig
from dalewm.planning.references import REFERENCES, ROLES

STORE_FORMAT = "dalewm-results/1"   # part of every job id: a new store format never reuses old results

# SPEC section 5 (dalewm.model.config.VARIANTS): every weight is passed explicitly to training, so a
# job's id states the objective it trains with. Only these three can be swept.
WEIGHT_NAMES = ("lambda_sig", "alpha", "beta", "reward", "value")
SWEEPABLE = ("alpha", "beta", "lambda_sig")
VARIANT_WEIGHTS: dict[str, dict[str, float]] = {name: w.to_dict() for name, w in VARIANTS.items()}

# SPEC section 4: who collects each task's data.
DEFAULT_POLICY = {"pusht": "expert", "tworoom": "expert", "reacher": "random", "cube": "expert"}

DIAGNOSTIC_NAMES = DIAGNOSTICS
# diagnostics settings that default to the online planner's (evaluate.cem) when the file leaves them out
CEM_SHARED = {"samples": "samples", "iterations": "iterations", "elites": "elites", "var_scale": "var_scale",
              "horizon": "horizon"}

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def doc(text: str, default: Any = dataclasses.MISSING, factory: Any = dataclasses.MISSING):
    """A dataclass field with its documentation (shown by ``describe_schema``)."""
    if factory is not dataclasses.MISSING:
        return field(default_factory=factory, metadata={"doc": text})
    if default is dataclasses.MISSING:
        return field(metadata={"doc": text})
    return field(default=default, metadata={"doc": text})


# ---------------------------------------------------------------------------------------------------
# Schema
# ---------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class DatasetSpec:
    """How each task's dataset is collected (SPEC section 4). Scalars or {task: value} mappings."""

    episodes: Union[int, dict[str, int]] = doc("episodes to collect (per task with a mapping)")
    policy: Union[str, dict[str, str], None] = doc(
        "collecting policy; default per task: pusht/cube expert, tworoom (noisy) expert, reacher random", None)
    resolution: Union[int, None] = doc("frame size in pixels; default: the model preset's resolution", None)
    seed: int = doc("dataset seed (every episode's seed derives from it)", 0)
    max_steps: Union[int, dict[str, int], None] = doc("episode step limit; default: the policy's", None)
    split_seed: int = doc("seed of the train/validation split (training and evaluation share it)", 0)


@dataclass(frozen=True)
class TrainSpec:
    """Training jobs: one per variant x parameter setting x training seed."""

    seeds: list[int] = doc("training seeds (randomness is matched across variants per seed)", factory=lambda: [0])
    epochs: int = doc("training epochs (one checkpoint per epoch)", 1)
    checkpoints: Union[str, list[int]] = doc("epochs to evaluate: 'last', 'all' or a list of epochs", "last")
    lr: Union[float, None] = doc("learning rate; default: the preset's", None)
    batch_size: Union[int, None] = doc("batch size; default: the preset's", None)
    max_steps_per_epoch: Union[int, None] = doc("cap on optimizer steps per epoch; default: a full epoch", None)
    max_val_steps: Union[int, None] = doc("cap on validation batches per epoch; default: the whole split", None)
    schedule_epochs: Union[int, None] = doc("length of the warm-up + cosine schedule in epochs (e.g. 100 while "
                                            "training 10, as the paper's learning curves); default: epochs", None)
    bn_recalibration_batches: int = doc("training batches over which BatchNorm statistics are recomputed before "
                                        "each checkpoint (0: keep training's running averages)", 32)


@dataclass(frozen=True)
class EvaluateSpec:
    """Online closed-loop MPC evaluation (SPEC section 7)."""

    episodes: int = doc("episodes per evaluation seed", 50)
    seeds: list[int] = doc("evaluation seeds", factory=lambda: [0, 1, 2])
    budget: int = doc("raw environment steps per episode", 50)
    cem: CEMConfig = doc("the planner: dalewm.planning.cem.CEMConfig fields (samples, iterations, elites, "
                         "var_scale, horizon, receding_horizon, keep_mean)", factory=CEMConfig)
    references: list[str] = doc(
        "references evaluated once per dataset on the same episodes, of: "
        + ", ".join(f"{r} ({ROLES[r]})" for r in REFERENCES) + "; [] turns them off", factory=lambda: list(REFERENCES))


@dataclass(frozen=True)
class DiagnosticsSpec:
    """Which diagnostics run on every evaluated checkpoint, and their sizes.

    Besides ``run``, every field of ``dalewm.diagnostics.config.DiagnosticsConfig`` may be given
    (plan_real_pairs, candidates, cem_pairs, stage_candidates, probe_max_transitions, ...); the CEM
    settings (samples, iterations, elites, var_scale, horizon) default to ``evaluate.cem``.
    """

    run: list[str] = doc(f"diagnostics to run, of: {', '.join(DIAGNOSTICS)}", factory=list)
    settings: dict[str, Any] = doc("DiagnosticsConfig fields given in the file (validated)", factory=dict)

    def config(self, cem: "CEMConfig | None") -> DiagnosticsConfig:
        """The resolved DiagnosticsConfig: the file's settings over the online CEM's over the defaults."""
        values = {}
        if cem is not None:
            values.update({k: getattr(cem, v) for k, v in CEM_SHARED.items()})
        values.update(self.settings)
        return DiagnosticsConfig(**values)


@dataclass(frozen=True)
class ResourcesSpec:
    """What jobs ask Ray for. Never part of a job's identity: results do not depend on it."""

    sim_workers: int = doc("CPU simulation workers per evaluation / diagnosis / collection", 2)
    train_cpus: int = doc("CPUs per training job", 1)
    gpus_per_train: float = doc("GPUs per training job (ignored where the cluster has none)", 1.0)
    model_server_gpus: float = doc("GPUs for the model server of an evaluation (ignored without GPUs)", 0.5)


@dataclass(frozen=True)
class Sweep:
    """One sweep file."""

    name: str = doc("sweep name (letters, digits, _ . -): rows of the result store carry it")
    variants: dict[str, Union[dict[str, Any], None]] = doc(
        "variant -> parameter grid, e.g. {dalewm: {beta: [0.03, 0.1, 0.3]}}; lists are crossed")
    dataset: DatasetSpec = doc("dataset collection per task")
    task: Union[str, None] = doc("the task (pusht, tworoom, reacher, cube)", None)
    tasks: Union[list[str], None] = doc("several tasks (cross-environment sweeps); instead of task", None)
    preset: str = doc("model preset: paper, small or tiny", "paper")
    baseline: str = doc("variant the paired statistics compare against", "lewm")
    description: str = doc("free text", "")
    train: TrainSpec = doc("training", factory=TrainSpec)
    evaluate: Union[EvaluateSpec, None] = doc("online evaluation (null: none)", factory=EvaluateSpec)
    diagnostics: DiagnosticsSpec = doc("offline diagnostics", factory=DiagnosticsSpec)
    resources: ResourcesSpec = doc("Ray resources", factory=ResourcesSpec)

    @property
    def task_list(self) -> list[str]:
        return list(self.tasks) if self.tasks else [self.task]


# ---------------------------------------------------------------------------------------------------
# Loading and validation
# ---------------------------------------------------------------------------------------------------

def _type_name(tp) -> str:
    origin = get_origin(tp)
    if origin is Union or origin is types.UnionType:
        return " or ".join(_type_name(a) for a in get_args(tp))
    if origin is list:
        return f"a list of {_type_name(get_args(tp)[0])}"
    if origin is dict:
        return f"a mapping to {_type_name(get_args(tp)[1])}"
    if tp is type(None):
        return "null"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return {int: "an integer", float: "a number", str: "a string", bool: "true/false"}.get(tp, str(tp))


class _Mismatch(Exception):
    pass


def _convert(value, tp, where: str, path: str):
    """``value`` as type ``tp``; raises _Mismatch (try the next alternative) or InputError."""
    origin = get_origin(tp)
    if origin is Union or origin is types.UnionType:
        args = get_args(tp)
        if value is None:
            if type(None) in args:
                return None
            raise _Mismatch
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, where, path)
            except _Mismatch:
                continue
        raise InputError(where, path, f"must be {_type_name(tp)}, got {value!r}")
    if tp is type(None):
        if value is None:
            return None
        raise _Mismatch
    if dataclasses.is_dataclass(tp):
        if value is None:
            value = {}
        if not isinstance(value, dict):
            raise _Mismatch
        return _build(tp, value, where, path)
    if origin is list:
        if not isinstance(value, list):
            raise _Mismatch
        (item,) = get_args(tp)
        return [_strict(v, item, where, f"{path}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict):
            raise _Mismatch
        _, item = get_args(tp)
        return {str(k): _strict(v, item, where, f"{path}.{k}") for k, v in value.items()}
    if tp is Any:
        return value
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise _Mismatch
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _Mismatch
        if value < 0:
            raise InputError(where, path, f"must not be negative, got {value}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _Mismatch
        if value != value or value in (float("inf"), float("-inf")):
            raise InputError(where, path, f"must be a finite number, got {value}")
        if value < 0:
            raise InputError(where, path, f"must not be negative, got {value}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise _Mismatch
        return value
    raise TypeError(f"unsupported schema type {tp!r} at {path}")


def _strict(value, tp, where: str, path: str):
    try:
        return _convert(value, tp, where, path)
    except _Mismatch:
        raise InputError(where, path, f"must be {_type_name(tp)}, got {value!r}") from None


def _build(cls, data: dict, where: str, prefix: str):
    hints = get_type_hints(cls)
    known = {f.name: f for f in fields(cls)}
    for key in data:
        if key not in known:
            raise InputError(where, _join(prefix, str(key)), f"unknown key; known: {', '.join(known)}")
    kwargs = {}
    for name, f in known.items():
        path = _join(prefix, name)
        if name in data:
            kwargs[name] = _strict(data[name], hints[name], where, path)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise InputError(where, path, "required key is missing")
    try:
        return cls(**kwargs)
    except ValueError as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(where, prefix, str(exc)) from None


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _implemented_tasks() -> dict[str, str | None]:
    """task name -> None if it can be built here, else why not."""
    from dalewm.envs import TASK_NAMES, task_class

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


def _diagnostics_section(data: dict, where: str) -> dict:
    """The flat YAML ``diagnostics`` mapping as {run, settings}, settings checked against DiagnosticsConfig."""
    section = data.get("diagnostics")
    if section is None:
        return data
    if not isinstance(section, dict):
        raise InputError(where, "diagnostics", f"must be a mapping, got {section!r}")
    rest = {k: v for k, v in section.items() if k != "run"}
    _build(DiagnosticsConfig, rest, where, "diagnostics")  # unknown keys, types and ranges
    return {**data, "diagnostics": {"run": section.get("run", []), "settings": rest}}


def parse_sweep(data: Any, where: str, preset_override: str | None = None) -> Sweep:
    """Validate a parsed YAML document; ``preset_override`` (``--preset``) replaces the preset and the
    sizes it implies (the dataset resolution)."""
    if not isinstance(data, dict):
        raise InputError(where, "", "a sweep file must be a YAML mapping")
    sweep: Sweep = _build(Sweep, _diagnostics_section(data, where), where, "")
    if not _NAME.match(sweep.name):
        raise InputError(where, "name", f"{sweep.name!r}: use letters, digits, '_', '.', '-' (at most 64)")
    if (sweep.task is None) == (sweep.tasks is None):
        raise InputError(where, "task", "give exactly one of 'task' and 'tasks'")
    tasks = sweep.task_list
    if not tasks:
        raise InputError(where, "tasks", "must name at least one task")
    if len(set(tasks)) != len(tasks):
        raise InputError(where, "tasks", "names a task twice")
    status = _implemented_tasks()
    for t in tasks:
        key = "task" if sweep.task is not None else "tasks"
        if t not in status:
            raise InputError(where, key, f"unknown task {t!r}; known: {', '.join(status)}")
        if status[t] is not None:
            raise InputError(where, key, f"task {t!r} {status[t]}")
    if preset_override is not None:
        sweep = dataclasses.replace(sweep, preset=preset_override,
                                    dataset=dataclasses.replace(sweep.dataset, resolution=None))
    _check_preset(sweep, where, "--preset" if preset_override is not None else "preset")
    _check_dataset(sweep, where)
    _check_variants(sweep, where)
    _check_train(sweep, where)
    _check_evaluate(sweep, where)
    _check_diagnostics(sweep, where)
    _check_units(sweep, where)
    if sweep.resources.sim_workers < 1:
        raise InputError(where, "resources.sim_workers", "must be at least 1")
    if sweep.resources.train_cpus < 1:
        raise InputError(where, "resources.train_cpus", "must be at least 1")
    return sweep


def _check_preset(sweep: Sweep, where: str, key: str) -> None:
    names = preset_names()
    if sweep.preset not in names:
        raise InputError(where if key == "preset" else "--preset", key,
                         f"unknown preset {sweep.preset!r}; known: {', '.join(names)}")


def _per_task(value, tasks: list[str], where: str, path: str) -> None:
    if isinstance(value, dict):
        for t in value:
            if t not in tasks:
                raise InputError(where, f"{path}.{t}", f"not a task of this sweep ({', '.join(tasks)})")
        missing = [t for t in tasks if t not in value]
        if missing and path != "dataset.max_steps" and path != "dataset.policy":
            raise InputError(where, path, f"no value for task(s) {', '.join(missing)}")


def _check_dataset(sweep: Sweep, where: str) -> None:
    d, tasks = sweep.dataset, sweep.task_list
    for name in ("episodes", "policy", "max_steps"):
        _per_task(getattr(d, name), tasks, where, f"dataset.{name}")
    for t in tasks:
        if dataset_value(d.episodes, t) < 2:
            raise InputError(where, "dataset.episodes", "must be at least 2 (a train/validation split needs two)")
        ms = dataset_value(d.max_steps, t)
        if ms is not None and ms < 1:
            raise InputError(where, "dataset.max_steps", "must be at least 1")
        policy = dataset_value(d.policy, t) or DEFAULT_POLICY[t]
        try:
            from dalewm.data.experts import make_policy

            make_policy(t, policy, 0)
        except ImportError as exc:
            raise InputError(where, "dataset.policy", f"no policy registry in this checkout ({exc})") from None
        except ValueError as exc:
            raise InputError(where, "dataset.policy", str(exc)) from exc
    if d.resolution is not None and d.resolution != preset_resolution(sweep.preset):
        raise InputError(where, "dataset.resolution", f"{d.resolution} px, but preset {sweep.preset} trains on "
                                                      f"{preset_resolution(sweep.preset)} px (leave it out)")


def _check_variants(sweep: Sweep, where: str) -> None:
    if not sweep.variants:
        raise InputError(where, "variants", "must name at least one variant")
    for name, grid in sweep.variants.items():
        path = f"variants.{name}"
        if name not in VARIANT_WEIGHTS:
            raise InputError(where, path, f"unknown variant; known: {', '.join(VARIANT_WEIGHTS)}")
        if grid is None:
            continue
        if not isinstance(grid, dict):
            raise InputError(where, path, "must be a mapping of parameter -> value or list of values")
        for key, values in grid.items():
            if key not in SWEEPABLE:
                raise InputError(where, f"{path}.{key}", f"unknown parameter; known: {', '.join(SWEEPABLE)}")
            vals = values if isinstance(values, list) else [values]
            if not vals:
                raise InputError(where, f"{path}.{key}", "an empty list of values")
            for i, v in enumerate(vals):
                sub = f"{path}.{key}" + (f"[{i}]" if isinstance(values, list) else "")
                _strict(v, float, where, sub)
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


def _check_train(sweep: Sweep, where: str) -> None:
    t = sweep.train
    if not t.seeds:
        raise InputError(where, "train.seeds", "must list at least one seed")
    if len(set(t.seeds)) != len(t.seeds):
        raise InputError(where, "train.seeds", "lists a seed twice")
    if t.epochs < 1:
        raise InputError(where, "train.epochs", "must be at least 1")
    if isinstance(t.checkpoints, str):
        if t.checkpoints not in ("last", "all"):
            raise InputError(where, "train.checkpoints", "must be 'last', 'all' or a list of epochs")
    else:
        if not t.checkpoints:
            raise InputError(where, "train.checkpoints", "must list at least one epoch")
        for e in t.checkpoints:
            if not 1 <= e <= t.epochs:
                raise InputError(where, "train.checkpoints", f"epoch {e} outside 1..{t.epochs}")
    for name in ("batch_size", "max_steps_per_epoch"):
        if getattr(t, name) is not None and getattr(t, name) < 1:
            raise InputError(where, f"train.{name}", "must be at least 1")
    if t.lr is not None and t.lr <= 0:
        raise InputError(where, "train.lr", "must be positive")
    if t.schedule_epochs is not None and t.schedule_epochs < t.epochs:
        raise InputError(where, "train.schedule_epochs", f"must be at least epochs ({t.epochs})")


def _check_evaluate(sweep: Sweep, where: str) -> None:
    e = sweep.evaluate
    if e is None:
        return
    for name in ("episodes", "budget"):
        if getattr(e, name) < 1:
            raise InputError(where, f"evaluate.{name}", "must be at least 1")
    if not e.seeds or len(set(e.seeds)) != len(e.seeds):
        raise InputError(where, "evaluate.seeds", "must list distinct seeds")
    for i, name in enumerate(e.references):
        if name not in REFERENCES:
            raise InputError(where, f"evaluate.references[{i}]",
                             f"unknown reference {name!r}; known: {', '.join(REFERENCES)}")
    if len(set(e.references)) != len(e.references):
        raise InputError(where, "evaluate.references", "names a reference twice")


def _check_diagnostics(sweep: Sweep, where: str) -> None:
    d = sweep.diagnostics
    for i, name in enumerate(d.run):
        if name not in DIAGNOSTICS:
            raise InputError(where, f"diagnostics.run[{i}]", f"unknown diagnostic {name!r}; known: {', '.join(DIAGNOSTICS)}")
    if len(set(d.run)) != len(d.run):
        raise InputError(where, "diagnostics.run", "names a diagnostic twice")
    try:
        d.config(sweep.evaluate.cem if sweep.evaluate is not None else None)
    except ValueError as exc:
        raise InputError(where, "diagnostics", str(exc)) from None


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
    cfg = sweep.diagnostics.config(sweep.evaluate.cem if sweep.evaluate is not None else None)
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


def load_sweep(path: str | Path, preset_override: str | None = None) -> Sweep:
    """Read and validate a sweep file; any problem is one InputError naming the file and field."""
    where = str(path)
    p = Path(path)
    if not p.is_file():
        raise InputError(where, "", "no such sweep file")
    try:
        data = yaml.safe_load(p.read_text())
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


# ---------------------------------------------------------------------------------------------------
# Expansion and identity
# ---------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Job:
    """A node of the job graph: its kind, resolved configuration, id and the ids it consumes."""

    kind: str                    # collect | train | evaluate | diagnose | aggregate
    config: dict                 # resolved configuration (JSON-able); what the id hashes
    deps: tuple[str, ...]        # upstream job ids
    id: str
    label: str                   # short human description for tables and the status view

    def to_dict(self) -> dict:
        return {"kind": self.kind, "config": self.config, "deps": list(self.deps), "id": self.id,
                "label": self.label}


def canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def job_id(kind: str, config: dict, deps: tuple[str, ...]) -> str:
    """``<kind>-<16 hex>``: sha256 of the store format, the kind, the resolved config and upstream ids."""
    payload = canonical_json({"format": STORE_FORMAT, "kind": kind, "config": config, "deps": sorted(deps)})
    return f"{kind}-{hashlib.sha256(payload.encode()).hexdigest()[:16]}"


def _make(kind: str, config: dict, deps: tuple[str, ...], label: str) -> Job:
    return Job(kind, config, deps, job_id(kind, config, deps), label)


def checkpoint_epochs(train: TrainSpec) -> list[int]:
    if train.checkpoints == "last":
        return [train.epochs]
    if train.checkpoints == "all":
        return list(range(1, train.epochs + 1))
    return sorted(set(train.checkpoints))


def arm_label(variant: str, weights: dict) -> str:
    """``variant`` or ``variant(beta=0.03)``: the weights that differ from the variant's defaults."""
    base = VARIANT_WEIGHTS[variant]
    diff = [f"{k}={weights[k]:g}" for k in WEIGHT_NAMES
            if weights.get(k) is not None and float(weights[k]) != float(base[k])]
    return f"{variant}({','.join(diff)})" if diff else variant


@dataclass(frozen=True)
class JobGraph:
    """The jobs of one sweep in dependency order (every job after the jobs it consumes)."""

    sweep: Sweep
    jobs: tuple[Job, ...]
    resolutions: dict[str, int]

    def by_id(self) -> dict[str, Job]:
        return {j.id: j for j in self.jobs}

    def of_kind(self, kind: str) -> list[Job]:
        return [j for j in self.jobs if j.kind == kind]


def expand(sweep: Sweep) -> JobGraph:
    """collect (per task) -> train (variant x setting x seed) -> evaluate / diagnose (per checkpoint)
    -> aggregate (the sweep's paired statistics and report); and per task one evaluate job per
    reference, on the collected dataset alone (its id does not depend on the variants or seeds)."""
    from dalewm.data.experts import episode_limit

    jobs: list[Job] = []
    resolution = sweep.dataset.resolution or preset_resolution(sweep.preset)
    epochs = checkpoint_epochs(sweep.train)
    results: list[str] = []
    resolutions = {}
    for task in sweep.task_list:
        d = sweep.dataset
        resolutions[task] = resolution
        collect = _make("collect", {
            "task": task, "policy": dataset_value(d.policy, task) or DEFAULT_POLICY[task],
            "episodes": int(dataset_value(d.episodes, task)), "resolution": int(resolution), "seed": d.seed,
            "max_steps": int(dataset_value(d.max_steps, task) or episode_limit(task)),
        }, (), f"{task} data")
        jobs.append(collect)
        for variant, grid in sweep.variants.items():
            for weights in variant_settings(variant, grid):
                for seed in sweep.train.seeds:
                    t = sweep.train
                    train = _make("train", {
                        "task": task, "dataset": collect.id, "variant": variant, **weights,
                        "preset": sweep.preset, "epochs": t.epochs, "seed": seed, "lr": t.lr,
                        "batch_size": t.batch_size, "max_steps_per_epoch": t.max_steps_per_epoch,
                        "max_val_steps": t.max_val_steps, "schedule_epochs": t.schedule_epochs,
                        "bn_recalibration_batches": t.bn_recalibration_batches,
                        "split_seed": d.split_seed,
                    }, (collect.id,), f"{task} {arm_label(variant, weights)} s{seed}")
                    jobs.append(train)
                    for epoch in epochs:
                        common = {"task": task, "train": train.id, "dataset": collect.id, "epoch": epoch,
                                  "split_seed": d.split_seed}
                        if sweep.evaluate is not None:
                            ev = sweep.evaluate
                            job = _make("evaluate", {**common, "episodes": ev.episodes, "seeds": list(ev.seeds),
                                                     "budget": ev.budget, "cem": dataclasses.asdict(ev.cem)},
                                        (train.id,), f"{train.label} e{epoch} evaluate")
                            jobs.append(job)
                            results.append(job.id)
                        if sweep.diagnostics.run:
                            cfg = sweep.diagnostics.config(sweep.evaluate.cem if sweep.evaluate else None)
                            job = _make("diagnose", {**common, "run": [n for n in DIAGNOSTICS
                                                                         if n in sweep.diagnostics.run],
                                                     "diagnostics": cfg.to_dict()},
                                        (train.id,), f"{train.label} e{epoch} diagnose")
                            jobs.append(job)
                            results.append(job.id)
        for job in reference_jobs(sweep, task, collect):
            jobs.append(job)
            results.append(job.id)
    trains = [j.id for j in jobs if j.kind == "train"]
    jobs.append(_make("aggregate", {"sweep": sweep.name, "baseline": sweep.baseline},
                      tuple(trains + results), f"{sweep.name} aggregate"))
    return JobGraph(sweep, tuple(jobs), resolutions)


def reference_jobs(sweep: Sweep, task: str, collect: Job) -> list[Job]:
    """The evaluate jobs of the sweep's references on ``collect``'s dataset: the variants' episodes
    (same episodes per seed, seeds and budget); only the oracle plans, so only its job names the CEM."""
    ev = sweep.evaluate
    if ev is None:
        return []
    out = []
    for name in ev.references:
        config = {"task": task, "dataset": collect.id, "reference": name, "episodes": ev.episodes,
                  "seeds": list(ev.seeds), "budget": ev.budget, "split_seed": sweep.dataset.split_seed}
        if name == "oracle":
            config["cem"] = dataclasses.asdict(ev.cem)
        out.append(_make("evaluate", config, (collect.id,), f"{task} {name} (reference) evaluate"))
    return out


def is_reference_job(job: Job | dict) -> bool:
    """Whether an evaluate job evaluates a reference (no training job behind it)."""
    config = job.config if isinstance(job, Job) else job.get("config", {})
    return "reference" in config


def sweep_id(graph: JobGraph) -> str:
    """Identity of a sweep's definition: its name and the set of its jobs."""
    payload = canonical_json({"name": graph.sweep.name, "jobs": sorted(j.id for j in graph.jobs)})
    return hashlib.sha256(payload.encode()).hexdigest()[:12]


def describe_schema(cls=Sweep, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """(key, type, default, doc) rows of the schema, for the documentation."""
    rows = []
    hints = get_type_hints(cls)
    for f in fields(cls):
        key = _join(prefix, f.name)
        tp = hints[f.name]
        if f.default is not dataclasses.MISSING:
            default = repr(f.default)
        elif f.default_factory is not dataclasses.MISSING:
            value = f.default_factory()
            default = "see below" if dataclasses.is_dataclass(value) else repr(value)
        else:
            default = "required"
        rows.append((key, _type_name(tp), default, f.metadata.get("doc", "")))
        inner = [a for a in (get_args(tp) or (tp,)) if dataclasses.is_dataclass(a)]
        for sub in inner:
            rows.extend(describe_schema(sub, key))
    return rows
