"""The training objective: a variant and every weight of its loss (SPEC section 5), as one config.

loss_total = loss_pred + lambda_sig SIGReg + alpha inverse + beta goal + reward + value terms. A
variant's name fixes which terms it may have; ``VARIANT_DEFAULTS`` gives its default weights, and
``Objective.of(variant, beta=0.03)`` one objective with overrides. The same object travels whole from a
sweep's grid point through the training job and ``TrainConfig`` to ``LeWorldModel``'s loss, so a weight
is declared here once: the sweep's grid keys (``SWEEPABLE``), a job's identity, the command line of
``orchestrator train`` and the result frame's columns all come from these fields.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import model_validator

from dalewm.config import Config

HEAD_NAMES: tuple[str, ...] = ("inverse", "goal", "reward", "value")
HEAD_WEIGHTS: dict[str, str] = {"inverse": "alpha", "goal": "beta", "reward": "reward", "value": "value"}
"""auxiliary head -> the Objective field that weighs its loss"""
_HEAD_TEXT = {"inverse": "inverse head", "goal": "goal-action head", "reward": "reward head", "value": "value head"}
WEIGHT_FIELDS: tuple[str, ...] = ("lambda_sig", "alpha", "beta", "reward", "value")
SWEEPABLE: tuple[str, ...] = ("alpha", "beta", "lambda_sig")
"""the weights a sweep grid may vary; reward and value keep the legacy values of all_heads"""

# The SPEC table, in its order (the order reports list variants in).
VARIANT_DEFAULTS: dict[str, dict[str, float]] = {
    "lewm": {"lambda_sig": 0.09},
    "no_sigreg": {"lambda_sig": 0.0},
    "inverse_only": {"lambda_sig": 0.09, "alpha": 0.1},
    "all_heads": {"lambda_sig": 0.09, "alpha": 0.1, "beta": 0.1, "reward": 0.05, "value": 0.01},
    "dalewm": {"lambda_sig": 0.09, "alpha": 0.1, "beta": 0.1},
}
VARIANT_NAMES: tuple[str, ...] = tuple(VARIANT_DEFAULTS)


class Objective(Config):
    """What a training run optimises: a variant and its complete loss weights."""

    variant: Literal[VARIANT_NAMES]
    """lewm | no_sigreg | inverse_only | all_heads | dalewm (SPEC section 5)"""
    lambda_sig: float
    """SIGReg weight (0.09; 0 for no_sigreg)"""
    alpha: float
    """inverse-dynamics head weight (0.1 where the variant has the head)"""
    beta: float
    """goal-action head weight (0.1 for all_heads and dalewm)"""
    reward: float
    """legacy reward-proxy head weight (0.05, all_heads only)"""
    value: float
    """legacy value-proxy head weight (0.01, all_heads only)"""

    @model_validator(mode="after")
    def _check_objective(self):
        for name in WEIGHT_FIELDS:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: must be a finite number >= 0, got {value}")
        defaults = VARIANT_DEFAULTS[self.variant]
        for head, name in HEAD_WEIGHTS.items():
            if getattr(self, name) > 0 and not defaults.get(name, 0.0) > 0:
                raise ValueError(f"{name}: variant {self.variant} has no {_HEAD_TEXT[head]}")
        if self.variant == "no_sigreg" and self.lambda_sig > 0:
            raise ValueError("lambda_sig: variant no_sigreg has no SIGReg term")
        return self

    @classmethod
    def of(cls, variant: str, **overrides: float | None) -> "Objective":
        """The variant's default weights with ``overrides`` (None keeps a default); a ValueError names the
        field a value breaks (an unknown variant, a weight the variant has no term for, a negative one)."""
        if variant not in VARIANT_DEFAULTS:
            raise ValueError(f"variant: unknown variant {variant!r}; known: {', '.join(VARIANT_NAMES)}")
        unknown = sorted(set(overrides) - set(WEIGHT_FIELDS))
        if unknown:
            raise ValueError(f"{unknown[0]}: not a loss weight (weights: {', '.join(WEIGHT_FIELDS)})")
        weights = {name: 0.0 for name in WEIGHT_FIELDS} | VARIANT_DEFAULTS[variant]
        weights |= {k: float(v) for k, v in overrides.items() if v is not None}
        return cls(variant=variant, **weights)

    @property
    def weights(self) -> dict[str, float]:
        """The five weights by name (what a checkpoint stores beside the variant)."""
        return {name: getattr(self, name) for name in WEIGHT_FIELDS}

    def head(self, name: str) -> float:
        """The weight of an auxiliary head's loss (``HEAD_NAMES``)."""
        return getattr(self, HEAD_WEIGHTS[name])

    def active_heads(self) -> tuple[str, ...]:
        """The heads that are built and trained: those with a positive weight."""
        return tuple(h for h in HEAD_NAMES if self.head(h) > 0)

    @property
    def overrides(self) -> dict[str, float]:
        """The weights that differ from the variant's defaults."""
        base = VARIANTS[self.variant].weights
        return {k: v for k, v in self.weights.items() if v != base[k]}

    @property
    def label(self) -> str:
        """``variant`` or ``variant(beta=0.03)``: a display name (never parsed back; the fields are the values)."""
        diff = [f"{k}={v:g}" for k, v in self.overrides.items()]
        return f"{self.variant}({','.join(diff)})" if diff else self.variant

    def sort_key(self) -> tuple:
        """Variants in the SPEC's order, each variant's settings by their weights."""
        return (VARIANT_NAMES.index(self.variant), tuple(self.weights.values()))


VARIANTS: dict[str, Objective] = {name: Objective.of(name) for name in VARIANT_NAMES}
"""each variant with its default weights"""
