"""The diagnostics' names and sizes (paper defaults), in one typed configuration.

Seeds: every random choice of a diagnostic (pairs, candidate populations, CEM seeds, subsamples, the
probe split) derives from ``seed`` alone, never from the model, so variants are compared on identical
pairs and candidates.

The CEM-stage solver: cem_stage and elite_geometry plan with ``solver`` (any sampling solver: cem, icem,
mppi, snapshotted at its first, mid and last round) or, when it is None, with the paper's CEM of
``samples``, ``iterations``, ``elites``, ``var_scale`` and ``horizon``. ``solver`` is left out of
``to_dict`` while it is None, so a configuration without one keeps the identity (job ids) it had before
the field existed.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Discriminator, Field, Tag, model_validator

from dalewm.config import Config
from dalewm.diagnostics.summary import LOW_SUPPORT_BELOW
from dalewm.planning.solver_configs import CEMConfig, ICEMConfig, MPPIConfig

# Real costs this close are one tie: far below any meaningful difference in px (PushT, TwoRoom), rad
# (Reacher) or m (Cube), far above the ~1e-13 jitter a contact solver leaves on an object at rest.
REAL_TIE_TOLERANCE = 1e-9

DIAGNOSTICS: tuple[str, ...] = ("plan_real", "cem_stage", "probes", "cost_range_ratio", "disp_action_spearman",
                                "elite_geometry", "margin")
SOLVER_DIAGNOSTICS: tuple[str, ...] = ("cem_stage", "elite_geometry")
"""The diagnostics whose numbers depend on the CEM-stage solver (they share its runs)."""

SAMPLING_SOLVERS: dict[str, type] = {"cem": CEMConfig, "icem": ICEMConfig, "mppi": MPPIConfig}
"""The solvers whose rounds score a population (what cem_stage ranks): kind -> configuration type."""


def _sampling_kind(value) -> str:
    """A solver configuration's kind (a mapping without one is the paper's CEM, as in ``evaluate.solver``)."""
    return value.get("kind", "cem") if isinstance(value, dict) else getattr(value, "kind", "cem")


SamplingSolverConfig = Annotated[Annotated[CEMConfig, Tag("cem")] | Annotated[ICEMConfig, Tag("icem")]
                                 | Annotated[MPPIConfig, Tag("mppi")], Discriminator(_sampling_kind)]
"""A sampling solver's configuration; ``kind`` says which (none: cem)."""


def is_sampling(solver) -> bool:
    """Whether ``solver`` (a solver configuration) scores a population each round (cem, icem, mppi)."""
    return isinstance(solver, tuple(SAMPLING_SOLVERS.values()))


# the sizes of the paper's CEM-stage CEM: with ``solver`` set they must keep their defaults
_CEM_SIZES = ("samples", "iterations", "elites", "var_scale")


