"""The Markdown report: the paper's tables as far as the store holds their numbers, with n and paired
p-values against the baseline, and PNG figures (matplotlib, Agg).

Tables: online success per task (the cross-task table), the SIGReg effect (LeWM vs No-SIGReg), Plan-Real
Spearman with positive pairs, CEM-stage Spearman (random / mid / elite), weight sensitivity (beta,
alpha), probes against online success, and the remaining diagnostics. Cube is left out of the Spearman
tables (random plans rarely touch the cube, so real costs tie): the Spearman support table shows its
undefined and low-support pair counts instead, while its success and cost-range ratio are reported.
Tables use each sweep's last evaluated epoch; the learning-curve figure shows every epoch.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from orchestrator.query import CompareRow, _units, compare, unit_samples
from orchestrator.stats import summarize
from orchestrator.store import ResultStore, now

SPEARMAN_EXCLUDED = {"cube": "tie-dominated real costs (random plans rarely touch the cube)"}
SPEARMAN_METRICS = ("plan_real_spearman", "cem_stage_spearman_random", "cem_stage_spearman_mid",
                    "cem_stage_spearman_elite")
PROBE_METRICS = ("probe_r2_state", "probe_r2_inverse_action", "probe_r2_goal_action", "probe_r2_reward",
                 "probe_r2_value")
OTHER_METRICS = ("cost_range_ratio", "disp_action_spearman", "elite_rho_mean", "elite_rho_cv", "elite_log_spread",
                 "elite_pearson_log", "margin_p", "margin_kappa", "margin_tau_a")
VARIANT_ORDER = ("lewm", "no_sigreg", "inverse_only", "all_heads", "dalewm")


def _arm_order(arm: str) -> tuple:
    v = arm.split("(")[0]
    return (VARIANT_ORDER.index(v) if v in VARIANT_ORDER else 99, arm)


def _f(v, digits: int = 3, signed: bool = False) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:+.{digits}f}" if signed else f"{v:.{digits}f}"


def _p(v) -> str:
    if v is None or not math.isfinite(v):
        return "-"
    return f"{v:.3f}" if v >= 0.001 else f"{v:.1e}"


class Tables:
    """Per (sweep, task, epoch, metric, arm) unit samples and the paired comparisons against the baseline."""

    def __init__(self, store: ResultStore, sweeps: list[str] | None, baseline_of: dict[str, str]):
        self.samples = {k: v for k, v in unit_samples(store).items() if sweeps is None or k[0] in sweeps}
        self.compare: dict[tuple, CompareRow] = {}
        self.errors: list[CompareRow] = []
        for sweep in {k[0] for k in self.samples}:
            for row in compare(store, baseline_of[sweep]):
                if row.sweep != sweep:
                    continue
                if row.comparison is None:
                    self.errors.append(row)
                else:
                    self.compare[(row.sweep, row.task, row.epoch, row.metric, row.comparison.variant)] = row
        self.last_epoch: dict[tuple, int | None] = {}
        for sweep, task, epoch, metric in self.samples:
            key = (sweep, task)
            if epoch is not None and (self.last_epoch.get(key) is None or epoch > self.last_epoch[key]):
                self.last_epoch[key] = epoch
            self.last_epoch.setdefault(key, epoch)

    def tasks(self, sweep: str) -> list[str]:
        return sorted({k[1] for k in self.samples if k[0] == sweep})

    def arms(self, sweep: str, task: str | None = None) -> list[str]:
        arms = {a for k, v in self.samples.items() if k[0] == sweep and (task is None or k[1] == task) for a in v}
        return sorted(arms, key=_arm_order)

    def units(self, sweep: str, task: str, metric: str, epoch="last") -> dict[str, dict]:
        e = self.last_epoch.get((sweep, task)) if epoch == "last" else epoch
        return self.samples.get((sweep, task, e, metric), {})

    def cell(self, sweep: str, task: str, metric: str, arm: str, epoch="last") -> dict | None:
        """mean, std, n, undefined, positive of an arm's metric (success: std over seed groups)."""
        units = self.units(sweep, task, metric, epoch).get(arm)
        if not units:
            return None
        values = list(units.values())
        s = summarize(values)
        out = {"mean": s.mean, "std": s.std, "n": s.n, "undefined": s.undefined,
               "positive": int(sum(1 for v in values if math.isfinite(v) and v > 0))}
        if metric == "online_success":
            groups = defaultdict(list)
            for key, v in units.items():
                groups[tuple(k for k in key if k[0] in ("train_seed", "eval_seed"))].append(v)
            rates = [float(np.mean(g)) for g in groups.values()]
            out["std"] = float(np.std(rates, ddof=1)) if len(rates) > 1 else math.nan
            out["groups"] = len(rates)
        return out

    def comparison(self, sweep: str, task: str, metric: str, arm: str, epoch="last"):
        e = self.last_epoch.get((sweep, task)) if epoch == "last" else epoch
        row = self.compare.get((sweep, task, e, metric, arm))
        return row.comparison if row else None


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    if not rows:
        return []
    return ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|",
            *("| " + " | ".join(r) + " |" for r in rows), ""]


