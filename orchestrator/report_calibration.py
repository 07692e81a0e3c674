"""The report's calibration table: every diagnostic of the noisy oracle at each sigma, beside the models.

Why: a diagnostic's value means little until one knows what a model with a known error scores on it.
The noisy oracle (the simulator with N(0, sigma^2) error on its predictions; ``dalewm.planning
.noisy_oracle``) is diagnosed at the sweep's ``diagnostics.calibration`` sigmas on the models' own
pairs and candidates; this table puts its values in columns by sigma, the trained arms' values beside
them, and says per diagnostic whether it responds to sigma at all: the smallest and the largest sigma
are paired unit by unit (two-sided paired t over the pairs) and a diagnostic whose values do not
differ (p >= 0.05, or identical) is flagged. One that does not respond cannot see prediction error
(the probes read the encoder, which the noisy oracle keeps exact).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from dalewm.diagnostics.real_cost import REFERENCE_METRICS
from orchestrator.job_graph import NOISY_ORACLE, DiagnoseJob
from orchestrator.markdown_table import markdown_table
from orchestrator.read_model import ReadModel, reference_arm

RESPONSE_ALPHA = 0.05


def is_reference_metric(metric: str) -> bool:
    """A reference cost's statistic or a probe's ceiling: model-free rows that the calibration leaves out."""
    return metric in REFERENCE_METRICS or metric.startswith("probe_ceiling_")


def calibration_arms(model: ReadModel, sweep: str) -> dict[str, dict[str, float]]:
    """task -> {noisy-oracle arm label: sigma}, sigmas ascending, for the sweep's calibration jobs."""
    out: dict[str, dict[str, float]] = {}
    stored = model.sweep(sweep)
    for job in stored.jobs if stored is not None else ():
        c = job.config
        if isinstance(c, DiagnoseJob) and c.reference == NOISY_ORACLE:
            out.setdefault(c.task, {})[reference_arm(c)] = float(c.sigma)
    return {task: dict(sorted(arms.items(), key=lambda kv: kv[1])) for task, arms in out.items()}


def response(low: dict, high: dict) -> str:
    """Whether a diagnostic's units differ between the smallest and the largest sigma (paired by unit)."""
    common = [k for k in low if k in high and math.isfinite(low[k]) and math.isfinite(high[k])]
    if not common:
        return "-"
    d = np.asarray([high[k] - low[k] for k in common])
    if np.all(np.abs(d) <= 1e-12):
        return "no (identical)"
    if len(common) < 2:
        return "yes (one unit)"
    if np.ptp(d) <= 1e-12:   # every unit moved by the same amount: no spread for a t, but it moved
        return "yes (constant shift)"
    p = float(stats.ttest_rel([high[k] for k in common], [low[k] for k in common]).pvalue)
    return f"yes (p={p:.2g})" if p < RESPONSE_ALPHA else f"no (p={p:.2g})"


def calibration_section(t, model: ReadModel, sweep: str, fmt, real_costs) -> list[str]:
    """One table per task with calibration jobs (``t``: the report's Tables; ``fmt(cell)`` formats a mean;
    ``real_costs(t, sweep, task, metrics)``: the real costs a metric was measured against)."""
    lines = []
    for task, arms in calibration_arms(model, sweep).items():
        metrics = list(dict.fromkeys(k[3] for k in t.samples if k[0] == sweep and k[1] == task and k[2] is None
                                     and any(a in arms for a in t.samples[k]) and not is_reference_metric(k[3])))
        trained = t.arms(sweep, task)
        rows = []
        for m in metrics:
            for rc in real_costs(t, sweep, task, [m]):
                row = [m + (f" ({rc})" if rc not in (None, "paper") else "")]
                units = t.units(sweep, task, m, epoch=None, real_cost=rc)
                row += [fmt(t.cell(sweep, task, m, arm, epoch=None, real_cost=rc)) for arm in arms]
                row += [fmt(t.cell(sweep, task, m, arm, real_cost=rc)) for arm in trained]
                first, last = list(arms)[0], list(arms)[-1]
                row.append(response(units.get(first, {}), units.get(last, {})) if len(arms) > 1 else "-")
                rows.append(row)
        if not rows:
            continue
        sigmas = [f"σ={s:g}" for s in arms.values()]
        lines += [f"### Calibration: the noisy oracle ({task})", "",
                  "Each diagnostic of the noisy oracle (the simulator with Gaussian error of σ, in task-state "
                  "units, on every predicted coordinate; its encoder is exact) on the models' pairs and "
                  "candidates, mean over units; the trained arms beside it at the last epoch. responds: the "
                  "smallest and largest σ paired unit by unit (two-sided paired t; no: the diagnostic does not "
                  "see prediction error).", "",
                  *markdown_table(["diagnostic", *sigmas, *trained, "responds to σ"], rows)]
    return lines
