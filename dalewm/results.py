"""The shape in which evaluation, diagnostics and training hand their numbers to the result store.

Every stage returns a ``StageResult``: named arrays with dimension names (per episode, per pair, per
candidate, per epoch), scalar summary metrics with the metric names of SPEC section 10 and their n,
and free-form JSON-able attributes (pair indices, settings). The store writes one Zarr group per result.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Metric:
    value: float
    n: int  # samples behind the value (defined pairs, episodes, ...)


@dataclass
class StageResult:
    stage: str                                   # "evaluate", "plan_real", "cem_stage", "probes", ...
    arrays: dict[str, tuple[tuple[str, ...], np.ndarray]] = field(default_factory=dict)
    metrics: dict[str, Metric] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)

    def add_array(self, name: str, dims: tuple[str, ...], values) -> None:
        values = np.asarray(values)
        if values.ndim != len(dims):
            raise ValueError(f"{self.stage}.{name}: {values.ndim}-D array with dims {dims}")
        self.arrays[name] = (tuple(dims), values)

    def add_metric(self, name: str, value: float, n: int) -> None:
        self.metrics[name] = Metric(float(value), int(n))
