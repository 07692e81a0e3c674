"""The Markdown report: the paper's tables as far as the store holds their numbers, with n and paired
p-values against the baseline, and PNG figures (matplotlib, Agg).

Tables: online success per task (the cross-task table), the SIGReg effect (LeWM vs No-SIGReg), Plan-Real
Spearman with positive pairs, CEM-stage Spearman (random / mid / elite), weight sensitivity (beta,
alpha), probes against online success, and the remaining diagnostics. Cube is left out of the Spearman
tables (random plans rarely touch the cube, so real costs tie): the Spearman support table shows its
undefined and low-support pair counts instead, while its success and cost-range ratio are reported.
Tables use each sweep's last evaluated epoch; the learning-curve figure shows every epoch. A sweep with
a grid of solvers shows every table under its primary solver (the first solver of ``evaluate.solver`` that
plans the baseline variant) and adds the solver table: online success of every arm and of the oracle under
each solver, paired against the primary solver on the same episodes and checkpoint (its own Holm family).

Statistics: with two or more training seeds, the p-values and CIs are the across-seed test (per-seed means
paired by training seed; the t-interval on the per-seed differences) and ± is the std over training
seeds; with one seed every table says that its test covers evaluation variation only (success: exact
McNemar on the same episodes). The sweep declares its primary endpoints (``analysis.primary``); their
comparisons at the last epoch, under the primary solver and on the task's planning cost form each task's
Holm family, stated with their minimum detectable effect in the "Primary endpoints" section. Every other
p-value is exploratory: shown unadjusted, and marked so.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np

from orchestrator.markdown_table import markdown_table as _table
from orchestrator.plan_times import plan_times
from orchestrator.report_calibration import calibration_section
from orchestrator.report_probes import probe_outputs_section
from orchestrator.job_graph import JobKind
from orchestrator.query import (CompareRow, by_real_cost, by_solver, compare, compare_solvers, describe_family,
                                holm_families, stage_real_cost, stage_solver, unit_noun, unit_samples)
from orchestrator.read_model import ReadModel, read
from orchestrator.stats import (ACROSS_SEEDS, MCNEMAR, ONE_SEED_NOTE, PER_UNIT, WILCOXON_MIN_SEEDS, exploratory,
                                min_detectable_effect, per_seed_means, split_key, summarize)
from orchestrator.store import ResultStore, now
from orchestrator.sweep_schema import AnalysisSection
from dalewm.diagnostics.real_cost import REFERENCE_METRICS, metric_real_cost, reference_metric
from dalewm.planning.oracle import oracle_cost
from dalewm.envs import TASK_NAMES
from dalewm.planning.references import REFERENCES, ROLES

SPEARMAN_EXCLUDED = {"cube": "tie-dominated real costs (random plans rarely touch the cube)"}
SPEARMAN_METRICS = ("plan_real_spearman", "cem_stage_spearman_random", "cem_stage_spearman_mid",
                    "cem_stage_spearman_elite")
PROBES_STAGE = "probes"
CEILING_PREFIX = "probe_ceiling_"
HOLM_NOTE = ("Holm: across the task's primary endpoints (Primary endpoints); a p marked exploratory is "
             "unadjusted and carries no claim.")


def task_order(task: str) -> tuple:
    """Sort key of a task: the SPEC's order (pusht, tworoom, reacher, cube), which is the order of the paper's
    SIGReg and cross-environment tables; a name outside it after them."""
    return (TASK_NAMES.index(task), task) if task in TASK_NAMES else (len(TASK_NAMES), task)


def _f(v, digits: int = 3, signed: bool = False) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:+.{digits}f}" if signed else f"{v:.{digits}f}"


def _p(v) -> str:
    if v is None or not math.isfinite(v):
        return "-"
    return f"{v:.3f}" if v >= 0.001 else f"{v:.1e}"


def sweep_primary_solver(store: ResultStore | ReadModel, sweep: str) -> str | None:
    """The solver the report's variant tables of ``sweep`` use (``orchestrator.read_model.primary_solver``)."""
    return read(store).primary_solver(sweep)


def sweep_analysis(store: ResultStore | ReadModel, sweep: str) -> AnalysisSection:
    """The analysis ``sweep`` declared (its primary endpoints); the defaults for a sweep stored without one."""
    stored = read(store).sweep(sweep)
    return AnalysisSection.model_validate((stored.definition.get("analysis") if stored is not None else None) or {})


def is_primary(row: CompareRow, analysis: AnalysisSection, last_epoch: int | None) -> bool:
    """Whether ``row`` tests a primary endpoint: a declared metric, at the last epoch, on the task's planning
    cost (the real cost its oracle plans on) where the metric has one. (Rows are already under the primary
    solver.)"""
    return (row.metric in analysis.primary and row.epoch == last_epoch
            and metric_real_cost(row.metric, row.real_cost) == metric_real_cost(row.metric, oracle_cost(row.task)))


def shown_comparisons(store: ResultStore | ReadModel, sweep: str, baseline: str) -> list[CompareRow]:
    """The comparisons the report shows for ``sweep`` (every metric x epoch x variant, under the primary
    solver; Cube's Spearman tests are left out like its tables): Holm-adjusted per task across the primary
    endpoints' rows (``is_primary``), every other row exploratory."""
    model = read(store)
    primary = sweep_primary_solver(model, sweep)
    analysis = sweep_analysis(model, sweep)
    shown = [r for r in compare(model, baseline) if r.sweep == sweep and r.solver in (None, primary)
             and not (r.task in SPEARMAN_EXCLUDED and r.metric in SPEARMAN_METRICS)]
    last: dict[str, int] = {}
    for r in shown:
        if r.epoch is not None:
            last[r.task] = max(last.get(r.task, r.epoch), r.epoch)
    flags = [r.comparison is not None and is_primary(r, analysis, last.get(r.task)) for r in shown]
    adjusted = iter(holm_families([r for r, f in zip(shown, flags) if f], ("sweep", "task")))
    return [next(adjusted) if f else (replace(r, comparison=exploratory(r.comparison)) if r.comparison else r)
            for r, f in zip(shown, flags)]


