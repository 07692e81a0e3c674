"""Sweep files: reading one and checking it whole (one InputError naming file, field and reason).

Each section of the schema (``orchestrator.sweep_schema``) validates its own fields; ``parse_sweep``
adds what needs the whole file: per-task values against the tasks, variants and their grids, which
solver plans which arm, that the held-out split holds every evaluation episode and diagnostic pair, and
that every job configuration the file implies can be built (with the job graph's own builders, so the
file is refused here, before anything runs, rather than when its jobs are made).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from dalewm.envs import TASK_NAMES
from dalewm.errors import InputError, field_named, input_error
from dalewm.model.config import PRESETS
from dalewm.model.objective import Objective
from dalewm.training.config import TrainConfig
from orchestrator.job_graph import baseline_diagnostics, diagnose_configs, train_settings
from orchestrator.sweep_schema import DEFAULT_POLICY, Sweep, dataset_value, objectives, preset_resolution, unfit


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
        TrainConfig(**train_settings(sweep).model_dump(), preset=sweep.preset, dataset="", out="")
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
            diagnose_configs(sweep, arm)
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
    cfg = baseline_diagnostics(sweep)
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
