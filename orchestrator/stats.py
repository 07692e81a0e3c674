"""Paired statistics of variants against a baseline measured on the same units (SPEC section 9).

Units are paired by explicit keys: inputs are ``{key: value}`` mappings, and mappings with different key
sets are refused, never aligned silently. A key may name its training seed (a tuple of ``(name, value)``
items with ``("train_seed", s)``); the rest of the key names the unit within the seed (an evaluation
episode or a diagnostic pair, each from its own held-out trajectory). The same units are measured under
every training seed, so the design is crossed (training seed x trajectory).

Per comparison, with two or more training seeds the primary test is across seeds: the per-seed means of
variant and baseline, paired by seed (paired t-test, n = seeds; Wilcoxon signed-rank from
``WILCOXON_MIN_SEEDS`` seeds), with the t-interval on the per-seed differences (df = seeds - 1) as its 95%
CI; the cluster bootstrap that resamples training seeds and units independently is kept as a secondary
interval (``boot_ci_*``): with 3-5 seeds it covers well under 95% (``tests/orchestrator/test_stats.py``
simulates the crossed design). With one training seed the primary test is the per-unit one and covers
evaluation variation only (``ONE_SEED_NOTE``); on a binary metric (success) it is McNemar's exact test on
the discordant units. The per-unit test pooled over seeds (paired t, Wilcoxon, paired bootstrap CI) is
always kept as the secondary test. ``min_detectable_effect`` sizes a design before it runs. Undefined values (NaN: the Spearman of a pair whose
cost vector is constant) are excluded pairwise and counted. Holm's correction is applied across a family
of comparisons (``adjust_family``); the caller decides the family and states it.
"""

from __future__ import annotations

import math
import warnings
from collections import defaultdict
from dataclasses import asdict, dataclass, replace
from typing import Hashable, Mapping

import numpy as np
from scipy import stats as sst

BOOTSTRAP_RESAMPLES = 9999
BOOTSTRAP_SEED = 0
SEED_KEY = "train_seed"
# the smallest n whose exact two-sided signed-rank p can fall below 0.05 (2 / 2**6): with fewer seeds the
# across-seed Wilcoxon is not computed (NaN) rather than shown as a p that can never be small
WILCOXON_MIN_SEEDS = 6
ONE_SEED_NOTE = "1 training seed: evaluation variation only"
ACROSS_SEEDS = "across seeds"
PER_UNIT = "per unit"
MCNEMAR = "per unit McNemar"   # one training seed, a binary metric: exact test on the discordant units
ALPHA, POWER = 0.05, 0.8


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


def split_key(key) -> tuple[Hashable | None, Hashable]:
    """(training seed, the unit within it) of a unit key; a key that names no training seed is seed None."""
    if isinstance(key, tuple) and key and all(
            isinstance(k, tuple) and len(k) == 2 and isinstance(k[0], str) for k in key):
        named = dict(key)
        if SEED_KEY in named:
            return named[SEED_KEY], tuple(k for k in key if k[0] != SEED_KEY)
    return None, key