class Tables:
    """Per (sweep, task, epoch, metric, arm) unit samples and the paired comparisons against the baseline."""

    def __init__(self, store: ResultStore | ReadModel, sweeps: list[str] | None, baseline_of: dict[str, str]):
        self.model = model = read(store)   # read once; the sections below reuse it
        self.samples = {k: v for k, v in unit_samples(model).items() if sweeps is None or k[0] in sweeps}
        self.arm_of = model.arms()
        self.stage_metrics: dict[str, dict[str, None]] = defaultdict(dict)  # stage -> its metrics, in stored order
        for unit, job in model.units:
            if job.kind != JobKind.TRAIN and (sweeps is None or unit.sweep in sweeps):
                for stage, metrics in job.record.get("metrics", {}).items():
                    self.stage_metrics[stage].update(dict.fromkeys(metrics))
        self.compare: dict[tuple, CompareRow] = {}
        self.errors: list[CompareRow] = []
        self.family: dict[tuple, list[CompareRow]] = defaultdict(list)   # (sweep, task) -> every test shown
        self.primary_family: dict[tuple, list[CompareRow]] = defaultdict(list)   # (sweep, task) -> its Holm family
        self.analysis: dict[str, AnalysisSection] = {}
        self._split: dict[tuple, dict] = {}
        for sweep in {k[0] for k in self.samples}:
            self.analysis[sweep] = sweep_analysis(model, sweep)
            for row in shown_comparisons(model, sweep, baseline_of[sweep]):
                if row.comparison is None:
                    self.errors.append(row)
                else:
                    self.compare[(row.sweep, row.task, row.epoch, row.metric, row.comparison.variant,
                                  row.real_cost)] = row
                    self.family[(row.sweep, row.task)].append(row)
                    if row.comparison.family:
                        self.primary_family[(row.sweep, row.task)].append(row)
        self.last_epoch: dict[tuple, int | None] = {}
        for sweep, task, epoch, metric in self.samples:
            key = (sweep, task)
            if epoch is not None and (self.last_epoch.get(key) is None or epoch > self.last_epoch[key]):
                self.last_epoch[key] = epoch
            self.last_epoch.setdefault(key, epoch)
        self._solver_tables(model, sweeps)
        self.plan_time = plan_times(model, sweeps)

    def _solver_tables(self, model: ReadModel, sweeps: list[str] | None) -> None:
        """Per sweep: its primary solver, its evaluation solvers in grid order with their budgets, and the
        solver table's comparisons (online success at the last epoch, the oracle's once), Holm per task."""
        self.primary: dict[str, str | None] = {}
        self.solver_list: dict[str, list[str]] = {}
        self.budget: dict[tuple[str, str], int] = {}   # (sweep, solver) -> candidates scored per plan
        self.solver_compare: dict[tuple, CompareRow] = {}
        self.solver_family: dict[tuple, list[CompareRow]] = defaultdict(list)
        for stored in model.sweeps:
            name = stored.name
            if sweeps is not None and name not in sweeps:
                continue
            coordinates = model.solvers[name]
            self.primary[name] = model.primary_solver(name)
            labels = self.solver_list.setdefault(name, [])
            for job in stored.of_kind(JobKind.EVALUATE):
                if job.id in coordinates and coordinates[job.id] not in labels:
                    labels.append(coordinates[job.id])
                    self.budget[(name, coordinates[job.id])] = job.config.solver.candidates_per_plan
            if len(labels) < 2 or self.primary[name] is None:
                continue
            shown = [r for r in compare_solvers(model, self.primary[name], "online_success") if r.sweep == name
                     and r.epoch == (None if r.arm in REFERENCES else self.last_epoch.get((name, r.task)))]
            for row in holm_families(shown, ("sweep", "task")):
                if row.comparison is None:
                    self.errors.append(row)
                    continue
                self.solver_compare[(row.sweep, row.task, row.arm, row.comparison.variant)] = row
                self.solver_family[(row.sweep, row.task)].append(row)

    def solvers(self, sweep: str) -> list[str]:
        """The sweep's evaluation solvers (labels) in the order of its grid."""
        return self.solver_list.get(sweep, [])

    def probe_metrics(self) -> tuple[str, ...]:
        """The probes' metrics of a model (the perfect encoder's ceiling has its own table row)."""
        return tuple(m for m in self.stage_metrics.get(PROBES_STAGE, {}) if not m.startswith(CEILING_PREFIX))

    def ceiling_metrics(self) -> tuple[str, ...]:
        return tuple(m for m in self.stage_metrics.get(PROBES_STAGE, {}) if m.startswith(CEILING_PREFIX))

    def other_metrics(self) -> tuple[str, ...]:
        """Every stored metric that no named table shows (a new diagnostic lands here by itself)."""
        named = {"online_success", *SPEARMAN_METRICS, *REFERENCE_METRICS, *self.probe_metrics(),
                 *self.ceiling_metrics()}
        found = dict.fromkeys(m for metrics in self.stage_metrics.values() for m in metrics)
        return tuple(m for m in found if m not in named)

    def has_metric(self, sweep: str, task: str, metric: str) -> bool:
        """Whether ``metric`` has units on ``task`` at the sweep's last epoch."""
        return bool(self.samples.get((sweep, task, self.last_epoch.get((sweep, task)), metric)))

    def order(self, arm: str) -> tuple:
        """Sort key of an arm label: trained arms by their values (SPEC variant order), references after."""
        value = self.arm_of.get(arm)
        return (0, value.sort_key(), arm) if value is not None else (1, (), arm)

    def tasks(self, sweep: str) -> list[str]:
        return sorted({k[1] for k in self.samples if k[0] == sweep}, key=task_order)

    def arms(self, sweep: str, task: str | None = None) -> list[str]:
        """The trained arms (variants and their settings); references are listed by ``references``."""
        arms = {a for k, v in self.samples.items() if k[0] == sweep and (task is None or k[1] == task) for a in v
                if a in self.arm_of}
        return sorted(arms, key=self.order)

    def references(self, sweep: str, task: str | None = None) -> list[str]:
        """The references measured in ``sweep`` (no training seed, no epoch), in ``REFERENCES`` order."""
        found = {a for k, v in self.samples.items() if k[0] == sweep and (task is None or k[1] == task) for a in v}
        return [r for r in REFERENCES if r in found]

    def units(self, sweep: str, task: str, metric: str, epoch="last", real_cost: str | None = None,
              solver: str | None = None) -> dict[str, dict]:
        """arm -> units of one real cost (default: the paper's where a metric has several) and one solver:
        ``solver``'s alone, or by default the primary solver's (another where the metric has no result under
        it) together with the arms measured without a solver (references that do not plan, plan_real ...)."""
        e = self.last_epoch.get((sweep, task)) if epoch == "last" else epoch
        key = (sweep, task, e, metric)
        if key not in self._split:
            self._split[key] = {rc: by_solver(arms) for rc, arms in by_real_cost(self.samples.get(key, {})).items()}
        split = self._split[key]
        if real_cost is None:
            real_cost = None if None in split or not split else ("paper" if "paper" in split else sorted(split)[0])
        per_solver = split.get(real_cost, {})
        if solver is not None:
            return per_solver.get(solver, {})
        named = [s for s in per_solver if s is not None]
        primary = self.primary.get(sweep)   # None: the sweep plans no trained arm (references only)
        chosen = primary if primary is not None and primary in per_solver else (named[0] if named else None)
        return {**per_solver.get(None, {}), **per_solver.get(chosen, {})}

    def cell(self, sweep: str, task: str, metric: str, arm: str, epoch="last",
             real_cost: str | None = None, solver: str | None = None) -> dict | None:
        """mean, std, n, undefined, positive of an arm's metric, and what the std is over (``over``):
        training seeds (std of the per-seed means) with two or more, else the evaluation seeds' success
        rates for online success, else the units (pairs)."""
        units = self.units(sweep, task, metric, epoch, real_cost, solver).get(arm)
        if not units:
            return None
        values = list(units.values())
        s = summarize(values)
        out = {"mean": s.mean, "std": s.std, "n": s.n, "undefined": s.undefined, "seeds": 1,
               "positive": int(sum(1 for v in values if math.isfinite(v) and v > 0)),
               "over": unit_noun(next(iter(units)))}
        seeds = per_seed_means(units)
        if len(seeds) >= 2 and None not in seeds:
            m = summarize(seeds.values())
            out.update(mean=m.mean, std=m.std, seeds=len(seeds), over="training seeds")
        elif metric == "online_success":
            groups = defaultdict(list)
            for key, v in units.items():
                groups[tuple(k for k in key if k[0] == "eval_seed")].append(v)
            rates = [float(np.mean(g)) for g in groups.values()]
            out.update(std=float(np.std(rates, ddof=1)) if len(rates) > 1 else math.nan, over="evaluation seeds")
        return out

    def comparison(self, sweep: str, task: str, metric: str, arm: str, epoch="last", real_cost: str | None = None):
        e = self.last_epoch.get((sweep, task)) if epoch == "last" else epoch
        costs = [real_cost] if real_cost is not None else [None, "paper"]
        for rc in costs:
            row = self.compare.get((sweep, task, e, metric, arm, rc))
            if row:
                return row.comparison
        return None

    def std_note(self, sweep: str, tasks: list[str], metrics) -> str:
        """What every ± of a table is over, in words."""
        overs: dict[str, set] = defaultdict(set)
        arms: dict[str, set] = defaultdict(set)
        for task in tasks:
            for m in metrics:
                for arm in self.arms(sweep, task):
                    c = self.cell(sweep, task, m, arm)
                    if c and math.isfinite(c["std"]):
                        overs[c["over"]].add(m)
                        arms[c["over"]].add(arm)
        if not overs:
            return ""
        what = {"training seeds": "training seeds (of the per-seed means)"}
        if len(overs) == 1:
            return f"± is the std over {what.get(next(iter(overs)), next(iter(overs)))}."
        # name the metrics each applies to, or the variants where one metric's std differs by variant
        # (references without a training seed beside trained variants)
        by = overs if not set.intersection(*overs.values()) else {o: set(a) for o, a in arms.items()}
        return "± is the std over " + "; over ".join(
            f"{what.get(o, o)} ({', '.join(sorted(ms, key=self.order) if by is not overs else sorted(ms))})"
            for o, ms in sorted(by.items())) + "."

    def test_note(self, sweep: str, task: str | None = None) -> str:
        """Which test the table's p-values and CIs are, in words (one seed: evaluation variation only)."""
        return _test_sentence([r for (s, t), rs in self.family.items() if s == sweep and (task is None or t == task)
                               for r in rs])

    def notes(self, sweep: str, tasks: list[str], metrics) -> str:
        """The ± and test sentences every table with p-values carries."""
        return " ".join(x for x in (self.std_note(sweep, tasks, metrics), self.test_note(sweep),
                                    HOLM_NOTE if self.test_note(sweep) else "") if x)


