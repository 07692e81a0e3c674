"""The diagnostics' names and sizes (paper defaults), in one typed configuration.

Seeds: every random choice of a diagnostic (pairs, candidate populations, CEM seeds, subsamples, the
probe split) derives from ``seed`` alone, never from the model, so variants are compared on identical
pairs and candidates.

The CEM-stage solver: cem_stage and elite_geometry plan with ``solver``, one sampling solver's own
configuration (``CEMConfig``, ``ICEMConfig`` or ``MPPIConfig``, the types evaluation plans with;
``dalewm.planning.solvers`` says which solvers sample), snapshotted at its first, mid and last round; the
default is the paper's CEM 300 x 30. Its horizon is also that of plan_real's random candidates, so every
diagnostic of a model reads plans of the same length.
"""

from __future__ import annotations

from pydantic import Field, model_validator

from dalewm.config import Config
from dalewm.diagnostics.summary import LOW_SUPPORT_BELOW
from dalewm.planning.solver_configs import CEMConfig
from dalewm.planning.solvers import SamplingSolverConfig

# Real costs this close are one tie: far below any meaningful difference in px (PushT, TwoRoom), rad
# (Reacher) or m (Cube), far above the ~1e-13 jitter a contact solver leaves on an object at rest.
REAL_TIE_TOLERANCE = 1e-9

DIAGNOSTICS: tuple[str, ...] = ("plan_real", "cem_stage", "probes", "cost_range_ratio", "disp_action_spearman",
                                "elite_geometry", "margin")
SOLVER_DIAGNOSTICS: tuple[str, ...] = ("cem_stage", "elite_geometry")
"""The diagnostics whose numbers depend on the CEM-stage solver (they share its runs)."""


class DiagnosticsConfig(Config):
    """Sizes and seed of the offline diagnostics; the defaults are the paper's."""

    seed: int = 0
    """Diagnostic seed: pair selection, candidate populations, CEM request seeds, subsamples, probe split."""
    plan_real_pairs: int = 30
    """Held-out (start, goal) pairs of plan_real (also used by margin and cost_range_ratio)."""
    candidates: int = 64
    """Random candidates per plan_real pair, N(0, I) in z-scored action-block space."""
    cem_pairs: int = 15
    """Held-out pairs of cem_stage (also used by elite_geometry)."""
    solver: SamplingSolverConfig = Field(default_factory=CEMConfig)
    """The sampling solver cem_stage and elite_geometry plan with, one plan per pair: {kind: cem | icem | mppi,
    ...its fields} (dalewm.planning.solvers); its horizon is also plan_real's. The default is the paper's CEM
    300 x 30."""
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
        for name in ("plan_real_pairs", "candidates", "cem_pairs", "stage_candidates", "low_support_below",
                     "probe_max_transitions", "disp_max_transitions", "pairs_per_call"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"DiagnosticsConfig.{name} must be positive, got {getattr(self, name)}")
        for name in ("candidates", "stage_candidates"):
            if getattr(self, name) < 2:
                raise ValueError(f"{name}: rank statistics need at least 2, got {getattr(self, name)}")
        if self.solver.elites < 2:
            raise ValueError(f"solver: rank statistics need at least 2 elites, got {self.solver.elites}")
        if not 0.0 < self.probe_test_fraction < 1.0:
            raise ValueError(f"probe_test_fraction must be in (0, 1), got {self.probe_test_fraction}")
        if self.real_tie_tolerance < 0:
            raise ValueError(f"real_tie_tolerance must be >= 0, got {self.real_tie_tolerance}")
        if self.probe_l2 < 0:
            raise ValueError(f"probe_l2 must be >= 0, got {self.probe_l2}")
        rounds = self.solver.rounds
        if not 0 <= self.resolved_mid_iteration < rounds:
            raise ValueError(f"mid_iteration must be in [0, {rounds}), got {self.mid_iteration}")
        return self

    @property
    def horizon(self) -> int:
        """Blocks (5 raw actions each) of every candidate: the solver's, and plan_real's random ones."""
        return self.solver.horizon

    @property
    def resolved_mid_iteration(self) -> int:
        return self.solver.rounds // 2 if self.mid_iteration is None else int(self.mid_iteration)
