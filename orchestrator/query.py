"""Rows out of the result store: one per (job, metric[, epoch][, eval seed]), filtered and formatted,
and the per-unit samples that the paired statistics compare.

A row carries the job's configuration (sweep, task, variant, alpha, beta, ..., train_seed, epoch,
eval_seed) and metric, value, n. Only the newest definition of each sweep name is read, so results of
an older configuration never mix into a sweep's rows.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from dalewm.errors import InputError
from orchestrator.stats import Comparison, PairingError, compare_table, summarize
from orchestrator.store import DONE, ResultStore
from orchestrator.sweep import WEIGHT_NAMES, arm_label

COLUMNS = ("sweep", "task", "variant", "arm", "alpha", "beta", "lambda_sig", "reward_weight", "value_weight",
           "train_seed", "epoch", "eval_seed", "metric", "value", "n", "undefined", "stage", "preset", "job")

# metric -> (per-unit array in its stage, {dimension: label selected along it}, scale). A metric with no
# entry (disp_action_spearman, the probes) is one number per checkpoint: its unit is the training seed.
UNIT_SOURCES: dict[str, tuple[str, dict, float]] = {
    "online_success": ("success", {}, 100.0),            # percent, like the stage's metric
    "plan_real_spearman": ("spearman", {}, 1.0),
    "cem_stage_spearman_random": ("spearman", {"stage": "random"}, 1.0),
    "cem_stage_spearman_mid": ("spearman", {"stage": "mid"}, 1.0),
    "cem_stage_spearman_elite": ("spearman", {"stage": "elite"}, 1.0),
    "cost_range_ratio": ("ratio", {}, 1.0),
    "elite_rho_mean": ("rho_mean", {}, 1.0),
    "elite_rho_cv": ("rho_cv", {}, 1.0),
    "elite_log_spread": ("log_spread", {}, 1.0),
    "elite_pearson_log": ("pearson_log", {}, 1.0),
    "margin_p": ("p", {}, 1.0),
    "margin_kappa": ("kappa", {}, 1.0),
    "margin_tau_a": ("tau_a", {}, 1.0),
}
UNIT_DIMS = ("eval_seed", "episode", "pair")


@dataclass
class Unit:
    """Where a result came from: its sweep, its training job's configuration and checkpoint epoch."""

    sweep: str
    task: str
    variant: str
    arm: str
    weights: dict
    train_seed: int
    preset: str
    epoch: int | None

    def columns(self) -> dict:
        return {"sweep": self.sweep, "task": self.task, "variant": self.variant, "arm": self.arm,
                **{k: self.weights.get(k) for k in WEIGHT_NAMES}, "train_seed": self.train_seed,
                "epoch": self.epoch, "preset": self.preset}


def _units(store: ResultStore) -> list[tuple[Unit, dict, dict]]:
    """(unit, job dict, record) for every finished job of the newest definition of every sweep."""
    records = store.records()
    out = []
    for sweep in store.sweeps():
        jobs = {j["id"]: j for j in sweep["jobs"]}
        for job in sweep["jobs"]:
            if job["kind"] not in ("train", "evaluate", "diagnose"):
                continue
            rec = records.get(job["id"])
            if rec is None or rec.get("state") != DONE:
                continue
            train = job if job["kind"] == "train" else jobs[job["config"]["train"]]
            c = train["config"]
            weights = {k: c.get(k) for k in WEIGHT_NAMES}
            unit = Unit(sweep["name"], c["task"], c["variant"], arm_label(c["variant"], weights), weights,
                        int(c["seed"]), c["preset"], job["config"].get("epoch"))
            out.append((unit, job, rec))
    return out


def _eval_seeds(job: dict, stage) -> list:
    if stage.attrs.get("eval_seeds"):
        return [int(v) for v in stage.attrs["eval_seeds"]]
    for name in ("eval_seed", "eval_seeds"):
        if name in stage.arrays and stage.arrays[name][0] == ("eval_seed",):
            return [int(v) for v in stage.arrays[name][1]]
    return list(job["config"].get("seeds", []))


def _per_epoch_rows(unit: Unit, job: dict, stage) -> list[dict]:
    rows = []
    epochs = stage.arrays.get("epoch")
    for name, (dims, values) in stage.arrays.items():
        if dims != ("epoch",) or not name.startswith(("loss_", "val_loss_")):
            continue
        for i, v in enumerate(np.asarray(values, dtype=np.float64)):
            e = int(epochs[1][i]) if epochs is not None else i + 1
            rows.append({**unit.columns(), "epoch": e, "eval_seed": None, "metric": name,
                         "value": float(v) if np.isfinite(v) else None, "n": 1, "undefined": int(not np.isfinite(v)),
                         "stage": stage.stage, "job": job["id"]})
    return rows


def unit_array(stage, metric: str):
    """(dims, values) of the per-unit values of ``metric`` in ``stage``, or None for a scalar metric."""
    if metric not in UNIT_SOURCES or UNIT_SOURCES[metric][0] not in stage.arrays:
        return None
    name, select, scale = UNIT_SOURCES[metric]
    dims, values = stage.arrays[name]
    values = np.asarray(values, dtype=np.float64)
    for dim, label in select.items():
        labels = list(stage.attrs.get(f"{dim}s", []))
        if dim not in dims or label not in labels:
            return None
        axis = dims.index(dim)
        values = np.take(values, labels.index(label), axis=axis)
        dims = dims[:axis] + dims[axis + 1:]
    if not dims or not all(d in UNIT_DIMS for d in dims):
        return None
    return tuple(dims), values * scale


