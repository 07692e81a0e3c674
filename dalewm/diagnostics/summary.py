"""Summaries of per-pair statistics that keep the defined / undefined / low-support accounting.

Why: the paper averages pair-level correlations over the *defined* pairs only and records how many
pairs were defined; on Cube, where random plans rarely touch the cube, the real costs of a pair often
take only one or two distinct values, so the report must be able to show how many pairs had too little
support instead of printing a meaningless mean. ``std`` is the sample standard deviation (ddof = 1)
across the defined values, NaN when fewer than two are defined.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

# A pair whose real costs take fewer distinct values than this is "low support" (counted, not dropped).
LOW_SUPPORT_BELOW = 3


@dataclass(frozen=True)
class PairSummary:
    mean: float          # over defined pairs (NaN when none is defined)
    std: float           # sample std over defined pairs (NaN when fewer than two)
    defined: int         # pairs with a finite value
    undefined: int       # pairs excluded from the mean (a constant cost vector)
    positive: int        # defined pairs with a value > 0
    low_support: int     # pairs whose real costs have fewer than ``low_support_below`` distinct values
    low_support_below: int
    supported_mean: float  # mean over defined pairs that are not low-support (NaN when none)
    supported: int         # how many pairs that is

    def to_dict(self) -> dict:
        return asdict(self)


def _mean(v: np.ndarray) -> float:
    return float(v.mean()) if len(v) else float("nan")


def summarize_pairs(values, real_distinct=None, low_support_below: int = LOW_SUPPORT_BELOW) -> PairSummary:
    """Summary of per-pair ``values`` (NaN = undefined); ``real_distinct`` counts distinct real costs."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    ok = np.isfinite(v)
    if real_distinct is None:
        low = np.zeros(v.shape, dtype=bool)
    else:
        distinct = np.asarray(real_distinct).reshape(-1)
        if distinct.shape != v.shape:
            raise ValueError(f"real_distinct has {distinct.shape[0]} entries for {v.shape[0]} pairs")
        low = distinct < low_support_below
    d = v[ok]
    sup = v[ok & ~low]
    return PairSummary(
        mean=_mean(d), std=float(d.std(ddof=1)) if len(d) > 1 else float("nan"),
        defined=int(ok.sum()), undefined=int((~ok).sum()), positive=int((d > 0).sum()),
        low_support=int(low.sum()), low_support_below=int(low_support_below),
        supported_mean=_mean(sup), supported=int(len(sup)),
    )