def _test_sentence(rows: list[CompareRow]) -> str:
    """Which test the rows' p-values and CIs are, in words (one seed: evaluation variation only)."""
    tests = {r.comparison.test for r in rows}
    parts = []
    if ACROSS_SEEDS in tests:
        seeds = sorted({r.comparison.seeds for r in rows if r.comparison.test == ACROSS_SEEDS})
        parts.append(f"p: paired t across {'/'.join(map(str, seeds))} training seeds on per-seed means "
                     f"(Wilcoxon from {WILCOXON_MIN_SEEDS} seeds), CI: t-interval on the per-seed differences "
                     "(df = seeds - 1; the cluster bootstrap over (training seed, trajectory) is kept in the stored "
                     "comparisons as a secondary interval); 'per unit p' pools the units over seeds (secondary)")
    if PER_UNIT in tests or MCNEMAR in tests:
        mcnemar = "; success: McNemar's exact test on the discordant episodes" if MCNEMAR in tests else ""
        parts.append(f"{ONE_SEED_NOTE} (p: paired t over the units{mcnemar}; CI: paired bootstrap)")
    if not parts:
        return ""
    return "; ".join(parts) + "."


def _mean_std(c: dict | None, digits: int = 3, signed: bool = False) -> str:
    if c is None:
        return "-"
    std = f" ± {_f(c['std'], digits)}" if math.isfinite(c["std"]) else ""
    return f"{_f(c['mean'], digits, signed)}{std}"


def _holm(cmp) -> str:
    """A primary endpoint's Holm-adjusted p, or the word that says the p beside it is exploratory."""
    return f"Holm {_p(cmp.p_t_holm)}" if cmp.family else "exploratory"


def _vs(cmp) -> str:
    """Difference [95% CI], the primary test with its Holm p (or marked exploratory), and n; with several
    training seeds the per-unit test pooled over seeds follows as the secondary one."""
    if cmp is None:
        return "-"
    w = f", W p={_p(cmp.p_wilcoxon)}" if math.isfinite(cmp.p_wilcoxon) and cmp.test != MCNEMAR else ""
    test = "McNemar p" if cmp.test == MCNEMAR else "p"
    head = (f"{_f(cmp.diff, 3, True)} [{_f(cmp.ci_low, 3, True)}, {_f(cmp.ci_high, 3, True)}], "
            f"{test}={_p(cmp.p_t)} ({_holm(cmp)}){w}")
    if cmp.test == ACROSS_SEEDS:
        tail = f", {cmp.seeds} seeds, n={cmp.n}; per unit p={_p(cmp.unit_p_t)}"
    else:
        tail = f", n={cmp.n} ({ONE_SEED_NOTE})"
    return head + tail + (f", {cmp.excluded} excl." if cmp.excluded else "")