def load_rows(store: ResultStore) -> list[dict]:
    """Every row of the store (see the module docstring)."""
    rows = []
    for unit, job, rec in _units(store):
        for stage_name in rec.get("stages", []):
            metrics = rec["metrics"].get(stage_name, {})
            stage = store.stage(job["id"], stage_name) if (job["kind"] == "train" or any(
                m in UNIT_SOURCES for m in metrics)) else None
            if job["kind"] == "train":
                per_epoch = _per_epoch_rows(unit, job, stage)
                rows.extend(per_epoch)
                if per_epoch:
                    continue
            for metric, m in metrics.items():
                per = unit_array(stage, metric) if stage is not None else None
                if per is not None and per[0] and per[0][0] == "eval_seed":
                    seeds = _eval_seeds(job, stage)
                    for i, s in enumerate(seeds):
                        summ = summarize(per[1][i].ravel())
                        rows.append({**unit.columns(), "eval_seed": s, "metric": metric,
                                     "value": _num(summ.mean), "n": summ.n, "undefined": summ.undefined,
                                     "stage": stage_name, "job": job["id"]})
                    continue
                rows.append({**unit.columns(), "eval_seed": None, "metric": metric, "value": m["value"],
                             "n": m["n"], "undefined": None, "stage": stage_name, "job": job["id"]})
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

def unit_samples(store: ResultStore, metric: str | None = None) -> dict[tuple, dict[str, dict]]:
    """(sweep, task, epoch, metric) -> arm -> {unit key: value}.

    A unit key names what was measured explicitly: (train seed, eval seed, episode) for online success,
    (train seed, pair) for per-pair diagnostics, (train seed,) for a checkpoint-level scalar.
    """
    out: dict[tuple, dict[str, dict]] = defaultdict(lambda: defaultdict(dict))
    for unit, job, rec in _units(store):
        if job["kind"] == "train":
            continue
        for stage_name in rec.get("stages", []):
            metrics = rec["metrics"].get(stage_name, {})
            wanted = [m for m in metrics if metric is None or m == metric]
            if not wanted:
                continue
            stage = store.stage(job["id"], stage_name)
            for m in wanted:
                group = out[(unit.sweep, unit.task, unit.epoch, m)][unit.arm]
                per = unit_array(stage, m)
                if per is None:
                    value = metrics[m]["value"]
                    group[(("train_seed", unit.train_seed),)] = math.nan if value is None else float(value)
                    continue
                dims, values = per
                seeds = _eval_seeds(job, stage) if "eval_seed" in dims else None
                start_goal = _start_goal(stage, dims)
                for idx in np.ndindex(values.shape):
                    key = [("train_seed", unit.train_seed)]
                    for d, i in zip(dims, idx):
                        if d == "eval_seed" and seeds:
                            key.append((d, seeds[i]))
                        elif start_goal is None:
                            key.append((d, int(i)))
                    if start_goal is not None:  # units named by what they are: (episode, start, goal)
                        key.append(("start_goal", tuple(int(v) for v in start_goal[idx])))
                        key.append(("index", tuple(int(i) for d, i in zip(dims, idx) if d != "eval_seed")))
                    group[tuple(key)] = float(values[idx])
    return out


def _start_goal(stage, dims: tuple[str, ...]):
    """The stage's ``pairs`` array ((episode, start, goal) per unit) when it lines up with ``dims``."""
    if "pairs" not in stage.arrays:
        return None
    pdims, values = stage.arrays["pairs"]
    if tuple(pdims[:-1]) != tuple(dims):
        return None
    return np.asarray(values)


@dataclass
class CompareRow:
    sweep: str
    task: str
    epoch: int | None
    metric: str
    comparison: Comparison | None
    error: str | None = None

    def to_dict(self) -> dict:
        base = {"sweep": self.sweep, "task": self.task, "epoch": self.epoch, "metric": self.metric}
        if self.comparison is None:
            return {**base, "variant": None, "error": self.error}
        return {**base, **self.comparison.to_dict(), "error": None}


def compare(store: ResultStore, baseline: str, metric: str | None = None) -> list[CompareRow]:
    """Every arm against the ``baseline`` variant, per (sweep, task, epoch, metric) table."""
    rows = []
    for (sweep, task, epoch, m), arms in sorted(unit_samples(store, metric).items(), key=lambda kv: repr(kv[0])):
        base_arms = [a for a in arms if a == baseline or a.startswith(baseline + "(")]
        if len(base_arms) != 1:
            why = "no results" if not base_arms else f"several settings ({', '.join(base_arms)})"
            rows.append(CompareRow(sweep, task, epoch, m, None, f"baseline {baseline!r}: {why}"))
            continue
        try:
            table = compare_table(arms, base_arms[0])
        except PairingError as exc:
            rows.append(CompareRow(sweep, task, epoch, m, None, f"refused: {exc}"))
            continue
        rows.extend(CompareRow(sweep, task, epoch, m, c) for c in table)
    return rows


COMPARE_COLUMNS = ("sweep", "task", "epoch", "metric", "variant", "baseline", "n", "excluded", "mean", "std",
                   "baseline_mean", "diff", "ci_low", "ci_high", "t", "p_t", "p_wilcoxon", "p_t_holm",
                   "p_wilcoxon_holm", "error")


def format_compare(rows: list[CompareRow], fmt: str) -> str:
    dicts = [r.to_dict() for r in rows]
    return format_rows(dicts, fmt, COMPARE_COLUMNS, keep=("metric", "variant", "n", "diff", "p_t", "p_t_holm"))