def _mean_std(c: dict | None, digits: int = 3, signed: bool = False) -> str:
    if c is None:
        return "-"
    std = f" ± {_f(c['std'], digits)}" if math.isfinite(c["std"]) else ""
    return f"{_f(c['mean'], digits, signed)}{std}"


def _vs(cmp) -> str:
    if cmp is None:
        return "-"
    return (f"{_f(cmp.diff, 3, True)} [{_f(cmp.ci_low, 3, True)}, {_f(cmp.ci_high, 3, True)}], "
            f"p={_p(cmp.p_t)} (Holm {_p(cmp.p_t_holm)}), W p={_p(cmp.p_wilcoxon)}, n={cmp.n}"
            + (f", {cmp.excluded} excl." if cmp.excluded else ""))


# ---------------------------------------------------------------------------------------------------
# Sections
# ---------------------------------------------------------------------------------------------------

def _success_section(t: Tables, sweep: str, baseline: str) -> list[str]:
    tasks = [task for task in t.tasks(sweep) if t.units(sweep, task, "online_success")]
    if not tasks:
        return []
    lines = ["### Online success (%)", "",
             "Mean ± std over (training seed, evaluation seed) groups; n = episodes. "
             f"Paired against {baseline} on the same episodes (t-test, Holm across the table's variants).", ""]
    rows = []
    for arm in t.arms(sweep):
        row = [arm]
        for task in tasks:
            c = t.cell(sweep, task, "online_success", arm)
            row.append(f"{_mean_std(c, 1)} (n={c['n']})" if c else "-")
        rows.append(row)
    lines += _table(["variant", *tasks], rows)
    paired = [[arm, task, _vs(t.comparison(sweep, task, "online_success", arm))]
              for task in tasks for arm in t.arms(sweep, task) if t.comparison(sweep, task, "online_success", arm)]
    lines += _table(["variant", "task", f"Δ vs {baseline} (pp) [95% CI], paired p"], paired)
    return lines


