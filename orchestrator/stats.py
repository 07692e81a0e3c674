"""Paired statistics of variants against a baseline measured on the same units (SPEC section 9).

Units are paired by explicit keys (pair index, episode, evaluation seed, training seed): inputs are
``{key: value}`` mappings, and mappings with different key sets are refused, never aligned silently.
Undefined values (NaN: the Spearman of a pair whose cost vector is constant) are excluded pairwise and
counted. Per comparison: means, std, n, the mean difference, a paired t-test, a Wilcoxon signed-rank
test, a paired bootstrap 95% CI of the mean difference (seeded), and Holm-adjusted p-values across the
comparisons of one table.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass
from typing import Hashable, Mapping

import numpy as np
from scipy import stats as sst

BOOTSTRAP_RESAMPLES = 9999
BOOTSTRAP_SEED = 0


class PairingError(ValueError):
    """Inputs that cannot be paired: different key sets, or too few defined pairs."""


@dataclass(frozen=True)
class Summary:
    mean: float
    std: float        # sample std (ddof=1); NaN for n < 2
    n: int            # defined values
    undefined: int    # NaN values left out


def summarize(values) -> Summary:
    v = np.asarray(list(values), dtype=np.float64)
    ok = v[np.isfinite(v)]
    mean = float(ok.mean()) if ok.size else math.nan
    std = float(ok.std(ddof=1)) if ok.size > 1 else math.nan
    return Summary(mean, std, int(ok.size), int(v.size - ok.size))


@dataclass(frozen=True)
class Comparison:
    """One variant against the baseline on their common defined units."""

    variant: str
    baseline: str
    n: int                    # pairs where both values are defined
    excluded: int             # pairs left out because either value is undefined
    mean: float               # variant mean over the n pairs
    std: float
    baseline_mean: float
    baseline_std: float
    diff: float               # mean(variant - baseline)
    ci_low: float             # paired bootstrap 95% CI of diff
    ci_high: float
    t: float
    p_t: float                # paired t-test
    p_wilcoxon: float         # Wilcoxon signed-rank
    p_t_holm: float = math.nan
    p_wilcoxon_holm: float = math.nan

    def to_dict(self) -> dict:
        return asdict(self)


def holm(pvalues) -> np.ndarray:
    """Holm step-down adjusted p-values (NaN entries stay NaN and do not count in the family)."""
    p = np.asarray(list(pvalues), dtype=np.float64)
    out = np.full(p.shape, np.nan)
    idx = np.flatnonzero(np.isfinite(p))
    m = idx.size
    if m == 0:
        return out
    order = idx[np.argsort(p[idx], kind="stable")]
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out


def paired_arrays(variant: Mapping[Hashable, float], baseline: Mapping[Hashable, float],
                  what: str = "") -> tuple[np.ndarray, np.ndarray, int, list]:
    """Values of both on the same keys (sorted), NaN pairs removed; refuses different key sets."""
    kv, kb = set(variant), set(baseline)
    if kv != kb:
        only_v, only_b = sorted(map(str, kv - kb))[:3], sorted(map(str, kb - kv))[:3]
        raise PairingError(
            f"{what}: unpaired units ({len(kv - kb)} only in the variant, e.g. {only_v}; "
            f"{len(kb - kv)} only in the baseline, e.g. {only_b})")
    keys = sorted(kv, key=repr)
    x = np.asarray([variant[k] for k in keys], dtype=np.float64)
    y = np.asarray([baseline[k] for k in keys], dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(y)
    return x[ok], y[ok], int((~ok).sum()), [k for k, good in zip(keys, ok) if good]


def _ttest(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    d = x - y
    if d.size < 2:
        return math.nan, math.nan
    if np.all(d == d[0]):
        # zero variance of the differences: t is undefined (0/0) or infinite; report it as such
        return (math.nan, math.nan) if d[0] == 0 else (math.copysign(math.inf, d[0]), 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # precision notes for nearly constant differences
        r = sst.ttest_rel(x, y)
    return float(r.statistic), float(r.pvalue)


def _wilcoxon(x: np.ndarray, y: np.ndarray) -> float:
    d = x - y
    if d.size < 1 or np.all(d == 0):
        return math.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return float(sst.wilcoxon(x, y).pvalue)


def _bootstrap(x: np.ndarray, y: np.ndarray, seed: int, resamples: int) -> tuple[float, float]:
    d = x - y
    if d.size < 2:
        return math.nan, math.nan
    if np.all(d == d[0]):
        return float(d[0]), float(d[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = sst.bootstrap((x, y), lambda a, b, axis=-1: np.mean(a - b, axis=axis), paired=True,
                            vectorized=True, n_resamples=resamples, confidence_level=0.95,
                            rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def compare_pair(variant_name: str, variant: Mapping[Hashable, float], baseline_name: str,
                 baseline: Mapping[Hashable, float], *, seed: int = BOOTSTRAP_SEED,
                 resamples: int = BOOTSTRAP_RESAMPLES) -> Comparison:
    x, y, excluded, _ = paired_arrays(variant, baseline, f"{variant_name} vs {baseline_name}")
    sx, sy = summarize(x), summarize(y)
    t, p_t = _ttest(x, y)
    lo, hi = _bootstrap(x, y, seed, resamples)
    return Comparison(
        variant=variant_name, baseline=baseline_name, n=int(x.size), excluded=excluded,
        mean=sx.mean, std=sx.std, baseline_mean=sy.mean, baseline_std=sy.std,
        diff=float(np.mean(x - y)) if x.size else math.nan, ci_low=lo, ci_high=hi, t=t, p_t=p_t,
        p_wilcoxon=_wilcoxon(x, y) if x.size else math.nan,
    )


def compare_table(samples: Mapping[str, Mapping[Hashable, float]], baseline: str, *,
                  seed: int = BOOTSTRAP_SEED, resamples: int = BOOTSTRAP_RESAMPLES) -> list[Comparison]:
    """Every other variant of ``samples`` against ``baseline``; Holm-adjusts across this table."""
    if baseline not in samples:
        raise PairingError(f"baseline {baseline!r} has no values (have: {', '.join(samples)})")
    rows = [compare_pair(name, vals, baseline, samples[baseline], seed=seed, resamples=resamples)
            for name, vals in samples.items() if name != baseline]
    pt = holm([r.p_t for r in rows])
    pw = holm([r.p_wilcoxon for r in rows])
    return [Comparison(**{**r.to_dict(), "p_t_holm": float(a), "p_wilcoxon_holm": float(b)})
            for r, a, b in zip(rows, pt, pw)]
