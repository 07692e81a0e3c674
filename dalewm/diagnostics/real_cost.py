"""Which diagnostics are measured against a real cost, and how their results are named per real cost.

Why: on PushT the paper's real cost (unweighted 7-D L2, ``paper``) is mostly agent velocity and barely
sees the block's angle, so Plan-Real, CEM-stage and margin are also measured against the pose cost
(``pose``; ``dalewm.envs.real_costs``). Each (diagnostic, real cost) is its own StageResult: the paper's
keeps the diagnostic's name (``plan_real``), another real cost is ``<diagnostic>.<real cost>``
(``plan_real.pose``), and its attrs carry ``real_cost``. Metric names stay the paper's in both, so the
result store, queries and paired tests tell them apart by the ``real_cost`` coordinate, never by name.
cost_range_ratio and elite_geometry use no real cost (latent costs only; real final task states) and
are stored once.
"""

from __future__ import annotations

from dalewm.envs.real_costs import PAPER

REAL_COST_DIAGNOSTICS: tuple[str, ...] = ("plan_real", "cem_stage", "margin")
REAL_COST_METRICS: frozenset[str] = frozenset({
    "plan_real_spearman", "cem_stage_spearman_random", "cem_stage_spearman_mid", "cem_stage_spearman_elite",
    "margin_p", "margin_kappa", "margin_tau_a"})
SEPARATOR = "."


def stage_name(diagnostic: str, real_cost: str = PAPER) -> str:
    """The StageResult name of ``diagnostic`` measured against ``real_cost``."""
    if diagnostic not in REAL_COST_DIAGNOSTICS:
        raise ValueError(f"{diagnostic} is not measured against a real cost")
    return diagnostic if real_cost == PAPER else f"{diagnostic}{SEPARATOR}{real_cost}"


def parse_stage(stage: str) -> tuple[str, str | None]:
    """(diagnostic, real cost) of a stage name; real cost None for a stage that has none."""
    base, sep, real_cost = stage.partition(SEPARATOR)
    if base in REAL_COST_DIAGNOSTICS:
        return base, (real_cost if sep else PAPER)
    return stage, None


def metric_real_cost(metric: str, real_cost: str | None = None) -> str | None:
    """The real cost a row of ``metric`` is read against: ``real_cost`` or the paper's for a metric that
    has one, None for a metric that has none."""
    if metric not in REAL_COST_METRICS:
        return None
    return real_cost or PAPER