def _sigreg_section(t: Tables, sweep: str) -> list[str]:
    if "lewm" not in t.arms(sweep) or "no_sigreg" not in t.arms(sweep):
        return []
    rows = []
    for task in t.tasks(sweep):
        def c(metric, arm, digits=3, signed=False):
            if task in SPEARMAN_EXCLUDED and metric in SPEARMAN_METRICS:
                return "excluded"
            cell = t.cell(sweep, task, metric, arm)
            return f"{_mean_std(cell, digits, signed)} (n={cell['n']})" if cell else "-"

        def p(metric):
            cmp = t.comparison(sweep, task, metric, "no_sigreg")
            return f"{_p(cmp.p_t)} (Holm {_p(cmp.p_t_holm)})" if cmp and cmp.baseline == "lewm" else "-"
        rows.append([task, c("online_success", "lewm", 1), c("online_success", "no_sigreg", 1), p("online_success"),
                     c("plan_real_spearman", "lewm", 3, True), c("plan_real_spearman", "no_sigreg", 3, True),
                     p("plan_real_spearman") if task not in SPEARMAN_EXCLUDED else "-",
                     c("cost_range_ratio", "lewm", 3), c("cost_range_ratio", "no_sigreg", 3), p("cost_range_ratio")])
    return ["### SIGReg effect (LeWM vs No-SIGReg)", "",
            "Removing SIGReg flattens the latent cost surface (cost-range ratio near 1); p: paired t, No-SIGReg vs LeWM.",
            "", *_table(["task", "success LeWM", "success No-SIG", "p", "Plan-Real LeWM", "Plan-Real No-SIG", "p",
                         "cost range LeWM", "cost range No-SIG", "p"], rows)]


def _spearman_section(t: Tables, sweep: str, baseline: str) -> list[str]:
    lines = []
    for task in t.tasks(sweep):
        if task in SPEARMAN_EXCLUDED:
            continue
        if t.units(sweep, task, "plan_real_spearman"):
            rows = []
            for arm in t.arms(sweep, task):
                c = t.cell(sweep, task, "plan_real_spearman", arm)
                if c is None:
                    continue
                rows.append([arm, _mean_std(c, 3, True), f"{c['positive']}/{c['n'] + c['undefined']}",
                             str(c["undefined"]), _vs(t.comparison(sweep, task, "plan_real_spearman", arm))])
            lines += [f"### Plan-Real Spearman ({task})", "",
                      "Mean ± std over pairs (and training seeds); positive pairs out of all; "
                      "undefined pairs (constant cost vector) are excluded and counted.", "",
                      *_table(["variant", "Plan-Real Sp", "positive", "undefined", f"Δ vs {baseline}, paired p"], rows)]
        stages = [m for m in SPEARMAN_METRICS[1:] if t.units(sweep, task, m)]
        if stages:
            rows = []
            for arm in t.arms(sweep, task):
                row = [arm]
                for m in stages:
                    c = t.cell(sweep, task, m, arm)
                    cmp = t.comparison(sweep, task, m, arm)
                    extra = f" (p={_p(cmp.p_t)}, Holm {_p(cmp.p_t_holm)})" if cmp else ""
                    row.append(f"{_f(c['mean'], 3, True)}{extra} n={c['n']}" if c else "-")
                rows.append(row)
            lines += [f"### CEM-stage Spearman ({task})", "",
                      f"Mean over pairs at iteration 0 (random), mid and the final elites; p paired vs {baseline}.", "",
                      *_table(["variant", *[m.rsplit("_", 1)[1] for m in stages]], rows)]
    return lines


def _support_section(t: Tables, store: ResultStore, sweep: str) -> list[str]:
    """Per task and arm: pairs, undefined and low-support counts of the Spearman diagnostics."""
    rows = []
    for unit, job, rec in _units(store):
        if unit.sweep != sweep or job["kind"] != "diagnose":
            continue
        if unit.epoch != t.last_epoch.get((sweep, unit.task)):
            continue
        below = int(job["config"]["diagnostics"].get("low_support_below", 3))
        for stage_name in ("plan_real", "cem_stage"):
            if stage_name not in rec.get("stages", []):
                continue
            stage = store.stage(job["id"], stage_name)
            rho = np.asarray(stage.arrays["spearman"][1], dtype=np.float64)
            distinct = np.asarray(stage.arrays["real_distinct"][1])
            labels = stage.attrs.get("stages", []) if rho.ndim == 2 else [""]
            rho2 = rho.reshape(rho.shape[0], -1)
            d2 = distinct.reshape(distinct.shape[0], -1)
            for j, label in enumerate(labels):
                name = stage_name + (f" {label}" if label else "")
                rows.append([unit.task, unit.arm, f"s{unit.train_seed}", name, str(rho2.shape[0]),
                             str(int(np.isnan(rho2[:, j]).sum())), str(int((d2[:, j] < below).sum())),
                             "excluded: " + SPEARMAN_EXCLUDED[unit.task] if unit.task in SPEARMAN_EXCLUDED else ""])
    if not rows:
        return []
    rows.sort(key=lambda r: (r[0], _arm_order(r[1]), r[2], r[3]))
    return ["### Spearman support", "",
            "Pairs whose latent or real cost vector is constant are undefined; pairs with fewer than the "
            "configured number of distinct real costs are low-support.", "",
            *_table(["task", "variant", "seed", "diagnostic", "pairs", "undefined", "low support", "note"], rows)]


