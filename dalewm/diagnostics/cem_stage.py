"""CEM-stage Spearman (paper section 4.4, appendix A): rank agreement along the optimiser's own path.

For each of 15 held-out pairs the CEM-stage solver runs once (``DiagnosticsConfig.solver``:
the paper's CEM 300 samples x 30 iterations, top 30 elites, or any sampling solver, cem, icem or
mppi, the evaluation planned with) with a seed derived from (diagnostic seed, pair index). The latent
costs the solver itself computed are compared with the real costs of rolling out the same candidates
at three stages: random (round 0) and mid (round 15 of 30: half the solver's rounds) on
min(N, max(2E, 64)) = 64 candidates subsampled uniformly (seeded) from the population (N the smaller of
the two rounds' populations: iCEM's decay), and elite, the last round's E cheapest candidates. Every
solver projects its candidates onto the action box before scoring them
(``dalewm.planning.projection``), so the population the model scored is exactly the one rolled out.
One result per real cost of the task (``dalewm.diagnostics.real_cost``), each stage with the task's
reference costs (PushT: agent only) ranked beside the model on the same candidates. The same runs feed
elite_geometry (their predicted final latents and real final task states).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dalewm.data.normalization import ActionNormalizer
from dalewm.diagnostics.access import ModelAccess, RealWorld
from dalewm.diagnostics.candidates import subsample
from dalewm.diagnostics.config import DiagnosticsConfig
from dalewm.diagnostics.outcomes import submit_outcomes
from dalewm.diagnostics.pairs import PairSet, add_pairs
from dalewm.diagnostics.pipeline import chunks, in_order
from dalewm.diagnostics.ranks import distinct_counts, spearman, tie_groups
from dalewm.diagnostics.real_cost import add_reference_spearman, real_cost_stage
from dalewm.diagnostics.summary import summarize_pairs
from dalewm.envs.real_costs import PAPER
from dalewm.planning.icem import ICEMConfig
from dalewm.planning.requests import PlanRequest, PlanResult
from dalewm.results import PerUnit, StageResult

STAGES = ("random", "mid", "elite")


@dataclass(frozen=True)
class CemRuns:
    """Per pair and stage: the candidates' latent costs (from the CEM) and real costs."""

    pairs: PairSet
    plans: list[PlanResult]
    iterations: dict[str, int]          # stage -> solver round (elite: the last one)
    latent_cost: dict[str, np.ndarray]  # stage -> (P, n_stage)
    real_costs: dict[str, dict[str, np.ndarray]]  # real cost name -> stage -> (P, n_stage), ``paper`` first
    elite_task_state: np.ndarray        # (P, E, Dt) real final task states of the final elites
    reference_costs: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # reference -> stage -> (P, n)


def population(solver, round_: int) -> int:
    """Candidates a sampling solver scores per request in ``round_`` (iCEM's populations decay)."""
    return solver.population(round_) if isinstance(solver, ICEMConfig) else solver.samples


def stage_size(cfg: DiagnosticsConfig) -> int:
    """The paper's min(N, max(2E, 64)) with 64 = ``cfg.stage_candidates`` and N the smaller population
    of the random and mid rounds (a CEM's is ``samples`` in every round)."""
    solver = cfg.solver
    n = min(population(solver, 0), population(solver, cfg.resolved_mid_iteration))
    return min(n, max(2 * solver.elites, cfg.stage_candidates))


def request_seed(seed: int, pair: int) -> int:
    return int(np.random.SeedSequence([int(seed), 0xCE5, int(pair)]).generate_state(1, np.uint32)[0])


def plan_requests_for(pairs: PairSet, cfg: DiagnosticsConfig, normalizer: ActionNormalizer,
                      first_pair: int = 0) -> list[PlanRequest]:
    solver = cfg.solver
    snaps = (0, cfg.resolved_mid_iteration)
    return [PlanRequest(pairs.start.take([i]), pairs.goal.take([i]), request_seed(cfg.seed, first_pair + i), solver,
                        snaps, normalizer=normalizer)
            for i in range(len(pairs))]


def _stage_sets(plans: list[PlanResult], first_pair: int, cfg: DiagnosticsConfig):
    """(candidates (P, n, H, Ab), latent costs (P, n)) per stage, stages concatenated along n."""
    k, mid = stage_size(cfg), cfg.resolved_mid_iteration
    cands, costs = [], []
    for j, res in enumerate(plans):
        pair = first_pair + j
        parts_c, parts_l = [], []
        for stage, it in (("cem_random", 0), ("cem_mid", mid)):
            pop, lat = res.snapshots[it]
            idx = subsample(cfg.seed, stage, pair, len(pop), k)
            parts_c.append(pop[idx])
            parts_l.append(lat[idx])
        parts_c.append(res.elites)
        parts_l.append(res.elite_costs)
        cands.append(np.concatenate(parts_c))
        costs.append(np.concatenate(parts_l))
    return np.stack(cands), np.stack(costs).astype(np.float64)


