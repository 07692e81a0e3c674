"""Plan-Real Spearman (paper section 3.2, appendix A): does the latent cost rank random plans as reality does?

For each of 30 held-out (start, goal) pairs, 64 candidates drawn from N(0, I) in z-scored action-block
space (5 blocks) and projected onto the action box (``dalewm.planning.projection``: the model scores
the actions the simulator executes) are scored by the model's latent cost (squared L2 of the last
predicted latent to the goal latent) and by the real cost of the simulator rollout of the same
candidate from the same start state; the per-pair Spearman (average ranks) is averaged over the
defined pairs. One result per real cost of the task (``dalewm.diagnostics.real_cost``), each with the
same statistic for the task's reference costs beside it (PushT: the agent-only ceiling). The scored
population is also what margin and cost_range_ratio summarise, so it is computed once
(``score_population``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dalewm.data.normalization import ActionNormalizer
from dalewm.diagnostics.access import ModelAccess, RealWorld
from dalewm.diagnostics.candidates import random_candidates
from dalewm.diagnostics.config import DiagnosticsConfig
from dalewm.diagnostics.outcomes import submit_outcomes
from dalewm.diagnostics.pairs import PairSet, add_pairs
from dalewm.diagnostics.pipeline import chunks, in_order
from dalewm.diagnostics.ranks import distinct_counts, spearman, tie_groups
from dalewm.diagnostics.real_cost import add_reference_spearman, real_cost_stage
from dalewm.diagnostics.summary import summarize_pairs
from dalewm.envs.real_costs import PAPER
from dalewm.planning.projection import project_blocks
from dalewm.results import PerUnit, StageResult


@dataclass(frozen=True)
class ScoredPopulation:
    """A random candidate population of every pair with its latent and real costs."""

    pairs: PairSet
    candidates: np.ndarray   # (P, N, H, block_dim) float32, projected onto the action box
    latent_cost: np.ndarray  # (P, N) squared latent distance to the goal latent
    real_costs: dict[str, np.ndarray]  # real cost name -> (P, N), ``paper`` first
    reference_costs: dict[str, np.ndarray] = field(default_factory=dict)  # reference cost -> (P, N)

    @property
    def real_cost(self) -> np.ndarray:
        """The paper's real cost (P, N)."""
        return self.real_costs[PAPER]


def score_population(model: ModelAccess, real: RealWorld, normalizer: ActionNormalizer, pairs: PairSet,
                     cfg: DiagnosticsConfig, progress: Callable[[int], None] | None = None) -> ScoredPopulation:
    """Latent and real costs of the seeded random population of every pair; ``progress(pairs done)``."""
    cands = project_blocks(random_candidates(cfg.seed, len(pairs), cfg.candidates, cfg.horizon,
                                             normalizer.block_dim), normalizer)

    def submit(sl: slice):
        def go():
            outcome = submit_outcomes(real, normalizer, pairs.start_state[sl], pairs.goal_state[sl], cands[sl])
            latent = model.latent_costs(pairs.start.take(sl), pairs.goal.take(sl), cands[sl])
            return sl, latent, outcome
        return go

    latent = np.empty(cands.shape[:2])
    real_costs = {name: np.empty(cands.shape[:2]) for name in real.real_costs}
    references = {name: np.empty(cands.shape[:2]) for name in getattr(real, "reference_costs", ())}
    for sl, lat, outcome in in_order(submit(sl) for sl in chunks(len(pairs), cfg.pairs_per_call)):
        latent[sl] = np.asarray(lat.result(), dtype=np.float64)
        res = outcome.result()
        for name in real_costs:
            real_costs[name][sl] = res.costs[name]
        for name in references:
            references[name][sl] = res.reference_costs[name]
        if progress:
            progress(sl.stop)
    return ScoredPopulation(pairs, cands, latent, real_costs, references)


def plan_real_result(pop: ScoredPopulation, cfg: DiagnosticsConfig, real_cost: str = PAPER) -> StageResult:
    """StageResult ``plan_real`` (or ``plan_real.<real_cost>``) against one of the population's real costs."""
    real = pop.real_costs[real_cost]
    rho = spearman(pop.latent_cost, tie_groups(real, cfg.real_tie_tolerance))
    real_distinct = distinct_counts(real, cfg.real_tie_tolerance)
    summary = summarize_pairs(rho, real_distinct, cfg.low_support_below)
    out = real_cost_stage("plan_real", real_cost)
    add_pairs(out, pop.pairs.as_array())
    out.add_array("spearman", ("pair",), rho)
    out.add_array("real_distinct", ("pair",), real_distinct)
    out.add_array("latent_distinct", ("pair",), distinct_counts(pop.latent_cost))
    out.add_array("latent_cost", ("pair", "candidate"), pop.latent_cost)
    out.add_array("real_cost", ("pair", "candidate"), real)
    out.add_metric("plan_real_spearman", summary.mean, summary.defined, PerUnit("spearman"))
    out.attrs.update(summary=summary.to_dict())
    add_reference_spearman(out, "plan_real_spearman", pop.reference_costs, real, cfg)
    return out

