"""What every planning solver shares: the cost it sees, the result it returns, the settings every solver
has, and the sampling kit of the population solvers (cem, icem, mppi; the gradient solver's restarts too):
per-request generators (``request_generators``), unit noise (``gaussian_noise``), a population drawn around
the mean with the mean and the goal plan in it (``sample_candidates``), scoring with NaN ranked last
(``score``), the cheapest candidates by a stable sort (``cheapest``) and the projected plan
(``projected_plan``). Each solver keeps only its own update of the proposal.

A solver (``dalewm.planning.solvers`` lists them) is a function
``solve(cost, seeds, block_dim, cfg, *, snapshot_iters=(), device, project=None, init_mean=None,
goal_block=None) -> SolverResult``. It sees only ``cost(candidates (R, S, H, block_dim)) -> (R, S)``
(lower is better), so any world model, or any cost at all, can be planned with; a gradient solver needs
that cost to be differentiable. Request r draws all its randomness from its own ``torch.Generator``
seeded with ``seeds[r]`` (on the CPU, in float32) and every step is row-wise with stable sorts, so a
request's plan depends only on its seed and its own candidates' costs, never on the batch it shares.
``project`` maps candidates onto the executable action box before they are scored; ``init_mean``
(R, H, block_dim) is the proposal's starting mean (a warm start; zeros by default). Snapshots hold the
population scored in the asked rounds (0-based), so the CEM-stage diagnostics work for every sampling
solver.

Goal-head start (``goal_start``): ``goal_block`` (R, block_dim) is a guess of the first block toward the
goal, the DA-LeWM goal-action head's h_goal([z_t, z_g]) (``dalewm.planning.model_cost.goal_blocks``),
already in the solver's z-scored block units and projected onto the action box. The goal plan repeats
it over the horizon (``goal_plan``); it is the initial mean where no ``init_mean`` is given (a warm start
keeps its mean: it is the result of a whole solve), and it replaces the last sample of every round (a
sampling solver; in iCEM the last fresh one, before the elites it keeps) or the last restart (the
gradient solver), so the head's guess is scored in every round and survives wherever it is cheap. With
``goal_start`` off nothing of this runs: the solvers draw and score exactly what they did before.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import torch

from dalewm.planning.solver_configs import SolverSettings

CostFn = Callable[[torch.Tensor], torch.Tensor]
"""cost(candidates (R, S, H, block_dim) float32) -> (R, S) costs; lower is better."""


@dataclass
class SolverResult:
    """Outcome of one batched solve over R requests (tensors on the solver's device)."""

    plan: torch.Tensor          # (R, H, block_dim) the plan (projected when the solver projects)
    elites: torch.Tensor        # (R, E, H, block_dim) the cheapest candidates of the last round, cheapest first
    elite_costs: torch.Tensor   # (R, E) their costs
    snapshots: dict[int, tuple[torch.Tensor, torch.Tensor]] = field(default_factory=dict)
    """round -> (candidates (R, S, H, block_dim), costs (R, S)): the population scored then."""


def check_snapshot_rounds(snapshot_iters: Sequence[int], rounds: int) -> tuple[int, ...]:
    """The asked snapshot rounds, sorted and unique; ValueError for one outside 0..rounds-1."""
    iters = tuple(sorted({int(i) for i in snapshot_iters}))
    bad = [i for i in iters if not 0 <= i < rounds]
    if bad:
        raise ValueError(f"snapshot iterations {bad} outside 0..{rounds - 1}")
    return iters


def goal_plan(goal_block: torch.Tensor, horizon: int) -> torch.Tensor:
    """(R, H, block_dim): the goal head's block (R, block_dim) repeated over the horizon.

    Why repeated rather than followed by zeros: the cost sees only the latent after the last block, and a
    zero block is the data's mean action (on TwoRoom, about standing still), so [g, 0, ...] moves one block
    toward the goal and stops, while [g, g, ...] keeps the head's direction over the whole horizon, as the
    demonstrations do between a start and a goal 5-15 raw steps ahead (the head's training targets); the
    head is not asked about later blocks because that needs the latents it would reach.
    """
    return goal_block[:, None, :].expand(-1, horizon, -1).contiguous()


def goal_candidate(cfg: SolverSettings, goal_block: torch.Tensor | None, shape: tuple[int, int, int],
                   device: torch.device) -> torch.Tensor | None:
    """The goal plan (R, H, block_dim) float32 on ``device`` when ``cfg.goal_start``, else None; ValueError
    when ``goal_block`` is missing for a goal start, given without one, or of the wrong shape."""
    if not cfg.goal_start:
        if goal_block is not None:
            raise ValueError(f"{type(cfg).__name__}: a goal_block was given but goal_start is off")
        return None
    if goal_block is None:
        raise ValueError(f"{type(cfg).__name__}.goal_start needs the goal-action head's block (goal_block); "
                         f"none was given")
    if tuple(goal_block.shape) != (shape[0], shape[2]):
        raise ValueError(f"goal_block has shape {tuple(goal_block.shape)}, expected {(shape[0], shape[2])}")
    return goal_plan(goal_block.detach().to(device=device, dtype=torch.float32), shape[1])


def start_mean(init_mean: torch.Tensor | None, shape: tuple[int, int, int], device: torch.device,
               goal: torch.Tensor | None = None) -> torch.Tensor:
    """The initial proposal mean (R, H, block_dim) float32: ``init_mean`` (a warm start), else the goal
    plan ``goal`` (a goal-head start), else zeros."""
    if init_mean is None:
        if goal is not None:
            return goal.clone()
        return torch.zeros(shape, dtype=torch.float32, device=device)
    if tuple(init_mean.shape) != shape:
        raise ValueError(f"init_mean has shape {tuple(init_mean.shape)}, expected {shape}")
    return init_mean.detach().to(device=device, dtype=torch.float32)


@functools.lru_cache(maxsize=64)
def _colouring(horizon: int, beta: float) -> torch.Tensor:
    """(H, H) float32 filter C: C @ white noise (..., H, D) has power ~ 1/f**beta along H and unit variance.

    The filter scales each frequency bin of the real FFT by f**(-beta / 2) (the DC bin gets the lowest
    frequency's gain), normalised so each output entry has variance 1; C is that filter applied to the
    unit impulses (a circulant matrix, so the noise is periodic over the horizon, as with irfft sampling).
    Cached: callers only read it.
    """
    f = torch.fft.rfftfreq(horizon, dtype=torch.float64)
    f[0] = 1.0 / horizon
    gain = f ** (-beta / 2)
    bins = torch.full_like(gain, 2.0)                   # each bin counts twice in the full spectrum ...
    bins[0] = 1.0                                       # ... but DC
    if horizon % 2 == 0:
        bins[-1] = 1.0                                  # ... and Nyquist
    gain = gain / torch.sqrt((bins * gain ** 2).sum() / horizon)
    impulses = torch.eye(horizon, dtype=torch.float64)
    return torch.fft.irfft(torch.fft.rfft(impulses, dim=0) * gain[:, None], n=horizon, dim=0).to(torch.float32)


def gaussian_noise(generators: list[torch.Generator], count: int, horizon: int, dim: int, device: torch.device,
                   beta: float = 0.0) -> torch.Tensor:
    """(R, count, horizon, dim) unit-variance noise, request r drawn from ``generators[r]`` on the CPU in float32.

    beta 0 (or horizon 1) is white N(0, I), the draws of ``cem``; beta > 0 colours each (candidate, dim)
    sequence along the horizon to power ~ 1/f**beta.
    """
    white = [torch.randn((count, horizon, dim), generator=g, dtype=torch.float32) for g in generators]
    if beta != 0 and horizon > 1:
        colouring = _colouring(horizon, beta)
        white = [colouring @ eps for eps in white]
    return torch.stack(white).to(device, non_blocking=True)


def request_generators(seeds: Sequence[int], solver: str) -> list[torch.Generator]:
    """One CPU generator per request, seeded with its seed; ValueError for an empty batch."""
    if len(seeds) == 0:
        raise ValueError(f"{solver} needs at least one request")
    return [torch.Generator().manual_seed(int(seed)) for seed in seeds]


def sample_candidates(mean: torch.Tensor, std: torch.Tensor | float, eps: torch.Tensor, *, keep_mean: bool,
                      goal: torch.Tensor | None) -> torch.Tensor:
    """A round's drawn population (R, S, H, block_dim): mean + std * eps around the mean (R, H, block_dim),
    with std (R, H, block_dim) or one number; its first candidate is the mean itself when ``keep_mean`` and
    its last the goal plan when ``goal`` is given (a goal-head start), so both are scored every round."""
    scale = std[:, None] if isinstance(std, torch.Tensor) else std
    candidates = mean[:, None] + scale * eps
    if keep_mean:
        candidates[:, 0] = mean
    if goal is not None:
        candidates[:, -1] = goal
    return candidates


def projected_plan(plan: torch.Tensor, project: Callable[[torch.Tensor], torch.Tensor] | None) -> torch.Tensor:
    """A plan (R, H, block_dim) that was never scored (a refit mean) on the executable set of ``project``."""
    return plan if project is None else project(plan[:, None])[:, 0]


def check_cost_shape(costs: torch.Tensor, candidates: torch.Tensor) -> None:
    """ValueError unless ``costs`` is (R, S) for ``candidates`` (R, S, H, block_dim)."""
    if tuple(costs.shape) != tuple(candidates.shape[:2]):
        raise ValueError(f"cost returned shape {tuple(costs.shape)}, expected {tuple(candidates.shape[:2])}")


def score(cost: CostFn, candidates: torch.Tensor) -> torch.Tensor:
    """The detached costs (R, S) of ``candidates``, NaN replaced by +inf so it ranks last (infinities stay)."""
    costs = cost(candidates)
    check_cost_shape(costs, candidates)
    return ranked(costs)


def ranked(costs: torch.Tensor) -> torch.Tensor:
    """Detached costs with NaN as +inf, so it ranks last (infinities stay)."""
    return torch.nan_to_num(costs.detach(), nan=math.inf, posinf=math.inf, neginf=-math.inf)


def cheapest(candidates: torch.Tensor, costs: torch.Tensor, count: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``count`` cheapest candidates (R, count, H, block_dim) and their costs, cheapest first (stable sort)."""
    order = torch.sort(costs, dim=1, stable=True).indices[:, :count]
    return torch.take_along_dim(candidates, order[:, :, None, None], dim=1), torch.take_along_dim(costs, order, dim=1)
