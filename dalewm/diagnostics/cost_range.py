"""Cost-surface variation (paper section 4.2): max / min latent cost over a random candidate population.

A ratio near 1 means the planner sees almost the same objective for every plan (the No-SIGReg
collapse: about 1.005x against LeWM's 3-30x). Per pair over the plan_real population; the metric is
the arithmetic mean over pairs whose minimum latent cost is positive (a zero minimum, i.e. a predicted
latent exactly on the goal, has no finite ratio and is counted as undefined).
It involves no real cost (latent costs only), so unlike plan_real and margin it is stored once, with
no ``real_cost`` coordinate, on every task.
"""

from __future__ import annotations

import numpy as np

from dalewm.diagnostics.pairs import add_pairs
from dalewm.results import PerUnit, StageResult


def cost_range_ratios(latent_cost: np.ndarray) -> np.ndarray:
    """max / min of each pair's latent costs (P, N) -> (P,), NaN where the minimum is not positive."""
    latent_cost = np.asarray(latent_cost, dtype=np.float64)
    lo, hi = latent_cost.min(-1), latent_cost.max(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where((lo > 0) & np.isfinite(hi), hi / lo, np.nan)


def cost_range_result(latent_cost: np.ndarray, pairs_array: np.ndarray) -> StageResult:
    ratio = cost_range_ratios(latent_cost)
    ok = np.isfinite(ratio)
    out = StageResult("cost_range_ratio")
    add_pairs(out, pairs_array)
    out.add_array("ratio", ("pair",), ratio)
    out.add_array("latent_cost_min", ("pair",), np.asarray(latent_cost).min(-1))
    out.add_array("latent_cost_max", ("pair",), np.asarray(latent_cost).max(-1))
    out.add_metric("cost_range_ratio", float(ratio[ok].mean()) if ok.any() else float("nan"), int(ok.sum()),
                   PerUnit("ratio"))
    out.attrs.update(undefined=int((~ok).sum()),
                     median=float(np.median(ratio[ok])) if ok.any() else float("nan"))
    return out