def _endpoint_label(metric: str, real_cost: str | None) -> str:
    rc = metric_real_cost(metric, real_cost)
    return f"{metric} ({rc})" if rc else metric


def _mde(cmp, alpha: float, power: float, digits: int = 3) -> str:
    """The smallest mean per-seed difference the seeds detect, at Holm's first step and alone, from the
    observed std of the per-seed differences."""
    if cmp.test != ACROSS_SEEDS or not math.isfinite(cmp.seed_diff_std):
        return "- (1 training seed)"
    first = min_detectable_effect(cmp.seeds, alpha / max(1, cmp.family), power) * cmp.seed_diff_std
    alone = min_detectable_effect(cmp.seeds, alpha, power) * cmp.seed_diff_std
    return f"{_f(first, digits)}; {_f(alone, digits)}"


def _family_section(t: Tables, sweep: str, baseline: str) -> list[str]:
    """The primary endpoints: the Holm family of each task, every primary comparison with its t-interval
    and minimum detectable effect, and what the rest of the report's tests are (exploratory)."""
    tasks = sorted({task for s, task in t.family if s == sweep}, key=task_order)
    if not tasks:
        return []
    a = t.analysis.get(sweep) or AnalysisSection()
    solver = f" under `{t.primary.get(sweep)}`" if t.primary.get(sweep) else ""
    lines = ["### Primary endpoints", "",
             f"Declared before the run (`analysis.primary`): {', '.join(a.primary)}, each against {baseline} at "
             f"the last epoch{solver}, a diagnostic on the task's planning cost (the real cost its oracle plans "
             f"on). Holm's correction runs across them per task, at a family-wise alpha of {a.alpha:g}. Every "
             "other p-value in this report is exploratory: unadjusted, and marked so. Every p is paired on the "
             "same units (matched by explicit keys).", ""]
    rows = []
    for task in tasks:
        family = t.primary_family.get((sweep, task), [])
        tested = {r.metric for r in family}
        missing = [_endpoint_label(m, oracle_cost(task)) for m in a.primary if m not in tested]
        gap = f"; no result yet for {', '.join(missing)}" if missing else ""
        lines.append(f"- {task}: {describe_family(family)}{gap}. {t.test_note(sweep, task)}")
        for r in family:
            c = r.comparison
            k = 1 if r.metric == "online_success" else 3   # success in percentage points
            spread = _f(c.seed_diff_std, k) if math.isfinite(c.seed_diff_std) else "-"
            rows.append([task, _endpoint_label(r.metric, r.real_cost), c.variant,
                         f"{_f(c.diff, k, True)} [{_f(c.ci_low, k, True)}, {_f(c.ci_high, k, True)}]",
                         f"{'McNemar ' if c.test == MCNEMAR else ''}{_p(c.p_t)}", _p(c.p_t_holm), str(c.seeds),
                         spread, _mde(c, a.alpha, a.power, k)])
    lines.append("")
    lines += _table(["task", "endpoint", "variant", "difference [95% CI]", "p", "Holm p", "seeds",
                     "std of per-seed differences", f"smallest detectable difference ({a.power:.0%} power): "
                     "Holm's first step; alone"], rows)
    if rows:
        lines += [f"The smallest detectable difference is the mean per-seed difference a two-sided paired t on "
                  f"these seeds detects with {a.power:.0%} power, at Holm's first step (alpha / family size) and "
                  f"alone (alpha {a.alpha:g}), given the observed std of the per-seed differences; that std is "
                  "itself estimated from few seeds, so read it as the design's resolution, not a bound. "
                  "`orchestrator sweep --dry-run` states the same in standardised units before a run.", ""]
    if len(t.solvers(sweep)) > 1:
        lines += [f"With several solvers these tests, and every table but the solver table, are under "
                  f"`{t.primary.get(sweep)}` (the first solver of the grid that plans {baseline}); the solver "
                  "table pairs the solvers in its own family.", ""]
    return lines


# ---------------------------------------------------------------------------------------------------
# Sections
# ---------------------------------------------------------------------------------------------------

def _reference_label(name: str) -> str:
    return f"{name} (reference: {ROLES[name]})"


REFERENCE_NOTE = ("Reference rows are measured once per dataset on the same episodes and need no training "
                  "(ceiling: oracle, the simulator as world model under the same CEM; floors: greedy, one "
                  "proportional step straight at the goal, and random, uniform actions): ± over evaluation seeds, "
                  "in no paired test. A variant below a floor shows no evidence of planning.")


def _success_section(t: Tables, sweep: str, baseline: str) -> list[str]:
    tasks = [task for task in t.tasks(sweep) if t.units(sweep, task, "online_success")
             or t.units(sweep, task, "online_success", epoch=None)]
    if not tasks:
        return []
    lines = ["### Online success (%)", "",
             f"n = episodes. Paired against {baseline} on the same episodes. "
             + t.notes(sweep, tasks, ["online_success"]), ""]
    rows = []
    for arm in t.arms(sweep):
        row = [arm]
        for task in tasks:
            c = t.cell(sweep, task, "online_success", arm)
            row.append(f"{_mean_std(c, 1)} (n={c['n']})" if c else "-")
        rows.append(row)
    references = t.references(sweep)
    for ref in references:
        cells = [t.cell(sweep, task, "online_success", ref, epoch=None) for task in tasks]
        rows.append([_reference_label(ref), *(f"{_mean_std(c, 1)} (n={c['n']})" if c else "-" for c in cells)])
    if references:
        lines.insert(3, REFERENCE_NOTE)  # after the table's note, in its paragraph
    lines += _table(["variant", *tasks], rows)
    paired = [[arm, task, _vs(t.comparison(sweep, task, "online_success", arm))]
              for task in tasks for arm in t.arms(sweep, task) if t.comparison(sweep, task, "online_success", arm)]
    lines += _table(["variant", "task", f"Δ vs {baseline} (pp) [95% CI], primary p"], paired)
    return lines