def run_cem_stage(model: ModelAccess, real: RealWorld, normalizer: ActionNormalizer, pairs: PairSet,
                  cfg: DiagnosticsConfig, progress: Callable[[int], None] | None = None) -> CemRuns:
    """Plan every pair with the CEM-stage solver and score its random, mid and elite candidates in reality."""
    k, elites = stage_size(cfg), cfg.solver.elites
    bounds = {"random": slice(0, k), "mid": slice(k, 2 * k), "elite": slice(2 * k, 2 * k + elites)}

    def submit_plan(sl: slice):
        return lambda: (sl, model.plan(plan_requests_for(pairs.take(sl), cfg, normalizer, sl.start)))

    def submit_rollouts(sl: slice, pending_plan):
        def go():
            plans = pending_plan.result()
            cands, latent = _stage_sets(plans, sl.start, cfg)
            return sl, plans, latent, submit_outcomes(real, normalizer, pairs.start_state[sl],
                                                      pairs.goal_state[sl], cands)
        return go

    p = len(pairs)
    latent = np.empty((p, 2 * k + elites))
    real_cost = {name: np.empty_like(latent) for name in real.real_costs}
    references = {name: np.empty_like(latent) for name in getattr(real, "reference_costs", ())}
    elite_states = None
    plans_all: list[PlanResult] = []
    planned = in_order(submit_plan(sl) for sl in chunks(p, cfg.pairs_per_call))
    for sl, plans, lat, outcome in in_order(submit_rollouts(sl, pp) for sl, pp in planned):
        res = outcome.result()
        latent[sl] = lat
        for name in real_cost:
            real_cost[name][sl] = res.costs[name]
        for name in references:
            references[name][sl] = res.reference_costs[name]
        if elite_states is None:
            elite_states = np.empty((p, elites, res.final_task_state.shape[-1]))
        elite_states[sl] = res.final_task_state[:, bounds["elite"]]
        plans_all.extend(plans)
        if progress:
            progress(sl.stop)
    iterations = {"random": 0, "mid": cfg.resolved_mid_iteration, "elite": cfg.solver.rounds - 1}
    return CemRuns(pairs, plans_all, iterations, {s: latent[:, b] for s, b in bounds.items()},
                   {name: {s: cost[:, b] for s, b in bounds.items()} for name, cost in real_cost.items()},
                   elite_states,
                   {name: {s: cost[:, b] for s, b in bounds.items()} for name, cost in references.items()})


def cem_stage_result(runs: CemRuns, cfg: DiagnosticsConfig, real_cost: str = PAPER) -> StageResult:
    """StageResult ``cem_stage`` (or ``cem_stage.<real_cost>``) against one of the runs' real costs."""
    real = runs.real_costs[real_cost]
    out = real_cost_stage("cem_stage", real_cost)
    add_pairs(out, runs.pairs.as_array())
    tol = cfg.real_tie_tolerance
    rho = np.stack([spearman(runs.latent_cost[s], tie_groups(real[s], tol)) for s in STAGES], 1)
    distinct = np.stack([distinct_counts(real[s], tol) for s in STAGES], 1)
    out.add_array("spearman", ("pair", "stage"), rho)
    out.add_array("real_distinct", ("pair", "stage"), distinct)
    summaries = {}
    for j, stage in enumerate(STAGES):
        out.add_array(f"latent_cost_{stage}", ("pair", f"{stage}_candidate"), runs.latent_cost[stage])
        out.add_array(f"real_cost_{stage}", ("pair", f"{stage}_candidate"), real[stage])
        summary = summarize_pairs(rho[:, j], distinct[:, j], cfg.low_support_below)
        summaries[stage] = summary.to_dict()
        out.add_metric(f"cem_stage_spearman_{stage}", summary.mean, summary.defined,
                       PerUnit("spearman", {"stage": stage}))
        add_reference_spearman(out, f"cem_stage_spearman_{stage}",
                               {name: costs[stage] for name, costs in runs.reference_costs.items()}, real[stage], cfg,
                               suffix=f"_{stage}")
    out.attrs.update(stages=list(STAGES), stage_iterations=runs.iterations, summary=summaries,
                     solver=cfg.solver.to_dict(), stage_candidates=stage_size(cfg),
                     request_seeds=[request_seed(cfg.seed, i) for i in range(len(runs.pairs))])
    return out