def _sensitivity_section(t: Tables, sweep: str, weight: str, baseline: str) -> list[str]:
    arms = [a for a in t.arms(sweep) if f"{weight}=" in a]
    if not arms:
        return []
    defaults = {a.split("(")[0] for a in arms}
    arms = sorted([a for a in t.arms(sweep) if a.split("(")[0] in defaults], key=_arm_order)
    rows = []
    for task in t.tasks(sweep):
        for arm in arms:
            row = [task, arm]
            for m in ("online_success", "plan_real_spearman", "cem_stage_spearman_random"):
                if task in SPEARMAN_EXCLUDED and m != "online_success":
                    row.append("excluded")
                    continue
                c = t.cell(sweep, task, m, arm)
                cmp = t.comparison(sweep, task, m, arm)
                row.append(f"{_mean_std(c, 1 if m == 'online_success' else 3)} n={c['n']}"
                           + (f" (p={_p(cmp.p_t)}, Holm {_p(cmp.p_t_holm)})" if cmp else "") if c else "-")
            rows.append(row)
    return [f"### Sensitivity to {weight}", "", f"p: paired against {baseline}.", "",
            *_table(["task", "variant", "success (%)", "Plan-Real Sp", "CEM random Sp"], rows)]


def _metric_grid(t: Tables, sweep: str, metrics: tuple[str, ...], title: str, note: str,
                 with_success: bool = False) -> list[str]:
    lines = []
    for task in t.tasks(sweep):
        present = [m for m in metrics if t.units(sweep, task, m)]
        if not present:
            continue
        cols = (["online_success"] if with_success and t.units(sweep, task, "online_success") else []) + present
        rows = []
        for arm in t.arms(sweep, task):
            row = [arm]
            for m in cols:
                c = t.cell(sweep, task, m, arm)
                cmp = t.comparison(sweep, task, m, arm)
                row.append(f"{_mean_std(c, 1 if m == 'online_success' else 3)} n={c['n']}"
                           + (f" (p={_p(cmp.p_t_holm)})" if cmp else "") if c else "-")
            rows.append(row)
        lines += [f"### {title} ({task})", "", note, "", *_table(["variant", *cols], rows)]
    return lines


def _learning_section(t: Tables, sweep: str) -> list[str]:
    lines = []
    for task in t.tasks(sweep):
        epochs = sorted({k[2] for k in t.samples if k[0] == sweep and k[1] == task and k[3] == "online_success"
                         and k[2] is not None})
        if len(epochs) < 2:
            continue
        rows = [[arm, *[_mean_std(t.cell(sweep, task, "online_success", arm, e), 1) for e in epochs]]
                for arm in t.arms(sweep, task)]
        lines += [f"### Online success over epochs ({task}, %)", "",
                  *_table(["variant", *[f"epoch {e}" for e in epochs]], rows)]
    return lines


