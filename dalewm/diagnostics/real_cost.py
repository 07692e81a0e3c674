"""Which diagnostics are measured against a real cost, and how their results are named per real cost.

Why: on PushT the paper's real cost (unweighted 7-D L2, ``paper``) is mostly agent velocity and barely
sees the block's angle, so Plan-Real, CEM-stage and margin are also measured against the pose cost
(``pose``; ``dalewm.envs.real_costs``). Each (diagnostic, real cost) is its own StageResult: the paper's
keeps the diagnostic's name (``plan_real``), another real cost is ``<diagnostic>.<real cost>``
(``plan_real.pose``), and its attrs carry ``diagnostic`` and ``real_cost``. Metric names stay the
paper's in both, so the result store, queries and paired tests tell them apart by those attributes
(the job record keeps each stage's ``real_cost``), never by parsing the name.
cost_range_ratio and elite_geometry use no real cost (latent costs only; real final task states) and
are stored once.

Reference costs (PushT: ``agent``, the agent's position alone; ``dalewm.envs.real_costs``) are scored
like a latent cost on the very candidates the model ranked: plan_real and cem_stage store, beside the
model's Spearman against each real cost, the reference's (``plan_real_spearman_agent_only``,
``cem_stage_spearman_<stage>_agent_only``). On PushT random plans mostly move the agent, so a latent
that knows only the agent already ranks them well against ``pose``: a model is read against that ceiling.
"""

from __future__ import annotations

from dalewm.envs.real_costs import AGENT, PAPER
from dalewm.results import PerUnit, StageResult

REAL_COST_DIAGNOSTICS: tuple[str, ...] = ("plan_real", "cem_stage", "margin")
SEPARATOR = "."
RANK_METRICS: tuple[str, ...] = ("plan_real_spearman", "cem_stage_spearman_random", "cem_stage_spearman_mid",
                                 "cem_stage_spearman_elite")
"""The rank statistics that a reference cost is also scored on."""
REFERENCE_COSTS: tuple[str, ...] = (AGENT,)


def reference_metric(metric: str, reference: str) -> str:
    """The name of ``metric`` computed with the reference cost ``reference`` in the latent cost's place."""
    return f"{metric}_{reference}_only"


REFERENCE_METRICS: dict[str, tuple[str, str]] = {reference_metric(m, r): (m, r) for m in RANK_METRICS
                                                 for r in REFERENCE_COSTS}
"""reference metric -> (the model's metric it stands beside, the reference cost)."""
REAL_COST_METRICS: frozenset[str] = frozenset({*RANK_METRICS, "margin_p", "margin_kappa", "margin_tau_a",
                                               *REFERENCE_METRICS})


def real_cost_stage(diagnostic: str, real_cost: str = PAPER) -> StageResult:
    """An empty StageResult of ``diagnostic`` measured against ``real_cost``: named for it, with both as attrs."""
    if diagnostic not in REAL_COST_DIAGNOSTICS:
        raise ValueError(f"{diagnostic} is not measured against a real cost")
    out = StageResult(diagnostic if real_cost == PAPER else f"{diagnostic}{SEPARATOR}{real_cost}")
    out.attrs.update(diagnostic=diagnostic, real_cost=real_cost)
    return out


def diagnostic_of(result: StageResult) -> tuple[str, str | None]:
    """(diagnostic, real cost) of a diagnostic's result; real cost None for one measured without."""
    return result.attrs.get("diagnostic", result.stage), result.attrs.get("real_cost")


def metric_real_cost(metric: str, real_cost: str | None = None) -> str | None:
    """The real cost a row of ``metric`` is read against: ``real_cost`` or the paper's for a metric that
    has one, None for a metric that has none."""
    if metric not in REAL_COST_METRICS:
        return None
    return real_cost or PAPER


def add_reference_spearman(out: StageResult, metric: str, references: dict, real, cfg, suffix: str = "") -> None:
    """Beside ``metric``: the same per-pair Spearman with each reference cost (P, n) in the latent cost's
    place, as array ``<reference>_only_spearman<suffix>`` (pair,) and metric ``reference_metric(metric, reference)``
    (``real``: the real costs (P, n) ranked against; ``cfg``: the DiagnosticsConfig's tie and support rules)."""
    from dalewm.diagnostics.ranks import distinct_counts, spearman, tie_groups   # scipy: not for the CLI's imports
    from dalewm.diagnostics.summary import summarize_pairs

    for name, cost in references.items():
        rho = spearman(cost, tie_groups(real, cfg.real_tie_tolerance))
        summary = summarize_pairs(rho, distinct_counts(real, cfg.real_tie_tolerance), cfg.low_support_below)
        array = f"{name}_only_spearman{suffix}"
        out.add_array(array, ("pair",), rho)
        out.add_metric(reference_metric(metric, name), summary.mean, summary.defined, PerUnit(array))