STRATA = (("neither greedy nor random", lambda g, r: not g and not r), ("greedy only", lambda g, r: g and not r),
          ("random too", lambda g, r: bool(r)))


def _difficulty_section(t: Tables, sweep: str) -> list[str]:
    """Online success by difficulty: episodes grouped by what the model-free references solve on them (an
    episode the greedy floor solves says little about planning). Exploratory: no test."""
    rows = []
    for task in t.tasks(sweep):
        refs = t.units(sweep, task, "online_success", epoch=None)
        if "greedy" not in refs or "random" not in refs:
            continue
        solved = {name: {split_key(k)[1]: v > 0 for k, v in refs[name].items()} for name in ("greedy", "random")}
        episodes = solved["greedy"].keys() & solved["random"].keys()
        stratum = {u: next(label for label, test in STRATA if test(solved["greedy"][u], solved["random"][u]))
                   for u in episodes}
        arms = [(a, t.units(sweep, task, "online_success").get(a, {})) for a in t.arms(sweep, task)]
        arms += [(_reference_label(r), refs[r]) for r in t.references(sweep, task) if r not in ("greedy", "random")]
        counts = {label: sum(1 for v in stratum.values() if v == label) for label, _ in STRATA}
        for name, units in arms:
            cells = []
            for label, _ in STRATA:
                per_seed = defaultdict(list)
                for k, v in units.items():
                    seed, unit = split_key(k)
                    if stratum.get(unit) == label and math.isfinite(v):
                        per_seed[seed].append(v)
                means = [float(np.mean(v)) for v in per_seed.values()]
                m = summarize(means)
                cells.append("-" if not means else f"{_f(m.mean, 1)}" + (f" ± {_f(m.std, 1)}" if m.n > 1 else ""))
            rows.append([task, name, *cells])
        rows.append([task, "episodes", *(str(counts[label]) for label, _ in STRATA)])
    if not rows:
        return []
    return (["### Online success by difficulty (%)", "",
             "Episodes grouped by what the model-free references solve on them: neither greedy nor random, "
             "greedy only, or random (and perhaps greedy) too; an episode a floor solves says little about "
             "planning. Exploratory (no test); ± is the std over training seeds of the per-seed success in the "
             "group; `episodes` counts each group's episodes (evaluation seed x episode).", ""]
            + _table(["task", "variant", *(label for label, _ in STRATA)], rows))


def _solver_section(t: Tables, sweep: str) -> list[str]:
    """Online success per solver of every arm that plans (the variants and the oracle), each solver paired
    against the primary solver on the same episodes and checkpoint; only for a sweep with several solvers."""
    solvers, base = t.solvers(sweep), t.primary.get(sweep)
    if len(solvers) < 2 or base is None:
        return []
    rows, paired = [], []
    for task in t.tasks(sweep):
        arms = [(a, "last", a) for a in t.arms(sweep, task)]
        arms += [(r, None, _reference_label(r)) for r in t.references(sweep, task)]
        for arm, epoch, label in arms:
            cells = [t.cell(sweep, task, "online_success", arm, epoch, solver=s) for s in solvers]
            if not any(cells):
                continue  # a reference that does not plan
            rows.append([task, label, *(f"{_mean_std(c, 1)} (n={c['n']})" if c else "-" for c in cells)])
            for s in solvers:
                row = t.solver_compare.get((sweep, task, arm, s))
                if row is not None:
                    paired.append([task, label, s, _vs(row.comparison)])
    if not rows:
        return []
    family = {task: rs for (s, task), rs in t.solver_family.items() if s == sweep}
    budgets = ", ".join(f"{s} {t.budget[(sweep, s)]:,}" for s in solvers if (sweep, s) in t.budget)
    note = (f"Every checkpoint and the oracle planned by each solver of the sweep on the same episodes; candidates "
            f"scored per plan: {budgets}. Paired against `{base}` on the same episodes and checkpoint. "
            + " ".join(x for x in (t.std_note(sweep, t.tasks(sweep), ["online_success"]),
                                   _test_sentence([r for rs in family.values() for r in rs])) if x)
            + (" Holm: across this table's tests of each task ("
               + ", ".join(f"{task}: {len(rs)}" for task, rs in sorted(family.items())) + ")." if family else ""))
    return (["### Online success per solver (%)", "", note, ""]
            + _table(["task", "variant", *solvers], rows)
            + _table(["task", "variant", "solver", f"Δ vs {base} (pp) [95% CI], primary p"], paired)
            + _plan_time_table(t, sweep, solvers)
            + _solver_stage_table(t, sweep, solvers))


def _plan_time_table(t: Tables, sweep: str, solvers: list[str]) -> list[str]:
    """Seconds per plan of every arm under each solver, from the evaluate jobs' wall time and the plans
    their episodes made (``orchestrator.plan_times``), with the candidates scored per second it implies."""
    def cell(task: str, arm: str, solver: str) -> str:
        c = t.plan_time.get((sweep, task, arm, solver))
        if c is None:
            return "-"
        budget = t.budget.get((sweep, solver))
        rate = f"{budget / c.per_plan:,.0f}/s; " if budget else ""
        return f"{c.per_plan:.2f} s ({rate}{c.plans} plans)"

    rows = []
    for task in t.tasks(sweep):
        arms = [(a, a) for a in t.arms(sweep, task)] + [(r, _reference_label(r)) for r in t.references(sweep, task)]
        rows += [[task, label, *(cell(task, arm, s) for s in solvers)] for arm, label in arms
                 if any((sweep, task, arm, s) in t.plan_time for s in solvers)]
    if not rows:
        return []
    return ["Evaluation seconds per plan (candidates scored per second; plans made): each arm's evaluate jobs' "
            "wall time over the plans their episodes made. It includes simulation, rendering and loading the "
            "checkpoint, and jobs ran beside each other, so compare solvers within this table; "
            "`bench/bench_solvers.py` times planning alone.", "",
            *_table(["task", "variant", *solvers], rows)]