class DiagnosticsConfig(Config):
    """Sizes and seed of the offline diagnostics; the defaults are the paper's."""

    seed: int = 0
    """Diagnostic seed: pair selection, candidate populations, CEM request seeds, subsamples, probe split."""
    plan_real_pairs: int = 30
    """Held-out (start, goal) pairs of plan_real (also used by margin and cost_range_ratio)."""
    candidates: int = 64
    """Random candidates per plan_real pair, N(0, I) in z-scored action-block space."""
    horizon: int = 5
    """Horizon in action blocks (5 raw actions each) of plan_real's candidates, and of the CEM when
    ``solver`` is None: 25 raw actions per candidate."""
    cem_pairs: int = 15
    """Held-out pairs of cem_stage (also used by elite_geometry)."""
    samples: int = 300
    """CEM samples per iteration (the CEM-stage CEM when ``solver`` is None)."""
    iterations: int = 30
    """CEM iterations (when ``solver`` is None)."""
    elites: int = 30
    """CEM elites (top-k refit and the elite-stage set; when ``solver`` is None)."""
    var_scale: float = 1.0
    """Initial proposal std of the CEM in z-scored action space (when ``solver`` is None)."""
    solver: SamplingSolverConfig | None = Field(None, exclude_if=lambda value: value is None)
    """The sampling solver (cem, icem or mppi, with its own sizes) cem_stage and elite_geometry plan with;
    None: the CEM of samples, iterations, elites, var_scale and horizon (the paper's 300 x 30)."""
    mid_iteration: int | None = None
    """Round of the mid stage (None: half the CEM-stage solver's rounds, the paper's 15 of 30)."""
    stage_candidates: int = 64
    """Candidates subsampled from the population at the random and mid stages (paper: min(N, max(2E, 64)) = 64)."""
    low_support_below: int = LOW_SUPPORT_BELOW
    """A pair whose real costs take fewer distinct values than this is counted as low support."""
    real_tie_tolerance: float = REAL_TIE_TOLERANCE
    """Real costs at most this far apart (task cost units: px, rad, m) are one tie (solver jitter)."""
    probe_max_transitions: int = 20_000
    """Cap on held-out transitions for the probes (a seeded subsample beyond it)."""
    probe_test_fraction: float = 0.2
    """Fraction of held-out episodes that form the probes' test split."""
    probe_l2: float = 1e-4
    """Ridge penalty of the probes (on the coefficients, not the intercept)."""
    disp_max_transitions: int = 38_400
    """Cap on held-out transitions for disp_action_spearman (the paper used 38,400)."""
    pairs_per_call: int = 5
    """Pairs per model / simulator call: smaller gives finer progress and more overlap, larger fewer calls."""

    @model_validator(mode="after")
    def _check(self) -> "DiagnosticsConfig":
        for name in ("plan_real_pairs", "candidates", "horizon", "cem_pairs", "samples", "iterations", "elites",
                     "stage_candidates", "low_support_below", "probe_max_transitions", "disp_max_transitions",
                     "pairs_per_call"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"DiagnosticsConfig.{name} must be positive, got {getattr(self, name)}")
        for name in ("candidates", "stage_candidates", "elites"):
            if getattr(self, name) < 2:
                raise ValueError(f"{name}: rank statistics need at least 2, got {getattr(self, name)}")
        if self.elites > self.samples:
            raise ValueError(f"elites: {self.elites} cannot exceed samples ({self.samples})")
        if self.solver is not None:
            for name in _CEM_SIZES:
                if getattr(self, name) != type(self).model_fields[name].default:
                    raise ValueError(f"{name}: sizes the CEM used when solver is None; {self.solver.kind} plans "
                                     f"with its own (set {name} on the solver)")
        if self.var_scale <= 0:
            raise ValueError(f"var_scale must be positive, got {self.var_scale}")
        if not 0.0 < self.probe_test_fraction < 1.0:
            raise ValueError(f"probe_test_fraction must be in (0, 1), got {self.probe_test_fraction}")
        if self.real_tie_tolerance < 0:
            raise ValueError(f"real_tie_tolerance must be >= 0, got {self.real_tie_tolerance}")
        if self.probe_l2 < 0:
            raise ValueError(f"probe_l2 must be >= 0, got {self.probe_l2}")
        rounds = self.cem_stage_solver.rounds
        if not 0 <= self.resolved_mid_iteration < rounds:
            raise ValueError(f"mid_iteration must be in [0, {rounds}), got {self.mid_iteration}")
        return self

    @property
    def cem_stage_solver(self):
        """The sampling solver cem_stage and elite_geometry plan with: ``solver``, else the paper's CEM of
        samples, iterations, elites, var_scale and horizon (one plan per pair: its receding horizon is moot)."""
        if self.solver is not None:
            return self.solver
        return CEMConfig(samples=self.samples, iterations=self.iterations, elites=self.elites,
                         var_scale=self.var_scale, horizon=self.horizon, receding_horizon=self.horizon)

    @property
    def resolved_mid_iteration(self) -> int:
        return self.cem_stage_solver.rounds // 2 if self.mid_iteration is None else int(self.mid_iteration)