@dataclass(frozen=True)
class Comparison:
    """One variant against the baseline on their common defined units.

    ``test`` names the primary test (``p_t``, ``p_wilcoxon``, ``ci_*``): ``across seeds`` (per-seed means
    paired by training seed, t-interval on the per-seed differences), ``per unit`` (one training seed;
    ``note`` then says that it covers evaluation variation only) or ``per unit McNemar`` (one seed, a
    binary metric: ``p_t`` is McNemar's exact p). ``unit_*`` is the per-unit test pooled over seeds;
    ``boot_ci_*`` the cluster (several seeds) or paired (one seed) bootstrap interval. ``mean ± std`` is
    over ``std_over``; ``seed_diff_std`` is the std of the per-seed differences (NaN with one seed), the
    spread that sizes the across-seed test. ``family`` is the number of tests in the Holm family (0: the
    comparison is exploratory, in no family).
    """

    variant: str
    baseline: str
    seeds: int                # training seeds (the across-seed n)
    n: int                    # units where both values are defined, pooled over training seeds
    excluded: int             # units left out because either value is undefined
    test: str                 # ACROSS_SEEDS | PER_UNIT
    note: str                 # ONE_SEED_NOTE with one training seed, else ""
    std_over: str             # what mean ± std is over: "training seeds", "pairs", "episodes", ...
    mean: float               # variant: mean of per-seed means (one seed: mean over units)
    std: float
    baseline_mean: float
    baseline_std: float
    diff: float               # mean(variant - baseline) over the n defined units
    ci_low: float             # primary 95% CI: t-interval on per-seed differences, or paired bootstrap (1 seed)
    ci_high: float
    t: float
    p_t: float                # primary test: paired t (McNemar's exact p for a binary metric with one seed)
    p_wilcoxon: float         # primary Wilcoxon signed-rank (NaN across fewer than WILCOXON_MIN_SEEDS seeds)
    unit_t: float             # secondary: per-unit test pooled over training seeds
    unit_p_t: float
    unit_p_wilcoxon: float
    unit_ci_low: float
    unit_ci_high: float
    boot_ci_low: float = math.nan    # secondary: cluster bootstrap over (seed, unit), paired bootstrap with 1 seed
    boot_ci_high: float = math.nan
    seed_diff_std: float = math.nan  # std (ddof 1) of the per-seed mean differences
    p_t_holm: float = math.nan
    p_wilcoxon_holm: float = math.nan
    unit_p_t_holm: float = math.nan
    family: int = 0           # tests in the Holm family of p_t_holm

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