def _solver_stage_table(t: Tables, sweep: str, solvers: list[str]) -> list[str]:
    """CEM-stage Spearman means (random / mid / elite) of every arm under each sampling solver it was
    diagnosed with, one row per real cost the task measures: how well the latent cost ranks each solver's
    own populations."""
    stages = SPEARMAN_METRICS[1:]
    tasks = [task for task in t.tasks(sweep) if task not in SPEARMAN_EXCLUDED]
    shown = [s for s in solvers if any(t.units(sweep, task, stages[0], solver=s) for task in tasks)]
    if len(shown) < 2:
        return []
    rows = []
    for task in tasks:
        costs = _real_costs(t, sweep, task, stages)
        for arm in t.arms(sweep, task):
            for rc in costs:
                cells = [[t.cell(sweep, task, m, arm, real_cost=rc, solver=s) for m in stages] for s in shown]
                if any(c for cs in cells for c in cs):
                    rows.append([task, _with_cost(arm, rc, costs),
                                 *(" / ".join(_f(c["mean"], 3, True) if c else "-" for c in cs)
                                   + (f" (n={cs[0]['n']})" if cs[0] else "") for cs in cells)])
    if not rows:
        return []
    return ["CEM-stage Spearman per solver (random / mid / elite: the solver's first round, its middle round and "
            "its last round's elites, against each real cost the task measures); paired tests: `orchestrator "
            "compare --baseline-solver`.", "", *_table(["task", "variant", *shown], rows)]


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
            return f"{_p(cmp.p_t)} ({_holm(cmp)})" if cmp and cmp.baseline == "lewm" else "-"
        rows.append([task, c("online_success", "lewm", 1), c("online_success", "no_sigreg", 1), p("online_success"),
                     c("plan_real_spearman", "lewm", 3, True), c("plan_real_spearman", "no_sigreg", 3, True),
                     p("plan_real_spearman") if task not in SPEARMAN_EXCLUDED else "-",
                     c("cost_range_ratio", "lewm", 3), c("cost_range_ratio", "no_sigreg", 3), p("cost_range_ratio")])
    return ["### SIGReg effect (LeWM vs No-SIGReg)", "",
            "Removing SIGReg flattens the latent cost surface (cost-range ratio near 1); p: No-SIGReg vs LeWM. "
            + t.notes(sweep, t.tasks(sweep), ["online_success", "plan_real_spearman", "cost_range_ratio"]),
            "", *_table(["task", "success LeWM", "success No-SIG", "p", "Plan-Real LeWM", "Plan-Real No-SIG", "p",
                         "cost range LeWM", "cost range No-SIG", "p"], rows)]


REAL_COST_NOTE = ("Each value is measured against several real costs, side by side: `paper`, the paper's "
                  "unweighted L2 of the diagnostic state (on PushT mostly agent velocity and blind to the block's "
                  "angle), `pose`, the agent position plus the T's pose in pixels (the oracle's planning cost), and "
                  "`block`, the pose cost's T term alone, because a latent cost can only be judged aligned against "
                  "a real cost that sees what decides success.")
AGENT_ONLY_NOTE = ("agent-only: the same statistic, on the same candidates, for a cost that sees only the agent's "
                   "final position (the pose cost's agent term); random plans mostly move the agent, so a model "
                   "at or below it shows no knowledge of the block.")


def _real_costs(t: Tables, sweep: str, task: str, metrics) -> list[str | None]:
    """The real costs the metrics were measured against on ``task`` (last epoch), ``paper`` first."""
    e = t.last_epoch.get((sweep, task))
    found = set()
    for m in metrics:
        found |= set(by_real_cost(t.samples.get((sweep, task, e, m), {})))
    return sorted(found, key=lambda rc: (rc != "paper", rc is None, rc or ""))


def _with_cost(label: str, rc, costs: list) -> str:
    return f"{label} ({rc})" if len(costs) > 1 else label


def _spearman_section(t: Tables, sweep: str, baseline: str) -> list[str]:
    lines = []
    for task in t.tasks(sweep):
        if task in SPEARMAN_EXCLUDED:
            continue
        if t.units(sweep, task, "plan_real_spearman"):
            costs = _real_costs(t, sweep, task, ["plan_real_spearman"])
            rows = []
            agent = t.has_metric(sweep, task, reference_metric("plan_real_spearman", "agent"))
            for arm in t.arms(sweep, task):
                row = [arm]
                for rc in costs:
                    c = t.cell(sweep, task, "plan_real_spearman", arm, real_cost=rc)
                    ceiling = [_mean_std(t.cell(sweep, task, reference_metric("plan_real_spearman", "agent"), arm,
                                                real_cost=rc), 3, True)] if agent else []
                    row += ([_mean_std(c, 3, True), *ceiling, f"{c['positive']}/{c['n'] + c['undefined']}",
                             str(c["undefined"]), _vs(t.comparison(sweep, task, "plan_real_spearman", arm, real_cost=rc))]
                            if c else ["-"] * (4 + len(ceiling)))
                if any(v != "-" for v in row[1:]):
                    rows.append(row)
            heads = ("Plan-Real Sp", *(("agent-only",) if agent else ()), "positive", "undefined",
                     f"Δ vs {baseline} [95% CI], primary p")
            header = ["variant"] + [_with_cost(h, rc, costs) for rc in costs for h in heads]
            lines += [] if not rows else [f"### Plan-Real Spearman ({task})", "",
                      "Positive pairs out of all; undefined pairs (constant cost vector) are excluded and "
                      "counted. " + t.notes(sweep, [task], ["plan_real_spearman"])
                      + (" " + REAL_COST_NOTE if len(costs) > 1 else "") + (" " + AGENT_ONLY_NOTE if agent else ""),
                      "", *_table(header, rows)]
        stages = [m for m in SPEARMAN_METRICS[1:] if t.units(sweep, task, m)]
        if stages and t.arms(sweep, task):
            costs = _real_costs(t, sweep, task, stages)
            rows = []
            for arm in t.arms(sweep, task):
                row = [arm]
                for m in stages:
                    for rc in costs:
                        c = t.cell(sweep, task, m, arm, real_cost=rc)
                        cmp = t.comparison(sweep, task, m, arm, real_cost=rc)
                        extra = f" (p={_p(cmp.p_t)}, {_holm(cmp)})" if cmp else ""
                        ceiling = t.cell(sweep, task, reference_metric(m, "agent"), arm, real_cost=rc)
                        extra += f" [agent-only {_f(ceiling['mean'], 3, True)}]" if ceiling else ""
                        row.append(f"{_f(c['mean'], 3, True)}{extra} n={c['n']}" if c else "-")
                rows.append(row)
            agent = any(t.has_metric(sweep, task, reference_metric(m, "agent")) for m in stages)
            lines += [f"### CEM-stage Spearman ({task})", "",
                      f"Mean at iteration 0 (random), mid and the final elites; p paired vs {baseline}. "
                      + t.notes(sweep, [task], stages) + (" " + REAL_COST_NOTE if len(costs) > 1 else "")
                      + (" In brackets: " + AGENT_ONLY_NOTE if agent else ""), "",
                      *_table(["variant", *[_with_cost(m.rsplit("_", 1)[1], rc, costs) for m in stages for rc in costs]],
                              rows)]
    return lines


