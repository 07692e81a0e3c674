"""Improved cross-entropy method (iCEM) in z-scored action-block space.

Pinneri et al. 2020, "Sample-efficient Cross-Entropy Method for Real-time Planning" (CoRL): CEM as
in ``dalewm.planning.cem`` wastes most of its samples, so iCEM changes it where the samples are lost.

- Coloured noise: white noise explores the horizon with jittery, high-frequency candidates that
  undo themselves. iCEM draws noise with power ~ 1/f**beta along the horizon (``noise_beta``; 0 is
  white, larger is smoother), made by shaping white Gaussian noise in the frequency domain (one fixed
  linear filter along the horizon) and scaled to unit variance per entry, so it drops in where CEM's
  N(0, I) draws go.
- Population decay: later iterations sample from an already narrow proposal, so iteration i samples
  max(2 * elites, int(samples * population_decay**-i)) candidates instead of ``samples``.
- Keeping elites: a fraction of the previous iteration's elites joins the next population (they are
  scored again, so ``candidates_per_plan`` counts them). At iteration 0 the same slots hold the
  caller's ``init_elites`` (the last MPC step's elites, shifted by the executed blocks:
  ``dalewm.planning.mpc.shifted_elites``, on with ``shift_elites``) and, where there are fewer of
  those, more fresh samples: every plan scores the same number of candidates, carried elites or not.
  Shifted elites are shorter than the horizon; their missing last blocks are drawn from iteration 0's
  proposal (mean + std x the same coloured noise, one draw per carried elite before the fresh samples),
  as the paper fills the end of each shifted elite with a new sample.
- Momentum: mean and std move to ``momentum * old + (1 - momentum) * fit(elites)``.
- Best action: the plan is the cheapest candidate of the last iteration (already scored, and already
  projected when ``project`` is given), not the never-scored mean. The mean competes as a candidate:
  the paper adds it at the last iteration only; here (``keep_mean``) it replaces the first sample of
  every iteration, as in ``cem``, for simplicity.
- Goal-head start (``goal_start``, ``dalewm.planning.solver``): the goal plan is the initial mean
  (unless a warm start gives one) and the last fresh sample of every iteration.

The conventions are ``cem``'s: candidates (R, S, H, block_dim) float32, NaN costs rank last, every
candidate is projected before it is scored when ``project`` is given, and request r draws all its
noise from its own generator seeded with ``seeds[r]`` (on the CPU, float32) with row-wise steps and
stable sorts, so a request's plan never depends on the other requests of its batch. Since the
population shrinks, each snapshot holds its iteration's actual population.

"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from dalewm.planning.solver import (CostFn, SolverResult, cheapest, check_snapshot_rounds, gaussian_noise,
                                    goal_candidate, request_generators, sample_candidates, score, start_mean)
from dalewm.planning.solver_configs import ICEMConfig


def icem(cost: CostFn, seeds: Sequence[int], block_dim: int, cfg: ICEMConfig, *,
         snapshot_iters: Sequence[int] = (), device: torch.device | str = "cpu",
         project: Callable[[torch.Tensor], torch.Tensor] | None = None,
         init_mean: torch.Tensor | None = None, init_elites: torch.Tensor | None = None,
         goal_block: torch.Tensor | None = None) -> SolverResult:
    """Minimise ``cost`` for ``len(seeds)`` requests at once with iCEM; request r samples from ``seeds[r]``.

    ``init_mean`` (R, H, block_dim) is the initial proposal mean (None: zeros, or the goal plan of a goal
    start from ``goal_block`` (R, block_dim)). ``init_elites`` (R, K, H', block_dim), 1 <= H' <= H,
    cheapest first, are elites carried from the previous MPC step, already shifted by the caller; the
    first ``cfg.kept_elites`` of them join iteration 0's population, blocks H'.. drawn from iteration 0's
    proposal (module doc). The plan is the cheapest candidate of the last iteration; snapshots hold
    copies of the populations of the asked iterations.
    """
    generators = request_generators(seeds, "icem")
    device = torch.device(device)
    iters = set(check_snapshot_rounds(snapshot_iters, cfg.iterations))
    r, h = len(seeds), cfg.horizon
    goal = goal_candidate(cfg, goal_block, (r, h, block_dim), device)
    mean = start_mean(init_mean, (r, h, block_dim), device, goal)
    std = torch.full((r, h, block_dim), float(cfg.var_scale), dtype=torch.float32, device=device)
    if init_elites is None:
        carried = torch.zeros(r, 0, h, block_dim, dtype=torch.float32, device=device)
    elif (init_elites.dim() != 4 or (init_elites.shape[0], init_elites.shape[3]) != (r, block_dim)
          or not 1 <= init_elites.shape[2] <= h):
        raise ValueError(f"init_elites has shape {tuple(init_elites.shape)}, expected {(r, 'K', f'1..{h}', block_dim)}")
    else:
        carried = init_elites[:, :cfg.kept_elites].detach().to(device=device, dtype=torch.float32)
        kept = carried.shape[2]
        if kept < h:  # the shifted-out end: new samples of iteration 0's proposal
            eps = gaussian_noise(generators, carried.shape[1], h, block_dim, device, cfg.noise_beta)
            tail = (mean[:, None] + std[:, None] * eps)[:, :, kept:]
            carried = torch.cat([carried, tail], dim=2)
    snapshots: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
    elites = elite_costs = None
    for it in range(cfg.iterations):
        fresh = cfg.population(it) - carried.shape[1]
        eps = gaussian_noise(generators, fresh, h, block_dim, device, cfg.noise_beta)
        candidates = torch.cat([sample_candidates(mean, std, eps, keep_mean=cfg.keep_mean, goal=goal), carried], dim=1)
        if project is not None:
            candidates = project(candidates)
        costs = score(cost, candidates)
        if it in iters:
            snapshots[it] = (candidates.clone(), costs.clone())
        elites, elite_costs = cheapest(candidates, costs, cfg.elites)
        mean = cfg.momentum * mean + (1 - cfg.momentum) * elites.mean(dim=1)
        std = cfg.momentum * std + (1 - cfg.momentum) * elites.std(dim=1)
        carried = elites[:, :cfg.kept_elites]
    return SolverResult(plan=elites[:, 0], elites=elites, elite_costs=elite_costs, snapshots=snapshots)
