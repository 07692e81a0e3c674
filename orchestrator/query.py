"""Rows out of the result store: one per (job, metric[, epoch][, eval seed]), filtered and formatted,
and the per-unit samples that the paired statistics compare.

A row carries the job's configuration (sweep, task, variant, alpha, beta, ..., train_seed, epoch,
solver, eval_seed) and metric, real_cost, value, n. ``solver`` names the planner of an online evaluation
and the CEM-stage solver of cem_stage and elite_geometry (None for every other metric): its kind (cem,
icem, mppi, gradient), with the settings that tell it apart from the sweep's other solvers of that kind
and ``goal_start`` when on (``cem(goal_start)``; ``orchestrator.job_graph.solver_labels``). ``real_cost``
names the real cost a diagnostic was measured against (``paper``, or ``pose`` on PushT: plan_real,
cem_stage and margin; stage ``plan_real.pose``); it is None for metrics without one. Only the newest
definition of each sweep name is read, so results of an older configuration never mix into a sweep's rows.

Real cost and solver are coordinates of a unit, never paired across: ``compare`` pairs variants against
a baseline variant per solver, ``compare_solvers`` solvers against a baseline solver per variant.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections import defaultdict
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, replace

import numpy as np
from pydantic import ValidationError

from dalewm.diagnostics.config import SOLVER_DIAGNOSTICS, DiagnosticsConfig
from dalewm.diagnostics.real_cost import REFERENCE_METRICS, diagnostic_of
from dalewm.errors import InputError
from orchestrator.job_graph import EvaluateJob, JobKind
from orchestrator.read_model import UNIT_COLUMNS, ReadModel, StoredJob, Unit, read
from orchestrator.stats import (ACROSS_SEEDS, MCNEMAR, ONE_SEED_NOTE, PER_UNIT, WILCOXON_MIN_SEEDS, Comparison,
                                PairingError, adjust_family, compare_table, seeds_of, split_key, summarize)
from orchestrator.store import ResultStore

COLUMNS = (*UNIT_COLUMNS, "eval_seed", "metric", "real_cost", "value", "n", "undefined", "stage", "preset", "job")
"""The columns of a row: the unit's configuration (``orchestrator.read_model``: the weight columns are the
training objective's fields, ``reward_weight`` and ``value_weight`` for the reward and value heads), then
the evaluation seed, the metric and its real cost, value, n, undefined count, stage, preset and job id."""


def _stage_solver_dict(diagnostics: dict) -> dict | None:
    """The CEM-stage solver of a stored DiagnosticsConfig, as a mapping; None for one this code cannot
    read (a store written by another version): its rows then carry no solver."""
    try:
        return DiagnosticsConfig.model_validate(_current_form(diagnostics)).solver.to_dict()
    except ValidationError:
        return None


# the sizes a stored DiagnosticsConfig described its CEM-stage CEM with before ``solver`` was its one description
_FLAT_CEM = ("samples", "iterations", "elites", "var_scale", "horizon")


def _current_form(diagnostics: dict) -> dict:
    """A stored DiagnosticsConfig in today's form: an older store's flat CEM sizes (with no ``solver``) are
    that CEM, planning once per pair; its ``solver``, where it had one, was that solver already (the sizes
    then kept their defaults)."""
    flat = {k: diagnostics[k] for k in _FLAT_CEM if k in diagnostics}
    if not flat:
        return diagnostics
    current = {k: v for k, v in diagnostics.items() if k not in _FLAT_CEM}
    current.setdefault("solver", {"kind": "cem", **flat, "receding_horizon": flat.get("horizon", 5)})
    return current


def arm_values(store: ResultStore | ReadModel) -> dict:
    """Arm label -> the arm's training objective (variant and weights), for every trained arm in the store
    (``ReadModel.arms``): what compare and report select and order arms by, so that no label is parsed."""
    return read(store).arms()


def _eval_seeds(job: StoredJob, stage) -> list:
    if stage.attrs.get("eval_seeds"):
        return [int(v) for v in stage.attrs["eval_seeds"]]
    for name in ("eval_seed", "eval_seeds"):
        if name in stage.arrays and stage.arrays[name][0] == ("eval_seed",):
            return [int(v) for v in stage.arrays[name][1]]
    return list(job.config.seeds) if isinstance(job.config, EvaluateJob) else []


def _per_epoch_rows(unit: Unit, job: StoredJob, stage) -> list[dict]:
    rows = []
    epochs = stage.arrays.get("epoch")
    for name, (dims, values) in stage.arrays.items():
        if dims != ("epoch",) or not name.startswith(("loss_", "val_loss_")):
            continue
        for i, v in enumerate(np.asarray(values, dtype=np.float64)):
            e = int(epochs[1][i]) if epochs is not None else i + 1
            rows.append({**unit.columns(), "epoch": e, "eval_seed": None, "metric": name, "real_cost": None,
                         "value": float(v) if np.isfinite(v) else None, "n": 1, "undefined": int(not np.isfinite(v)),
                         "stage": stage.stage, "job": job.id})
    return rows


def stage_real_cost(record: dict, stage: str) -> str | None:
    """The real cost a stored stage was measured against (the job record's ``real_costs``), or None."""
    return record.get("real_costs", {}).get(stage)


def stage_solver(unit: Unit, job: StoredJob, stage) -> str | None:
    """The solver a stored stage depends on: an evaluation's planner; for a diagnosis, its CEM-stage solver
    on the stages of cem_stage and elite_geometry (``stage`` read back) and None on the others."""
    if job.kind != JobKind.DIAGNOSE:
        return unit.solver
    return unit.solver if stage is not None and diagnostic_of(stage)[0] in SOLVER_DIAGNOSTICS else None


def load_rows(store: ResultStore | ReadModel) -> list[dict]:
    """Every row of the store (see the module docstring)."""
    model = read(store)
    rows = []
    for unit, job in model.units:
        rec = job.record
        for stage_name in rec.get("stages", []):
            metrics = rec["metrics"].get(stage_name, {})
            rc = stage_real_cost(rec, stage_name)
            stage = model.store.stage(job.id, stage_name) if (job.kind == JobKind.TRAIN or unit.solver is not None
                                                              and job.kind == JobKind.DIAGNOSE or any(
                "per_unit" in m for m in metrics.values())) else None
            if job.kind == JobKind.TRAIN:
                per_epoch = _per_epoch_rows(unit, job, stage)
                rows.extend(per_epoch)
                if per_epoch:
                    continue
            solver = stage_solver(unit, job, stage)
            for metric, m in metrics.items():
                per = stage.per_unit(metric) if stage is not None else None
                if per is not None and per[0] and per[0][0] == "eval_seed":
                    seeds = _eval_seeds(job, stage)
                    for i, s in enumerate(seeds):
                        summ = summarize(per[1][i].ravel())
                        rows.append({**unit.columns(), "solver": solver, "eval_seed": s, "metric": metric,
                                     "real_cost": rc, "value": _num(summ.mean), "n": summ.n,
                                     "undefined": summ.undefined, "stage": stage_name, "job": job.id})
                    continue
                rows.append({**unit.columns(), "solver": solver, "eval_seed": None, "metric": metric, "real_cost": rc,
                             "value": m["value"], "n": m["n"], "undefined": None, "stage": stage_name,
                             "job": job.id})
    return rows


def _num(v: float):
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


# ---------------------------------------------------------------------------------------------------
# Filtering and formatting
# ---------------------------------------------------------------------------------------------------

def parse_where(items: list[str] | None) -> list[tuple[str, str]]:
    out = []
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise InputError("--where", item, "expected KEY=VALUE")
        if key not in COLUMNS:
            raise InputError("--where", key, f"unknown key; known: {', '.join(COLUMNS)}")
        out.append((key, value))
    return out


def _matches(cell, want: str) -> bool:
    if want.lower() in ("none", "null", ""):
        return cell is None
    if cell is None:
        return False
    if isinstance(cell, (int, float)) and not isinstance(cell, bool):
        try:
            return math.isclose(float(cell), float(want), rel_tol=1e-12, abs_tol=0.0)
        except ValueError:
            return False
    return str(cell) == want


def filter_rows(rows: list[dict], metric: str | None = None, where: list[tuple[str, str]] | None = None) -> list[dict]:
    out = [r for r in rows if metric is None or r["metric"] == metric]
    for key, want in where or []:
        out = [r for r in out if _matches(r.get(key), want)]
    return out


def _cell(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def format_rows(rows: list[dict], fmt: str, columns: tuple[str, ...] = COLUMNS, differing_only: bool = True,
                keep: tuple[str, ...] = ("metric", "value", "n")) -> str:
    """``table`` (only the columns that differ across rows, plus ``keep``), ``json`` or ``csv`` (all)."""
    if fmt == "json":
        return json.dumps([{c: r.get(c) for c in columns} for r in rows], indent=1)
    if fmt == "csv":
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({c: "" if r.get(c) is None else r.get(c) for c in columns})
        return buf.getvalue().rstrip("\n")
    if fmt != "table":
        raise InputError("--format", fmt, "must be table, json or csv")
    if not rows:
        return "(no rows)"
    cols = [c for c in columns if c in keep or not differing_only or len({_cell(r.get(c)) for r in rows}) > 1]
    cells = [[_cell(r.get(c)) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(cols, widths))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(row, widths)) for row in cells]
    if differing_only:
        same = [c for c in columns if c not in cols and rows[0].get(c) is not None]
        if same:
            lines.append("same in every row: " + ", ".join(f"{c}={_cell(rows[0].get(c))}" for c in same))
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------------
# Paired samples and comparisons
# ---------------------------------------------------------------------------------------------------

def unit_rows(store: ResultStore | ReadModel, metric: str | None = None) -> Iterator[dict]:
    """One row per unit of every metric of every evaluate and diagnose job (``frame(units=True)``).

    A row carries the ``COLUMNS`` of its job and ``unit``: what the unit is, as explicit (name, value)
    items: (eval seed, episode) for online success, (pair,) for per-pair diagnostics, named by
    (episode, start, goal) where the stage stores its ``pairs``; () for a checkpoint-level scalar, whose
    unit is the training seed. The per-unit values are the ones each metric declares (``PerUnit``).
    """
    model = read(store)
    for unit, job in model.units:
        if job.kind == JobKind.TRAIN:
            continue
        rec = job.record
        for stage_name in rec.get("stages", []):
            metrics = rec["metrics"].get(stage_name, {})
            wanted = [m for m in metrics if metric is None or m == metric]
            if not wanted:
                continue
            stage = model.store.stage(job.id, stage_name)
            base = {**unit.columns(), "solver": stage_solver(unit, job, stage),
                    "real_cost": stage_real_cost(rec, stage_name), "stage": stage_name, "job": job.id}
            for m in wanted:
                per = stage.per_unit(m)
                if per is None:
                    value = metrics[m]["value"]
                    yield {**base, "eval_seed": None, "metric": m, "unit": (),
                           "value": math.nan if value is None else float(value), "n": 1}
                    continue
                dims, values = per
                seeds = _eval_seeds(job, stage) if "eval_seed" in dims else None
                start_goal = _start_goal(stage, dims)
                for idx in np.ndindex(values.shape):
                    key, eval_seed = [], None
                    for d, i in zip(dims, idx):
                        if d == "eval_seed" and seeds:
                            eval_seed = seeds[i]
                            key.append((d, eval_seed))
                        elif start_goal is None:
                            key.append((d, int(i)))
                    if start_goal is not None:  # units named by what they are: (episode, start, goal)
                        key.append(("start_goal", tuple(int(v) for v in start_goal[idx])))
                        key.append(("index", tuple(int(i) for d, i in zip(dims, idx) if d != "eval_seed")))
                    yield {**base, "eval_seed": eval_seed, "metric": m, "unit": tuple(key),
                           "value": float(values[idx]), "n": 1}


def unit_samples(store: ResultStore | ReadModel, metric: str | None = None,
                 rows: Iterable[dict] | None = None) -> dict[tuple, dict[str, dict]]:
    """(sweep, task, epoch, metric) -> arm -> {unit key: value}, from ``unit_rows`` (or given ``rows``).

    A unit key is ``(("train_seed", seed), *row["unit"])``: the training seed is the level above the
    units (the same units are measured under every training seed). A key also carries
    ``("real_cost", name)`` where the metric has one and ``("solver", label)`` where it depends on a
    solver; ``compare`` splits its tables by them (``by_real_cost``, ``by_solver``).

    The samples of every metric are kept in the read model once computed: the report's tables and its
    comparisons take theirs from the one pass over the stored stages.
    """
    model = read(store) if rows is None else None
    every = model.cache.get("unit_samples") if model is not None else None
    if every is not None:
        return every if metric is None else _samples({k: v for k, v in every.items() if k[3] == metric})
    out = _samples()
    for row in unit_rows(model, metric) if rows is None else rows:
        coordinates = [(name, row[name]) for name in (REAL_COST_KEY, SOLVER_KEY) if row.get(name) is not None]
        key = (("train_seed", row["train_seed"]), *row["unit"], *coordinates)  # never paired across coordinates
        out[(row["sweep"], row["task"], row["epoch"], row["metric"])][row["arm"]][key] = row["value"]
    if model is not None and metric is None:
        model.cache["unit_samples"] = out
    return out


def _samples(items: dict | None = None) -> dict[tuple, dict[str, dict]]:
    out: dict[tuple, dict[str, dict]] = defaultdict(lambda: defaultdict(dict))
    out.update(items or {})
    return out


def _start_goal(stage, dims: tuple[str, ...]):
    """The stage's ``pairs`` array ((episode, start, goal) per unit) when it lines up with ``dims``."""
    if "pairs" not in stage.arrays:
        return None
    pdims, values = stage.arrays["pairs"]
    if tuple(pdims[:-1]) != tuple(dims):
        return None
    return np.asarray(values)


REAL_COST_KEY = "real_cost"
SOLVER_KEY = "solver"


def unit_noun(key) -> str:
    """What one unit of a key is, for saying what a std is over: episodes, pairs or training seeds."""
    _, rest = split_key(key)
    names = set()
    if isinstance(rest, tuple):
        names = {k[0] for k in rest if isinstance(k, tuple) and k} - {REAL_COST_KEY, SOLVER_KEY}
    if "eval_seed" in names or "episode" in names:
        return "episodes"
    return "pairs" if names else "training seeds"


def by_coordinate(arms: dict[str, dict], name: str) -> dict[str | None, dict[str, dict]]:
    """value -> arm -> units, the ``(name, value)`` item taken out of the keys (None: keys without one)."""
    out: dict[str | None, dict[str, dict]] = defaultdict(lambda: defaultdict(dict))
    for arm, units in arms.items():
        for key, value in units.items():
            pairs = isinstance(key, tuple) and all(isinstance(k, tuple) and len(k) == 2 for k in key)
            named = dict(key) if pairs else {}
            rest = tuple(k for k in key if k[0] != name) if name in named else key
            out[named.get(name)][arm][rest] = value
    return {v: dict(arms_) for v, arms_ in out.items()}


def by_real_cost(arms: dict[str, dict]) -> dict[str | None, dict[str, dict]]:
    """real cost -> arm -> units (``by_coordinate``). Paper and pose real costs are separate tests: their
    units are never paired with each other."""
    return by_coordinate(arms, REAL_COST_KEY)


def by_solver(arms: dict[str, dict]) -> dict[str | None, dict[str, dict]]:
    """solver label -> arm -> units (``by_coordinate``; None: metrics that use no solver)."""
    return by_coordinate(arms, SOLVER_KEY)


def has_training_seed(units: dict) -> bool:
    """False for arms measured without a training seed (the model-free references): no paired arm."""
    return any(s is not None for s in seeds_of(units))


@dataclass
class CompareRow:
    """One paired test (or why there is none). A variant comparison pairs ``comparison.variant`` (an arm)
    with the baseline variant under one ``solver``; a solver comparison (``arm`` set) pairs the solver
    ``comparison.variant`` with the baseline solver for one arm (a variant setting or the oracle)."""

    sweep: str
    task: str
    epoch: int | None
    metric: str
    comparison: Comparison | None
    error: str | None = None
    real_cost: str | None = None
    solver: str | None = None
    arm: str | None = None

    def to_dict(self) -> dict:
        base = {"sweep": self.sweep, "task": self.task, "epoch": self.epoch, "metric": self.metric,
                "real_cost": self.real_cost}
        if self.comparison is None:
            return {**base, "variant": self.arm, "solver": self.solver, "error": self.error}
        c = self.comparison.to_dict()
        names = {"variant": self.arm, "solver": c["variant"]} if self.arm is not None else {"solver": self.solver}
        return {**base, **c, **names, "error": None}


def compare(store: ResultStore | ReadModel, baseline: str, metric: str | None = None,
            family: tuple[str, ...] = (), sweeps: list[str] | None = None) -> list[CompareRow]:
    """Every arm against the ``baseline`` variant, per (sweep, task, epoch, metric, real cost) table, of
    every sweep or of ``sweeps`` only.

    Arms without a training seed (the references) are left out. Holm's correction runs across one family:
    every row returned (``family=()``), or each group of rows sharing the ``family`` columns (the report
    uses ``("sweep", "task")``).
    """
    rows = []
    model = read(store)
    arm_of = model.arms()
    for (sweep, task, epoch, m), all_arms in sorted(unit_samples(model, metric).items(), key=lambda kv: repr(kv[0])):
        if sweeps is not None and sweep not in sweeps or m in REFERENCE_METRICS:
            continue  # a reference cost's statistic (the agent-only ceiling) is no property of an arm to test
        for rc, rc_arms in sorted(by_real_cost(all_arms).items(), key=lambda kv: repr(kv[0])):
            for solver, arms in sorted(by_solver(rc_arms).items(), key=lambda kv: repr(kv[0])):
                arms = {a: u for a, u in arms.items() if has_training_seed(u)}
                if not arms:
                    continue  # only references (no training seed, no epoch): nothing to pair
                base_arms = [a for a in arms if arm_of[a].variant == baseline]
                if len(base_arms) != 1:
                    why = "no results" if not base_arms else f"several settings ({', '.join(base_arms)})"
                    under = f" under solver {solver}" if solver is not None else ""
                    rows.append(CompareRow(sweep, task, epoch, m, None, f"baseline {baseline!r}: {why}{under}", rc,
                                           solver))
                    continue
                try:
                    table = compare_table(arms, base_arms[0], units=unit_noun(next(iter(arms[base_arms[0]]))))
                except PairingError as exc:
                    rows.append(CompareRow(sweep, task, epoch, m, None, f"refused: {exc}", rc, solver))
                    continue
                rows.extend(CompareRow(sweep, task, epoch, m, c, None, rc, solver) for c in table)
    return holm_families(rows, family)


def compare_solvers(store: ResultStore | ReadModel, baseline_solver: str, metric: str | None = None,
                    family: tuple[str, ...] = (), sweeps: list[str] | None = None) -> list[CompareRow]:
    """Every solver against ``baseline_solver``, per (sweep, task, epoch, metric, real cost, arm) of every
    sweep or of ``sweeps`` only: the units of one checkpoint (training seed and episode, or pair) planned
    by both solvers; the oracle is paired like an arm (on its episodes, without a training seed).

    Metrics that use no solver (plan_real, probes, ...) and arms planned by the baseline solver alone
    have nothing to pair; an arm planned without the baseline solver is a row with ``error`` set. Holm
    as in ``compare``.
    """
    rows = []
    model = read(store)
    arm_of = model.arms()
    order = lambda arm: (0, arm_of[arm].sort_key(), arm) if arm in arm_of else (1, (), arm)  # noqa: E731
    for (sweep, task, epoch, m), all_arms in sorted(unit_samples(model, metric).items(), key=lambda kv: repr(kv[0])):
        if sweeps is not None and sweep not in sweeps or m in REFERENCE_METRICS:
            continue  # a reference cost's statistic (the agent-only ceiling) is no property of an arm to test
        for rc, rc_arms in sorted(by_real_cost(all_arms).items(), key=lambda kv: repr(kv[0])):
            per_arm: dict[str, dict[str, dict]] = defaultdict(dict)
            for solver, arms in by_solver(rc_arms).items():
                for arm, units in arms.items():
                    if solver is not None:
                        per_arm[arm][solver] = units
            for arm in sorted(per_arm, key=order):
                solvers = per_arm[arm]
                if baseline_solver not in solvers:
                    rows.append(CompareRow(sweep, task, epoch, m, None, f"baseline solver {baseline_solver!r}: no "
                                           f"results for {arm}", rc, arm=arm))
                    continue
                if len(solvers) < 2:
                    continue
                try:
                    table = compare_table(solvers, baseline_solver,
                                          units=unit_noun(next(iter(solvers[baseline_solver]))))
                except PairingError as exc:
                    rows.append(CompareRow(sweep, task, epoch, m, None, f"refused: {exc}", rc, arm=arm))
                    continue
                rows.extend(CompareRow(sweep, task, epoch, m, c, None, rc, arm=arm) for c in table)
    return holm_families(rows, family)


def holm_families(rows: list[CompareRow], family: tuple[str, ...] = ()) -> list[CompareRow]:
    """``rows`` with Holm applied across each family (rows sharing the ``family`` columns)."""
    groups: dict[tuple, list[int]] = defaultdict(list)
    for i, r in enumerate(rows):
        if r.comparison is not None:
            groups[tuple(getattr(r, f) for f in family)].append(i)
    out = list(rows)
    for idx in groups.values():
        for i, c in zip(idx, adjust_family([rows[i].comparison for i in idx])):
            out[i] = replace(rows[i], comparison=c)
    return out


def describe_family(rows: list[CompareRow]) -> str:
    """One sentence naming a Holm family: how many tests, over which metrics, epochs, variants."""
    done = [r for r in rows if r.comparison is not None and math.isfinite(r.comparison.p_t)]
    if not done:
        return "no tests"
    metrics = sorted({r.metric for r in done})
    epochs = sorted({r.epoch for r in done}, key=lambda e: (e is None, e))
    by_solver_rows = any(r.arm is not None for r in done)
    variants = sorted({r.arm if by_solver_rows else r.comparison.variant for r in done})
    solvers = sorted({r.comparison.variant if by_solver_rows else r.solver for r in done} - {None})

    def count(items, noun):
        return f"{len(items)} {noun}{'s' * (len(items) != 1)} ({', '.join(map(str, items))})"

    sweeps = sorted({r.sweep for r in done})
    parts = [count(sweeps, "sweep")] if len(sweeps) > 1 else []  # sweeps sharing a store can list one job twice
    parts += [count(metrics, "metric"), count(epochs, "epoch"), count(variants, "variant")]
    if by_solver_rows or len(solvers) > 1:
        parts.append(count(solvers, "solver"))
    if costs := sorted({r.real_cost for r in done if r.real_cost is not None}):
        parts.append(f"real costs ({', '.join(costs)})")
    baselines = sorted({r.comparison.baseline for r in done})
    return f"{len(done)} tests: {' x '.join(parts)} against {', '.join(baselines)}"


COMPARE_COLUMNS = ("sweep", "task", "epoch", "metric", "real_cost", "variant", "solver", "baseline", "test", "seeds",
                   "n", "excluded", "mean", "std", "baseline_mean", "baseline_std", "std_over", "diff", "ci_low",
                   "ci_high", "t", "p_t", "p_wilcoxon", "p_t_holm", "p_wilcoxon_holm", "unit_p_t",
                   "unit_p_wilcoxon", "unit_ci_low", "unit_ci_high", "unit_p_t_holm", "boot_ci_low", "boot_ci_high",
                   "seed_diff_std", "family", "note", "error")


# shown in json / csv only, to keep the table readable
TABLE_LEAVES_OUT = ("t", "unit_p_wilcoxon", "unit_ci_low", "unit_ci_high", "unit_p_t_holm", "boot_ci_low",
                    "boot_ci_high", "seed_diff_std")


def format_compare(rows: list[CompareRow], fmt: str) -> str:
    """The comparison table; as a table it ends with what the tests, the Holm family and ± are."""
    dicts = [r.to_dict() for r in rows]
    columns = COMPARE_COLUMNS if fmt != "table" else tuple(c for c in COMPARE_COLUMNS if c not in TABLE_LEAVES_OUT)
    solvers = ("solver",) if any(r.arm is not None for r in rows) else ()
    text = format_rows(dicts, fmt, columns,
                       keep=("metric", "variant", *solvers, "test", "seeds", "n", "diff", "ci_low", "ci_high", "p_t",
                             "p_t_holm", "unit_p_t"))
    if fmt != "table" or not any(r.comparison for r in rows):
        return text
    cmps = [r.comparison for r in rows if r.comparison is not None]
    lines = [text, ""]
    if any(c.test == ACROSS_SEEDS for c in cmps):
        lines.append(f"test={ACROSS_SEEDS} (primary): per-seed means of variant and baseline paired by training "
                     f"seed: p_t paired t (n = seeds), p_wilcoxon signed-rank from {WILCOXON_MIN_SEEDS} seeds; "
                     "ci_low/ci_high: t-interval on the per-seed differences (df = seeds - 1); the cluster "
                     "bootstrap over (training seed, trajectory) is boot_ci_low/boot_ci_high (json, csv).")
    if any(c.test == PER_UNIT for c in cmps):
        lines.append(f"test={PER_UNIT}: {ONE_SEED_NOTE}: paired t, Wilcoxon and paired bootstrap CI over the units.")
    if any(c.test == MCNEMAR for c in cmps):
        lines.append(f"test={MCNEMAR}: {ONE_SEED_NOTE}, a binary metric: p_t is McNemar's exact test on the "
                     "discordant units; paired bootstrap CI.")
    if any(c.test == ACROSS_SEEDS for c in cmps):
        lines.append("unit_p_t (secondary): per-unit paired t pooled over training seeds.")
    lines.append(f"Holm: p_t_holm, p_wilcoxon_holm and unit_p_t_holm across this whole table, "
                 f"{describe_family(rows)}.")
    lines.append("mean ± std: over std_over" + (" (training seeds: std of the per-seed means)."
                                                 if any(c.test == ACROSS_SEEDS for c in cmps) else "."))
    return "\n".join(lines)