def _support_section(t: Tables, sweep: str) -> list[str]:
    """Per task and arm: pairs, undefined and low-support counts of the Spearman diagnostics."""
    rows = []
    diagnoses = [(u, job) for u, job in t.model.units if u.sweep == sweep and job.kind == JobKind.DIAGNOSE]
    several = len({u.solver for u, _ in diagnoses} - {None}) > 1
    for unit, job in diagnoses:
        if unit.epoch != t.last_epoch.get((sweep, unit.task)):
            continue
        below = job.config.diagnostics.low_support_below
        rec = job.record
        for stage_name in rec.get("stages", []):
            rc = stage_real_cost(rec, stage_name)
            if rc is None:
                continue
            stage = t.model.store.stage(job.id, stage_name)
            diagnostic = stage.attrs["diagnostic"]
            if diagnostic not in ("plan_real", "cem_stage"):
                continue
            rho = np.asarray(stage.arrays["spearman"][1], dtype=np.float64)
            distinct = np.asarray(stage.arrays["real_distinct"][1])
            labels = stage.attrs.get("stages", []) if rho.ndim == 2 else [""]
            rho2 = rho.reshape(rho.shape[0], -1)
            d2 = distinct.reshape(distinct.shape[0], -1)
            solver = stage_solver(unit, job, stage) if several else None
            for j, label in enumerate(labels):
                name = (diagnostic + (f" {label}" if label else "") + (f" ({rc})" if rc != "paper" else "")
                        + (f" [{solver}]" if solver else ""))
                rows.append([unit.task, unit.arm, "-" if unit.train_seed is None else f"s{unit.train_seed}", name,
                             str(rho2.shape[0]),
                             str(int(np.isnan(rho2[:, j]).sum())), str(int((d2[:, j] < below).sum())),
                             "excluded: " + SPEARMAN_EXCLUDED[unit.task] if unit.task in SPEARMAN_EXCLUDED else ""])
    if not rows:
        return []
    rows.sort(key=lambda r: (task_order(r[0]), t.order(r[1]), r[2], r[3]))
    return ["### Spearman support", "",
            "Pairs whose latent or real cost vector is constant are undefined; pairs with fewer than the "
            "configured number of distinct real costs are low-support.", "",
            *_table(["task", "variant", "seed", "diagnostic", "pairs", "undefined", "low support", "note"], rows)]


def _sensitivity_section(t: Tables, sweep: str, weight: str, baseline: str) -> list[str]:
    varied = {t.arm_of[a].variant for a in t.arms(sweep) if weight in t.arm_of[a].overrides}
    if not varied:
        return []
    arms = [a for a in t.arms(sweep) if t.arm_of[a].variant in varied]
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
                           + (f" (p={_p(cmp.p_t)}, {_holm(cmp)})" if cmp else "") if c else "-")
            rows.append(row)
    return [f"### Sensitivity to {weight}", "",
            f"p: paired against {baseline}. "
            + t.notes(sweep, t.tasks(sweep), ["online_success", "plan_real_spearman", "cem_stage_spearman_random"]),
            "",
            *_table(["task", "variant", "success (%)", "Plan-Real Sp", "CEM random Sp"], rows)]


def _metric_grid(t: Tables, sweep: str, metrics: tuple[str, ...], title: str, note: str,
                 with_success: bool = False, ceiling: tuple[str, str, dict] | None = None) -> list[str]:
    """One table per task: arms x metrics (one column per real cost where a metric has several).
    ``ceiling``: (row label, sentence, metric -> the metric holding its ceiling), one more row."""
    lines = []
    for task in t.tasks(sweep):
        present = [m for m in metrics if t.units(sweep, task, m)]
        if not present:
            continue
        cols = (["online_success"] if with_success and t.units(sweep, task, "online_success") else []) + present
        # a metric measured against several real costs (margin on PushT) gets one column per real cost
        cells = [(m, rc, _with_cost(m, rc, costs)) for m in cols
                 for costs in [_real_costs(t, sweep, task, [m])] for rc in costs]
        several = any(len(_real_costs(t, sweep, task, [m])) > 1 for m in cols)
        rows = []
        for arm in t.arms(sweep, task):
            row = [arm]
            for m, rc, _ in cells:
                c = t.cell(sweep, task, m, arm, real_cost=rc)
                cmp = t.comparison(sweep, task, m, arm, real_cost=rc)
                row.append(f"{_mean_std(c, 1 if m == 'online_success' else 3)} n={c['n']}"
                           + (f" (p={_p(cmp.p_t_holm if cmp.family else cmp.p_t)}{'' if cmp.family else ', expl.'})"
                              if cmp else "") if c else "-")
            rows.append(row)
        if ceiling is not None and rows:
            label, sentence, of = ceiling
            found = [next((c for arm in t.arms(sweep, task) for c in [t.cell(sweep, task, of[m], arm)] if c), None)
                     if m in of else None for m, _, _ in cells]
            if any(found):
                rows.append([label, *[_f(c["mean"], 3) if c else "-" for c in found]])
        said = f"{note} {sentence}" if ceiling is not None and rows and rows[-1][0] == ceiling[0] else note
        if not rows:
            continue
        lines += [f"### {title} ({task})", "",
                  f"{said} {t.notes(sweep, [task], cols)}" + (f" {REAL_COST_NOTE}" if several else ""), "",
                  *_table(["variant", *[label for _, _, label in cells]], rows)]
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
                  t.std_note(sweep, [task], ["online_success"]), "",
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
    def epochs_of(task):  # the references' results have no epoch
        return sorted({k[2] for k in t.samples if k[:2] == (sweep, task) and k[3] == "online_success"
                       and k[2] is not None})

    tasks = [task for task in t.tasks(sweep) if len(epochs_of(task)) > 1]
    if not tasks:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.4), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        epochs = epochs_of(task)
        for ref in t.references(sweep, task):  # floors and ceiling as level lines
            c = t.cell(sweep, task, "online_success", ref, epoch=None)
            if c:
                ax.axhline(c["mean"], linestyle="--", linewidth=1, color="0.4" if ROLES[ref] == "floor" else "0.1",
                           label=_reference_label(ref))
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