def t_interval(d: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """The t-interval of the mean of ``d`` (df = len(d) - 1); a constant ``d`` gives its value twice."""
    d = np.asarray(d, dtype=np.float64)
    if d.size < 2:
        return math.nan, math.nan
    if np.all(d == d[0]):
        return float(d[0]), float(d[0])
    half = float(sst.t.ppf(0.5 + level / 2, d.size - 1) * d.std(ddof=1) / math.sqrt(d.size))
    return float(d.mean()) - half, float(d.mean()) + half


def is_binary(*arrays: np.ndarray) -> bool:
    """Whether the values are a success indicator: each 0 or 1, or each 0 or 100 (success in percent)."""
    values = np.concatenate([np.asarray(a, dtype=np.float64).ravel() for a in arrays])
    return bool(values.size) and any(bool(np.all((values == 0) | (values == level))) for level in (1.0, 100.0))


def mcnemar_exact(x: np.ndarray, y: np.ndarray) -> float:
    """Two-sided exact McNemar p of paired binary outcomes (0 and one positive level): a binomial test on the
    discordant units (1.0 when there are none: nothing tells the two apart)."""
    x, y = np.asarray(x) > 0, np.asarray(y) > 0
    b, c = int(np.sum(x & ~y)), int(np.sum(~x & y))
    if b + c == 0:
        return 1.0
    return float(sst.binomtest(b, b + c, 0.5).pvalue)


def t_power(effect: float, n: int, alpha: float = ALPHA) -> float:
    """Power of a two-sided one-sample (paired) t-test at level ``alpha`` on ``n`` units for a standardised
    effect ``effect`` (mean difference over the std of the differences): the noncentral t's tails."""
    if n < 2:
        return math.nan
    df = n - 1
    crit = sst.t.ppf(1 - alpha / 2, df)
    nc = effect * math.sqrt(n)
    upper, lower = float(sst.nct.sf(crit, df, nc)), float(sst.nct.cdf(-crit, df, nc))
    # far in the tail scipy's noncentral t can answer NaN: the upper tail is then 1 (nc >> crit) or 0
    upper = upper if math.isfinite(upper) else float(nc > crit)
    lower = lower if math.isfinite(lower) else 0.0
    return min(1.0, upper + lower)


def min_detectable_effect(n: int, alpha: float = ALPHA, power: float = POWER) -> float:
    """The smallest standardised effect d_z (mean per-seed difference / std of the per-seed differences)
    that a two-sided paired t on ``n`` training seeds detects with ``power`` at level ``alpha``; NaN for
    fewer than 2 seeds. Multiply by an observed (or expected) std of the per-seed differences for the
    effect in the metric's own units."""
    from scipy.optimize import brentq

    if n < 2:
        return math.nan
    hi = 1.0
    while t_power(hi, n, alpha) < power:
        hi *= 2
    return float(brentq(lambda e: t_power(e, n, alpha) - power, 0.0, hi, xtol=1e-6))


def cluster_statistic(diff: np.ndarray, seed_counts: np.ndarray, unit_counts: np.ndarray) -> np.ndarray:
    """Mean of ``diff`` (seeds x units, NaN = undefined) over resampled cells, one value per replicate.

    Row b of ``seed_counts`` (replicates x seeds) / ``unit_counts`` (replicates x units) says how often
    each seed / unit was drawn; a cell drawn i times as a seed and j times as a unit counts i * j times,
    exactly as in ``diff[np.ix_(seed_draws, unit_draws)]``. NaN where a replicate drew no defined cell.
    """
    defined = np.isfinite(diff)
    d0 = np.where(defined, diff, 0.0)
    sums = np.sum((seed_counts @ d0) * unit_counts, axis=1)
    cells = np.sum((seed_counts @ defined.astype(np.float64)) * unit_counts, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cells > 0, sums / np.where(cells > 0, cells, 1.0), np.nan)


def cluster_bootstrap(diff: np.ndarray, seed: int = BOOTSTRAP_SEED,
                      resamples: int = BOOTSTRAP_RESAMPLES) -> tuple[float, float]:
    """Percentile 95% CI of the mean paired difference over a crossed (training seed x unit) design.

    Each replicate resamples the training seeds (rows) and the units (columns) with replacement,
    independently; the statistic is the mean over the resampled defined cells. Seeded: the same numbers
    every run.
    """
    diff = np.asarray(diff, dtype=np.float64)
    ok = diff[np.isfinite(diff)]
    if ok.size < 2:
        return math.nan, math.nan
    if np.all(ok == ok[0]):
        return float(ok[0]), float(ok[0])
    s, u = diff.shape
    rng = np.random.default_rng(seed)
    seed_counts = rng.multinomial(s, np.full(s, 1.0 / s), size=resamples).astype(np.float64)
    unit_counts = rng.multinomial(u, np.full(u, 1.0 / u), size=resamples).astype(np.float64)
    stat = cluster_statistic(diff, seed_counts, unit_counts)
    lo, hi = np.nanpercentile(stat, [2.5, 97.5])
    return float(lo), float(hi)


def seed_matrix(x: np.ndarray, y: np.ndarray, keys: list) -> tuple[list, list, np.ndarray, np.ndarray]:
    """(seeds, units, variant, baseline) with the values laid out as seeds x units (NaN where absent)."""
    split = [split_key(k) for k in keys]
    seeds = sorted({s for s, _ in split}, key=repr)
    units = sorted({u for _, u in split}, key=repr)
    si, ui = {s: i for i, s in enumerate(seeds)}, {u: i for i, u in enumerate(units)}
    xv, yv = np.full((len(seeds), len(units)), np.nan), np.full((len(seeds), len(units)), np.nan)
    for (s, u), a, b in zip(split, x, y):
        xv[si[s], ui[u]], yv[si[s], ui[u]] = a, b
    return seeds, units, xv, yv


def _seed_means(m: np.ndarray) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(m, axis=1)


def compare_pair(variant_name: str, variant: Mapping[Hashable, float], baseline_name: str,
                 baseline: Mapping[Hashable, float], *, units: str = "units", seed: int = BOOTSTRAP_SEED,
                 resamples: int = BOOTSTRAP_RESAMPLES) -> Comparison:
    """``units`` names what one unit is ("pairs", "episodes"): what ``mean ± std`` is over with one seed."""
    x, y, excluded, keys = paired_arrays(variant, baseline, f"{variant_name} vs {baseline_name}")
    ut, up = _ttest(x, y)
    uw = _wilcoxon(x, y) if x.size else math.nan
    ulo, uhi = _bootstrap(x, y, seed, resamples)
    seeds, unit_keys, xv, yv = seed_matrix(x, y, keys)
    common = dict(variant=variant_name, baseline=baseline_name, seeds=len(seeds), n=int(x.size),
                  excluded=excluded, diff=float(np.mean(x - y)) if x.size else math.nan,
                  unit_t=ut, unit_p_t=up, unit_p_wilcoxon=uw, unit_ci_low=ulo, unit_ci_high=uhi)
    if len(seeds) >= 2 and None not in seeds:
        mx, my = _seed_means(xv), _seed_means(yv)
        sx, sy = summarize(mx), summarize(my)
        t, p = _ttest(mx, my)
        w = _wilcoxon(mx, my) if len(seeds) >= WILCOXON_MIN_SEEDS else math.nan
        lo, hi = t_interval(mx - my)
        blo, bhi = cluster_bootstrap(xv - yv, seed, resamples)
        return Comparison(**common, test=ACROSS_SEEDS, note="", std_over="training seeds",
                          mean=sx.mean, std=sx.std, baseline_mean=sy.mean, baseline_std=sy.std,
                          ci_low=lo, ci_high=hi, t=t, p_t=p, p_wilcoxon=w, boot_ci_low=blo, boot_ci_high=bhi,
                          seed_diff_std=summarize(mx - my).std)
    sx, sy = summarize(x), summarize(y)
    if is_binary(x, y):   # success on the same episodes: McNemar's exact test is the primary one
        return Comparison(**common, test=MCNEMAR, note=ONE_SEED_NOTE, std_over=units,
                          mean=sx.mean, std=sx.std, baseline_mean=sy.mean, baseline_std=sy.std,
                          ci_low=ulo, ci_high=uhi, t=math.nan, p_t=mcnemar_exact(x, y), p_wilcoxon=uw,
                          boot_ci_low=ulo, boot_ci_high=uhi)
    return Comparison(**common, test=PER_UNIT, note=ONE_SEED_NOTE, std_over=units,
                      mean=sx.mean, std=sx.std, baseline_mean=sy.mean, baseline_std=sy.std,
                      ci_low=ulo, ci_high=uhi, t=ut, p_t=up, p_wilcoxon=uw, boot_ci_low=ulo, boot_ci_high=uhi)


def adjust_family(comparisons: list[Comparison]) -> list[Comparison]:
    """Holm-adjusted copies: the primary p-values (t and Wilcoxon, each its own family) and the
    secondary per-unit t, across all of ``comparisons``; ``family`` = tests with a defined primary p."""
    pt = holm([c.p_t for c in comparisons])
    pw = holm([c.p_wilcoxon for c in comparisons])
    pu = holm([c.unit_p_t for c in comparisons])
    m = int(np.isfinite(pt).sum())
    return [replace(c, p_t_holm=float(a), p_wilcoxon_holm=float(b), unit_p_t_holm=float(u), family=m)
            for c, a, b, u in zip(comparisons, pt, pw, pu)]


def exploratory(c: Comparison) -> Comparison:
    """``c`` outside every Holm family: its p-values stand unadjusted and carry no claim (``family`` 0)."""
    return replace(c, p_t_holm=math.nan, p_wilcoxon_holm=math.nan, unit_p_t_holm=math.nan, family=0)


def compare_table(samples: Mapping[str, Mapping[Hashable, float]], baseline: str, *, units: str = "units",
                  seed: int = BOOTSTRAP_SEED, resamples: int = BOOTSTRAP_RESAMPLES) -> list[Comparison]:
    """Every other variant of ``samples`` against ``baseline``; Holm-adjusts across this table."""
    if baseline not in samples:
        raise PairingError(f"baseline {baseline!r} has no values (have: {', '.join(samples)})")
    return adjust_family([compare_pair(name, vals, baseline, samples[baseline], units=units, seed=seed,
                                       resamples=resamples)
                          for name, vals in samples.items() if name != baseline])


def seeds_of(units: Mapping[Hashable, float]) -> set:
    """The training seeds named by the keys of ``units`` (None for keys that name none)."""
    return {split_key(k)[0] for k in units}


def per_seed_means(units: Mapping[Hashable, float]) -> dict:
    """training seed -> mean of its defined values."""
    groups = defaultdict(list)
    for k, v in units.items():
        groups[split_key(k)[0]].append(v)
    return {s: summarize(v).mean for s, v in groups.items()}
