"""The shape in which evaluation, diagnostics and training hand their numbers to the result store.

Every stage returns a ``StageResult``: named arrays with dimension names (per episode, per pair, per
candidate, per epoch), scalar summary metrics with the metric names of SPEC section 10 and their n,
and free-form JSON-able attributes (pair indices, settings). The store writes one Zarr group per result.

A metric declares where its per-unit values are (``PerUnit``), where it is computed: the paired tests
of query, compare and report read that declaration from the store and need no table of metric names.
A metric without one is one number per checkpoint (its unit is the training seed).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


# The dimensions a unit of a paired test may run along: evaluation episodes (per evaluation seed) and
# diagnostic pairs. Anything else (candidates, CEM stages, epochs) is inside a unit or above it.
UNIT_DIMS = ("eval_seed", "episode", "pair")


@dataclass(frozen=True)
class PerUnit:
    """Where a metric's per-unit values are: an array of its stage, optionally one label taken along a
    dimension (the labels are the stage attribute ``<dim>s``: ``select={"stage": "elite"}`` reads
    ``attrs["stages"]``), times ``scale`` (online success: 0/1 per episode, percent as the metric)."""

    array: str
    select: dict[str, str] = field(default_factory=dict)
    scale: float = 1.0

    def to_dict(self) -> dict:
        return {"array": self.array, "select": dict(self.select), "scale": self.scale}

    @staticmethod
    def from_dict(d: dict | None) -> "PerUnit | None":
        return None if d is None else PerUnit(str(d["array"]), dict(d.get("select", {})), float(d.get("scale", 1.0)))


@dataclass
class Metric:
    value: float
    n: int  # samples behind the value (defined pairs, episodes, ...)
    per_unit: PerUnit | None = None

    def to_dict(self) -> dict:
        out = {"value": self.value, "n": self.n}
        return out | ({"per_unit": self.per_unit.to_dict()} if self.per_unit else {})

    @staticmethod
    def from_dict(d: dict) -> "Metric":
        value = float("nan") if d["value"] is None else float(d["value"])
        return Metric(value, int(d["n"]), PerUnit.from_dict(d.get("per_unit")))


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

    def add_metric(self, name: str, value: float, n: int, per_unit: PerUnit | None = None) -> None:
        """A summary metric; ``per_unit`` names its per-unit array (added before), which after the
        selection must run along unit dimensions only."""
        if per_unit is not None:
            if per_unit.array not in self.arrays:
                raise ValueError(f"{self.stage}.{name}: per-unit array {per_unit.array!r} is not in the stage")
            dims = [d for d in self.arrays[per_unit.array][0] if d not in per_unit.select]
            if not dims or any(d not in UNIT_DIMS for d in dims):
                raise ValueError(f"{self.stage}.{name}: per-unit dimensions {dims} are not among {UNIT_DIMS}")
        self.metrics[name] = Metric(float(value), int(n), per_unit)

    def per_unit(self, name: str) -> tuple[tuple[str, ...], np.ndarray] | None:
        """(dims, values) of metric ``name``'s per-unit values, or None for a one-number metric."""
        metric = self.metrics.get(name)
        if metric is None or metric.per_unit is None or metric.per_unit.array not in self.arrays:
            return None
        pu = metric.per_unit
        dims, values = self.arrays[pu.array]
        values = np.asarray(values, dtype=np.float64)
        for dim, label in pu.select.items():
            labels = list(self.attrs.get(f"{dim}s", []))
            if dim not in dims or label not in labels:
                return None
            axis = dims.index(dim)
            values = np.take(values, labels.index(label), axis=axis)
            dims = dims[:axis] + dims[axis + 1:]
        return tuple(dims), values * pu.scale