def _loss_figure(t: Tables, sweep: str, out: Path) -> Path | None:
    series = defaultdict(list)
    for unit, job in t.model.units:
        if unit.sweep == sweep and job.kind == JobKind.TRAIN and "train" in job.record.get("stages", []):
            stage = t.model.store.stage(job.id, "train")
            if "loss_total" in stage.arrays:
                series[(unit.task, unit.arm)].append(np.asarray(stage.arrays["loss_total"][1], dtype=float))
    if not series:
        return None
    plt = _plt()
    tasks = sorted({k[0] for k in series}, key=task_order)
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.2), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for (tk, arm), curves in sorted(series.items(), key=lambda kv: t.order(kv[0][1])):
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


def _disp_figure(t: Tables, sweep: str, out: Path) -> Path | None:
    points = {}
    for unit, job in t.model.units:
        if (unit.sweep != sweep or job.kind != JobKind.DIAGNOSE
                or "disp_action_spearman" not in job.record.get("stages", [])
                or unit.epoch != t.last_epoch.get((sweep, unit.task)) or (unit.task, unit.arm) in points):
            continue
        stage = t.model.store.stage(job.id, "disp_action_spearman")
        rho = job.record["metrics"]["disp_action_spearman"]["disp_action_spearman"]["value"]
        points[(unit.task, unit.arm)] = (np.asarray(stage.arrays["action_norm"][1], dtype=float),
                                         np.asarray(stage.arrays["latent_displacement"][1], dtype=float), rho)
    if not points:
        return None
    plt = _plt()
    keys = sorted(points, key=lambda k: (task_order(k[0]), t.order(k[1])))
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

UNITS_CSV = "units.csv"


def _shown_path(root) -> str:
    """The store's path as the report names it: relative to the working directory when inside it (a report
    committed from a checkout names ``runs/<sweep>``, not where that checkout lives), else as it is."""
    import os

    text = str(root)
    if "://" in text:
        return text
    rel = os.path.relpath(text)
    return text if rel.startswith("..") else rel


def write_units_csv(store: ResultStore | ReadModel, path: Path, sweeps: list[str]) -> int:
    """The reported sweeps' unit rows (``orchestrator.query.unit_rows``) as CSV; returns the row count."""
    import csv

    from orchestrator.query import COLUMNS, unit_rows

    rows = [r for r in unit_rows(store) if r["sweep"] in sweeps]
    if not rows:
        return 0
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow([*COLUMNS, "unit"])
        for r in rows:
            unit = ";".join(f"{k}={v}" for k, v in r["unit"])
            writer.writerow(["" if r.get(c) is None else r.get(c) for c in COLUMNS] + [unit])
    return len(rows)


def write_report(store: ResultStore | ReadModel, out: str | Path, sweeps: list[str] | None = None) -> Path:
    """Write ``out/report.md`` and its figures; returns the Markdown file's path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model = read(store)
    defs = [s for s in model.sweeps if sweeps is None or s.name in sweeps]
    baseline_of = {s.name: s.baseline for s in defs}
    tables = Tables(model, [s.name for s in defs], baseline_of)
    lines = ["# DA-LeWM sweep report", "", f"Store `{_shown_path(model.store.root)}`, written {now()}.", ""]
    for sdef in defs:
        name, baseline = sdef.name, baseline_of[sdef.name]
        states = defaultdict(int)
        for job in sdef.jobs:
            if job.kind == JobKind.AGGREGATE:
                continue  # the report is being written by that very job
            states[job.record["state"] if job.record else "missing"] += 1
        d = sdef.definition
        lines += [f"## Sweep `{name}`", "", d.get("description", ""), "",
                  f"Jobs: {', '.join(f'{n} {s}' for s, n in sorted(states.items()))}. "
                  + (f"Baseline: `{baseline}`. " if sdef.of_kind(JobKind.TRAIN)
                     else "No trained variant (references and calibration only). ")
                  + f"Preset: `{d.get('preset', '?')}`.", ""]
        sections = (_family_section(tables, name, baseline) + _success_section(tables, name, baseline)
                    + _difficulty_section(tables, name)
                    + _solver_section(tables, name) + _sigreg_section(tables, name)
                    + _spearman_section(tables, name, baseline)
                    + calibration_section(tables, model, name, lambda c: _f(c["mean"], 3, True) if c else "-",
                                          _real_costs)
                    + _support_section(tables, name)
                    + _sensitivity_section(tables, name, "beta", baseline)
                    + _sensitivity_section(tables, name, "alpha", baseline)
                    + _metric_grid(tables, name, tables.probe_metrics(), "Probes against online success",
                                   "Affine ridge probe R² on frozen latents; p: Holm-adjusted where the metric is a primary "
                                   "endpoint, else unadjusted and exploratory (expl.).", True,
                                   ("perfect single-frame encoder (ceiling)",
                                    "The last row is each probe fitted on a perfect single-frame encoder (the state "
                                    "outputs one frame determines) on the same split: the most one frame allows.",
                                    {m: m.replace("probe_r2_", CEILING_PREFIX + "r2_", 1) for m in tables.probe_metrics()}))
                    + probe_outputs_section(model, name, tables.last_epoch, tables.order, task_order)
                    + _metric_grid(tables, name, tables.other_metrics(), "Other diagnostics",
                                   "Every stored diagnostic not in a table above; n counts its units (pairs for a "
                                   "per-pair diagnostic, training seeds for one number per checkpoint); p: "
                                   "Holm-adjusted where the metric is a primary endpoint, else unadjusted and "
                                   "exploratory (expl.).")
                    + _learning_section(tables, name))
        lines += sections or ["No evaluated results yet.", ""]
        figures = [f for f in (_learning_figure(tables, name, out), _loss_figure(tables, name, out),
                               _probe_figure(tables, name, out), _disp_figure(tables, name, out)) if f]
        if figures:
            lines += ["### Figures", ""] + [f"![{f.stem}]({f.name})" for f in figures] + [""]
        errs = [r for r in tables.errors if r.sweep == name]
        if errs:
            lines += ["### Comparisons refused", ""] + [f"- {r.task} {r.metric} epoch {r.epoch}: {r.error}"
                                                          for r in errs] + [""]
    if write_units_csv(model, out / UNITS_CSV, [s.name for s in defs]):
        lines += ["## Unit rows", "", f"The per-unit rows behind the tables are in [{UNITS_CSV}]({UNITS_CSV}) "
                  "(one row per episode, pair or training seed; `unit` names it): what the paired tests pair.", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
