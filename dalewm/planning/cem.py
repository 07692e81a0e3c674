"""Batched cross-entropy method in z-scored action-block space (SPEC section 7, paper appendix A).

The solver sees only ``cost(candidates (R, S, H, block_dim)) -> (R, S)``, so any world model (or any
cost at all) can be planned with; ``dalewm.planning.model_cost`` builds that cost from a WorldModel.

Per request r and iteration: sample S candidates mean_r + std_r * eps (eps ~ N(0, I)), score them,
keep the E cheapest (the elites) and refit mean_r and std_r to the elites. The proposal starts at
mean 0 and std ``var_scale``. As in stable-worldmodel's CEMSolver (the solver LeWM and the paper
used), the first candidate of every iteration is the current mean itself and std is the unbiased
standard deviation of the elites. The plan is the final mean.

Executable candidates: with ``project`` (``dalewm.planning.projection.projector``) every sampled
candidate is projected onto the action box before it is scored, and the proposal is refit on the
projected elites; snapshots and elites hold projected candidates and the plan is the projected final
mean. So the cost only ever sees actions that can be executed exactly as scored. Without ``project``
the solver is the plain CEM (any cost at all).

Batch invariance: every request draws its noise from its own ``torch.Generator`` seeded with its
seed (on the CPU, in float32, whatever the device), elites are chosen by a stable sort (ties go to
the lower candidate index) and every step is row-wise, so a request's plan depends only on its
seed and on the costs of its own candidates, never on which other requests share the batch.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import torch
from pydantic import model_validator

from dalewm.config import Config

CostFn = Callable[[torch.Tensor], torch.Tensor]
"""cost(candidates (R, S, H, block_dim) float32) -> (R, S) costs; lower is better."""


class CEMConfig(Config):
    """Sizes of one CEM plan; the defaults are the paper's online configuration."""

    samples: int = 300
    """Candidates sampled per request and iteration (N)."""
    iterations: int = 30
    """Sample / score / refit rounds (K)."""
    elites: int = 30
    """Cheapest candidates kept per iteration to refit the proposal (E)."""
    var_scale: float = 1.0
    """Initial proposal standard deviation in z-scored units (stable-worldmodel's ``var_scale``)."""
    horizon: int = 5
    """Action blocks per candidate (H); a block is 5 raw actions."""
    receding_horizon: int = 5
    """Blocks of the plan executed before replanning (MPC stride; 5 blocks = 25 raw actions)."""
    keep_mean: bool = True
    """Replace the first sample of every iteration by the current mean (stable-worldmodel does)."""

    @model_validator(mode="after")
    def _check(self) -> "CEMConfig":
        for name in ("samples", "iterations", "elites", "horizon", "receding_horizon"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"CEMConfig.{name} must be a positive integer, got {value!r}")
        if self.elites < 2:
            raise ValueError(f"CEMConfig.elites must be at least 2 (std of the elites), got {self.elites}")
        if self.elites > self.samples:
            raise ValueError(f"CEMConfig.elites ({self.elites}) exceeds samples ({self.samples})")
        if self.receding_horizon > self.horizon:
            raise ValueError(f"CEMConfig.receding_horizon ({self.receding_horizon}) exceeds horizon ({self.horizon})")
        if not float(self.var_scale) > 0 or self.var_scale == float("inf"):
            raise ValueError(f"CEMConfig.var_scale must be a positive finite number, got {self.var_scale!r}")
        return self


@dataclass
class CEMResult:
    """Outcome of one batched CEM run over R requests (tensors on the solver's device)."""

    plan: torch.Tensor          # (R, H, block_dim) the final mean
    elites: torch.Tensor        # (R, E, H, block_dim) the last iteration's elites, cheapest first
    elite_costs: torch.Tensor   # (R, E) their costs
    snapshots: dict[int, tuple[torch.Tensor, torch.Tensor]] = field(default_factory=dict)
    """iteration -> (candidates (R, S, H, block_dim), costs (R, S)): the population sampled then."""


def check_snapshot_iters(snapshot_iters: Sequence[int], cfg: CEMConfig) -> tuple[int, ...]:
    iters = tuple(sorted({int(i) for i in snapshot_iters}))
    bad = [i for i in iters if not 0 <= i < cfg.iterations]
    if bad:
        raise ValueError(f"snapshot iterations {bad} outside 0..{cfg.iterations - 1}")
    return iters


def _noise(generators: list[torch.Generator], shape: tuple[int, ...], device: torch.device) -> torch.Tensor:
    eps = torch.stack([torch.randn(shape, generator=g, dtype=torch.float32) for g in generators])
    return eps.to(device, non_blocking=True)


def cem(cost: CostFn, seeds: Sequence[int], block_dim: int, cfg: CEMConfig, *,
        snapshot_iters: Sequence[int] = (), device: torch.device | str = "cpu",
        project: Callable[[torch.Tensor], torch.Tensor] | None = None) -> CEMResult:
    """Minimise ``cost`` for ``len(seeds)`` requests at once; request r samples from ``seeds[r]``.

    NaN costs rank last (as +inf). Snapshots hold copies of the population of the asked iterations
    (0-based; the cheapest candidates of the last one are the returned elites). ``project`` maps the
    candidates (R, S, H, block_dim) onto the executable set before they are scored (module doc).
    """
    if len(seeds) == 0:
        raise ValueError("cem needs at least one request")
    device = torch.device(device)
    iters = set(check_snapshot_iters(snapshot_iters, cfg))
    r, s, e, h = len(seeds), cfg.samples, cfg.elites, cfg.horizon
    generators = [torch.Generator().manual_seed(int(seed)) for seed in seeds]
    mean = torch.zeros(r, h, block_dim, dtype=torch.float32, device=device)
    std = torch.full((r, h, block_dim), float(cfg.var_scale), dtype=torch.float32, device=device)
    snapshots: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
    elites = elite_costs = None
    for it in range(cfg.iterations):
        candidates = mean[:, None] + std[:, None] * _noise(generators, (s, h, block_dim), device)
        if cfg.keep_mean:
            candidates[:, 0] = mean
        if project is not None:
            candidates = project(candidates)
        costs = cost(candidates)
        if tuple(costs.shape) != (r, s):
            raise ValueError(f"cost returned shape {tuple(costs.shape)}, expected {(r, s)}")
        costs = torch.nan_to_num(costs.detach(), nan=float("inf"))
        if it in iters:
            snapshots[it] = (candidates.clone(), costs.clone())
        order = torch.sort(costs, dim=1, stable=True).indices[:, :e]
        elites = torch.take_along_dim(candidates, order[:, :, None, None], dim=1)
        elite_costs = torch.take_along_dim(costs, order, dim=1)
        mean = elites.mean(dim=1)
        std = elites.std(dim=1)
    if project is not None:
        mean = project(mean[:, None])[:, 0]
    return CEMResult(plan=mean, elites=elites, elite_costs=elite_costs, snapshots=snapshots)