# ---------------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------------

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _learning_figure(t: Tables, sweep: str, out: Path) -> Path | None:
    tasks = [task for task in t.tasks(sweep)
             if len({k[2] for k in t.samples if k[:2] == (sweep, task) and k[3] == "online_success"}) > 1]
    if not tasks:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.4), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        epochs = sorted({k[2] for k in t.samples if k[:2] == (sweep, task) and k[3] == "online_success"})
        for arm in t.arms(sweep, task):
            cells = [t.cell(sweep, task, "online_success", arm, e) for e in epochs]
            xs = [e for e, c in zip(epochs, cells) if c]
            m = np.array([c["mean"] for c in cells if c])
            s = np.nan_to_num(np.array([c["std"] for c in cells if c]))
            ax.plot(xs, m, marker="o", label=arm)
            ax.fill_between(xs, np.clip(m - s, 0, 100), np.clip(m + s, 0, 100), alpha=0.2)
        ax.set_xticks(epochs)
        ax.set_title(task)
        ax.set_xlabel("epoch")
        ax.set_ylabel("online success (%)")
        ax.set_ylim(-2, 102)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path = out / f"{sweep}_learning_curves.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _loss_figure(store: ResultStore, sweep: str, out: Path) -> Path | None:
    series = defaultdict(list)
    for unit, job, rec in _units(store):
        if unit.sweep == sweep and job["kind"] == "train" and "train" in rec.get("stages", []):
            stage = store.stage(job["id"], "train")
            if "loss_total" in stage.arrays:
                series[(unit.task, unit.arm)].append(np.asarray(stage.arrays["loss_total"][1], dtype=float))
    if not series:
        return None
    plt = _plt()
    tasks = sorted({k[0] for k in series})
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.2), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for (tk, arm), curves in sorted(series.items(), key=lambda kv: _arm_order(kv[0][1])):
            if tk != task:
                continue
            n = min(len(c) for c in curves)
            arr = np.stack([c[:n] for c in curves])
            x = np.arange(1, n + 1)
            m, s = arr.mean(0), (arr.std(0, ddof=1) if len(arr) > 1 else np.zeros(n))
            ax.plot(x, m, marker="o", label=arm)
            ax.fill_between(x, m - s, m + s, alpha=0.2)
        ax.set_title(f"{task}: training loss")
        ax.set_xlabel("epoch")
        ax.set_ylabel("loss_total")
        ax.legend(fontsize=7)
    fig.tight_layout()
    path = out / f"{sweep}_training_loss.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _probe_figure(t: Tables, sweep: str, out: Path) -> Path | None:
    probes = ("probe_r2_state", "probe_r2_inverse_action", "probe_r2_goal_action")
    tasks = [task for task in t.tasks(sweep) if t.units(sweep, task, "online_success")
             and any(t.units(sweep, task, p) for p in probes)]
    if not tasks:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(probes), figsize=(12, 3.4), squeeze=False)
    for ax, probe in zip(axes[0], probes):
        for task in tasks:
            for arm in t.arms(sweep, task):
                p, s = t.cell(sweep, task, probe, arm), t.cell(sweep, task, "online_success", arm)
                if p and s:
                    ax.errorbar(p["mean"], s["mean"], yerr=np.nan_to_num(s["std"]), fmt="o")
                    ax.annotate(f"{task}:{arm}", (p["mean"], s["mean"]), fontsize=6)
        ax.set_xlabel(f"{probe} (R²)")
        ax.set_ylabel("online success (%)")
    fig.tight_layout()
    path = out / f"{sweep}_probes_vs_success.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _disp_figure(store: ResultStore, t: Tables, sweep: str, out: Path) -> Path | None:
    points = {}
    for unit, job, rec in _units(store):
        if (unit.sweep != sweep or job["kind"] != "diagnose" or "disp_action_spearman" not in rec.get("stages", [])
                or unit.epoch != t.last_epoch.get((sweep, unit.task)) or (unit.task, unit.arm) in points):
            continue
        stage = store.stage(job["id"], "disp_action_spearman")
        rho = rec["metrics"]["disp_action_spearman"]["disp_action_spearman"]["value"]
        points[(unit.task, unit.arm)] = (np.asarray(stage.arrays["action_norm"][1], dtype=float),
                                         np.asarray(stage.arrays["latent_displacement"][1], dtype=float), rho)
    if not points:
        return None
    plt = _plt()
    keys = sorted(points, key=lambda k: (k[0], _arm_order(k[1])))
    fig, axes = plt.subplots(1, len(keys), figsize=(3.3 * len(keys), 3.1), squeeze=False)
    rng = np.random.default_rng(0)
    for ax, key in zip(axes[0], keys):
        a, dz, rho = points[key]
        idx = rng.choice(len(a), size=min(len(a), 3000), replace=False) if len(a) else []
        ax.scatter(a[idx], dz[idx], s=3, alpha=0.4)
        ax.set_title(f"{key[0]} {key[1]}\nSpearman {_f(rho, 3, True)}", fontsize=8)
        ax.set_xlabel("||a||")
        ax.set_ylabel("||Δz||")
    fig.tight_layout()
    path = out / f"{sweep}_disp_vs_action.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------------

def write_report(store: ResultStore, out: str | Path, sweeps: list[str] | None = None) -> Path:
    """Write ``out/report.md`` and its figures; returns the Markdown file's path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    defs = [s for s in store.sweeps() if sweeps is None or s["name"] in sweeps]
    baseline_of = {s["name"]: s.get("baseline", "lewm") for s in defs}
    tables = Tables(store, [s["name"] for s in defs], baseline_of)
    records = store.records()
    lines = ["# DA-LeWM sweep report", "", f"Store `{store.root}`, written {now()}.", ""]
    for sdef in defs:
        name, baseline = sdef["name"], baseline_of[sdef["name"]]
        states = defaultdict(int)
        for job in sdef["jobs"]:
            if job.get("kind") == "aggregate":
                continue  # the report is being written by that very job
            rec = records.get(job["id"])
            states[rec["state"] if rec else "missing"] += 1
        d = sdef.get("definition", {})
        lines += [f"## Sweep `{name}`", "", d.get("description", "") if isinstance(d, dict) else "", "",
                  f"Jobs: {', '.join(f'{n} {s}' for s, n in sorted(states.items()))}. Baseline: `{baseline}`. "
                  f"Preset: `{d.get('preset', '?') if isinstance(d, dict) else '?'}`.", ""]
        sections = (_success_section(tables, name, baseline) + _sigreg_section(tables, name)
                    + _spearman_section(tables, name, baseline) + _support_section(tables, store, name)
                    + _sensitivity_section(tables, name, "beta", baseline)
                    + _sensitivity_section(tables, name, "alpha", baseline)
                    + _metric_grid(tables, name, PROBE_METRICS, "Probes against online success",
                                   "Affine ridge probe R² on frozen latents; p: Holm-adjusted paired t.", True)
                    + _metric_grid(tables, name, OTHER_METRICS, "Other diagnostics",
                                   "Mean ± std over pairs (cost range, elite geometry, margin) or training seeds "
                                   "(disp_action_spearman); p: Holm-adjusted paired t.")
                    + _learning_section(tables, name))
        lines += sections or ["No evaluated results yet.", ""]
        figures = [f for f in (_learning_figure(tables, name, out), _loss_figure(store, name, out),
                               _probe_figure(tables, name, out), _disp_figure(store, tables, name, out)) if f]
        if figures:
            lines += ["### Figures", ""] + [f"![{f.stem}]({f.name})" for f in figures] + [""]
        errs = [r for r in tables.errors if r.sweep == name]
        if errs:
            lines += ["### Comparisons refused", ""] + [f"- {r.task} {r.metric} epoch {r.epoch}: {r.error}"
                                                          for r in errs] + [""]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
