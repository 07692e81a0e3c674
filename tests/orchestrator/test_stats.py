"""Paired statistics: Holm, pairing by explicit keys, NaN handling, the scipy tests they wrap, and the
across-seed primary test with its cluster bootstrap over (training seed, unit)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats as sst

from orchestrator.stats import (MCNEMAR, ONE_SEED_NOTE, WILCOXON_MIN_SEEDS, PairingError, adjust_family,
                                cluster_bootstrap, min_detectable_effect, t_interval, t_power,
                                cluster_statistic, compare_pair, compare_table, holm, split_key, summarize)


def test_holm_matches_the_worked_example():
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03, 0.2]), [0.04, 0.09, 0.09, 0.2])


def test_holm_caps_at_one_and_leaves_nan_out_of_the_family():
    out = holm([0.5, float("nan"), 0.4])
    assert math.isnan(out[1])
    np.testing.assert_allclose(out[[0, 2]], [0.8, 0.8])
    np.testing.assert_allclose(holm([0.9, 0.8]), [1.0, 1.0])


def test_paired_comparison_agrees_with_scipy():
    rng = np.random.default_rng(1)
    base = rng.normal(0.3, 0.2, 30)
    var = base + rng.normal(0.1, 0.1, 30)
    keys = [("pair", i) for i in range(30)]
    c = compare_pair("dalewm", dict(zip(keys, var)), "lewm", dict(zip(keys, base)))
    assert c.n == 30 and c.excluded == 0
    assert c.diff == pytest.approx(np.mean(var - base))
    assert c.p_t == pytest.approx(sst.ttest_rel(var, base).pvalue)
    assert c.t == pytest.approx(sst.ttest_rel(var, base).statistic)
    assert c.p_wilcoxon == pytest.approx(sst.wilcoxon(var, base).pvalue)
    assert c.ci_low < c.diff < c.ci_high
    again = compare_pair("dalewm", dict(zip(keys, var)), "lewm", dict(zip(keys, base)))
    assert (again.ci_low, again.ci_high) == (c.ci_low, c.ci_high)  # seeded bootstrap


def test_pairing_is_by_key_not_by_position():
    base = {("pair", i): float(i) for i in range(10)}
    shuffled = {k: v + 1.0 for k, v in reversed(list(base.items()))}
    c = compare_pair("v", shuffled, "b", base)
    assert c.diff == pytest.approx(1.0) and c.ci_low == pytest.approx(1.0) == c.ci_high


def test_mismatched_key_sets_are_refused():
    base = {("pair", i): 0.1 * i for i in range(5)}
    other = {("pair", i): 0.1 * i for i in range(1, 6)}
    with pytest.raises(PairingError, match="unpaired units"):
        compare_pair("v", other, "b", base)


def test_undefined_values_are_excluded_pairwise_and_counted():
    base = {i: v for i, v in enumerate([0.1, 0.2, float("nan"), 0.4, 0.5, 0.3])}
    var = {i: v for i, v in enumerate([0.3, float("nan"), 0.5, 0.6, 0.6, 0.5])}
    c = compare_pair("v", var, "b", base)
    assert c.n == 4 and c.excluded == 2
    assert c.mean == pytest.approx(np.mean([0.3, 0.6, 0.6, 0.5]))
    assert c.baseline_mean == pytest.approx(np.mean([0.1, 0.4, 0.5, 0.3]))


def test_table_holm_adjusts_across_its_comparisons():
    rng = np.random.default_rng(3)
    base = rng.normal(0, 1, 20)
    samples = {"lewm": dict(enumerate(base))}
    for shift, name in ((0.2, "a"), (0.5, "b"), (1.0, "c")):
        samples[name] = dict(enumerate(base + shift + rng.normal(0, 0.5, 20)))
    rows = compare_table(samples, "lewm")
    assert [r.variant for r in rows] == ["a", "b", "c"]
    np.testing.assert_allclose([r.p_t_holm for r in rows], holm([r.p_t for r in rows]))
    with pytest.raises(PairingError, match="baseline"):
        compare_table(samples, "missing")


def test_summary_counts_undefined():
    s = summarize([1.0, 2.0, float("nan"), 3.0])
    assert (s.mean, s.n, s.undefined) == (2.0, 3, 1)
    assert s.std == pytest.approx(1.0)


# ---------------------------------------------------------------------------------------------------
# Training seeds: the across-seed primary test, the cluster bootstrap, Holm over a family
# ---------------------------------------------------------------------------------------------------

def _crossed(values: np.ndarray, names=("train_seed", "pair")) -> dict:
    """{((train_seed, s), (pair, u)): value} from a seeds x units array."""
    return {((names[0], s), (names[1], u)): float(values[s, u])
            for s in range(values.shape[0]) for u in range(values.shape[1])}


def _design(seed_spread: float, seeds: int = 4, units: int = 12, rng_seed: int = 5):
    """Baseline and variant on the same (seed, unit) cells; the variant's effect differs by seed."""
    rng = np.random.default_rng(rng_seed)
    unit_level = rng.normal(0.3, 0.2, units)
    base = unit_level[None, :] + rng.normal(0, 0.05, (seeds, units))
    effect = 0.1 + seed_spread * rng.normal(0, 1, seeds)
    var = base + effect[:, None] + rng.normal(0, 0.05, (seeds, units))
    return var, base


def test_across_seed_test_is_scipy_on_the_per_seed_means():
    var, base = _design(0.1)
    c = compare_pair("dalewm", _crossed(var), "lewm", _crossed(base), units="pairs")
    assert (c.test, c.note, c.seeds, c.n, c.std_over) == ("across seeds", "", 4, 4 * 12, "training seeds")
    mv, mb = var.mean(1), base.mean(1)
    assert c.t == pytest.approx(sst.ttest_rel(mv, mb).statistic)
    assert c.p_t == pytest.approx(sst.ttest_rel(mv, mb).pvalue)
    assert c.mean == pytest.approx(mv.mean()) and c.std == pytest.approx(mv.std(ddof=1))
    assert c.baseline_mean == pytest.approx(mb.mean()) and c.baseline_std == pytest.approx(mb.std(ddof=1))
    assert math.isnan(c.p_wilcoxon)  # 4 seeds: below WILCOXON_MIN_SEEDS
    # the per-unit test pooled over seeds stays as the secondary one
    assert c.unit_p_t == pytest.approx(sst.ttest_rel(var.ravel(), base.ravel()).pvalue)
    assert c.unit_p_wilcoxon == pytest.approx(sst.wilcoxon(var.ravel(), base.ravel()).pvalue)
    assert c.diff == pytest.approx(np.mean(var - base))
    # the primary interval is the t-interval on the per-seed differences; the cluster bootstrap is secondary
    lo, hi = sst.t.interval(0.95, 3, loc=np.mean(mv - mb), scale=sst.sem(mv - mb))
    assert (c.ci_low, c.ci_high) == (pytest.approx(lo), pytest.approx(hi))
    assert c.boot_ci_low < c.diff < c.boot_ci_high and (c.boot_ci_low, c.boot_ci_high) != (c.ci_low, c.ci_high)
    assert c.seed_diff_std == pytest.approx(np.std(mv - mb, ddof=1))


def test_across_seed_wilcoxon_from_enough_seeds():
    var, base = _design(0.1, seeds=WILCOXON_MIN_SEEDS)
    c = compare_pair("v", _crossed(var), "b", _crossed(base))
    assert c.p_wilcoxon == pytest.approx(sst.wilcoxon(var.mean(1), base.mean(1)).pvalue)


def test_one_training_seed_says_it_covers_evaluation_variation_only():
    var, base = _design(0.1, seeds=1)
    c = compare_pair("v", _crossed(var), "b", _crossed(base), units="episodes")
    assert (c.test, c.note, c.seeds, c.std_over) == ("per unit", ONE_SEED_NOTE, 1, "episodes")
    assert (c.p_t, c.ci_low, c.ci_high) == (c.unit_p_t, c.unit_ci_low, c.unit_ci_high)
    assert c.p_t == pytest.approx(sst.ttest_rel(var[0], base[0]).pvalue)


def test_seed_sets_that_differ_are_refused():
    var, base = _design(0.1, seeds=3)
    fewer = {k: v for k, v in _crossed(var).items() if dict(k)["train_seed"] != 2}
    with pytest.raises(PairingError, match="unpaired units"):
        compare_pair("v", fewer, "b", _crossed(base))


def test_cluster_statistic_is_the_mean_over_the_resampled_cells():
    rng = np.random.default_rng(2)
    diff = rng.normal(0, 1, (3, 5))
    diff[1, 2] = diff[0, 4] = np.nan    # undefined cells are left out of the mean
    for _ in range(50):
        si, ui = rng.integers(0, 3, 3), rng.integers(0, 5, 5)
        brute = diff[np.ix_(si, ui)]
        cs = np.bincount(si, minlength=3)[None].astype(float)
        cu = np.bincount(ui, minlength=5)[None].astype(float)
        got = cluster_statistic(diff, cs, cu)[0]
        if np.isfinite(brute).any():
            assert got == pytest.approx(np.nanmean(brute))
        else:
            assert math.isnan(got)


def test_cluster_bootstrap_on_a_small_case_spans_its_exact_distribution():
    # 2 seeds x 2 units: 4 x 4 equally likely (seed draw, unit draw) resamples; each has probability
    # 1/16 > 2.5%, so the percentile CI runs from the smallest to the largest of their means
    diff = np.array([[0.0, 1.0], [3.0, 7.0]])
    means = [diff[np.ix_(s, u)].mean() for s in itertools.product(range(2), repeat=2)
             for u in itertools.product(range(2), repeat=2)]
    lo, hi = cluster_bootstrap(diff)
    assert (lo, hi) == (pytest.approx(min(means)), pytest.approx(max(means)))


def test_cluster_bootstrap_is_seeded_and_contains_the_mean_difference():
    var, base = _design(0.3)
    a, b = cluster_bootstrap(var - base), cluster_bootstrap(var - base)
    assert a == b
    assert a[0] < np.mean(var - base) < a[1]
    assert cluster_bootstrap(var - base, seed=1) != a


def test_cluster_ci_is_wider_than_the_per_unit_ci_when_seeds_differ():
    var, base = _design(0.5)
    c = compare_pair("v", _crossed(var), "b", _crossed(base))
    assert (c.ci_high - c.ci_low) > 2 * (c.unit_ci_high - c.unit_ci_low)
    assert (c.boot_ci_high - c.boot_ci_low) > 2 * (c.unit_ci_high - c.unit_ci_low)
    assert c.p_t > c.unit_p_t   # the seeds, not the pooled units, are the independent replicates


def _holm_brute(p):
    """Holm by its definition: adj_i = max over p_j <= p_i of (m - #{p_k < p_j}) p_j, capped at 1."""
    p = np.asarray(p, dtype=float)
    ok = np.isfinite(p)
    m = int(ok.sum())
    out = np.full(p.shape, np.nan)
    for i in np.flatnonzero(ok):
        out[i] = min(1.0, max((m - np.sum(p[ok] < pj)) * pj for pj in p[ok] if pj <= p[i]))
    return out


def test_holm_over_a_family_equals_the_brute_force_definition():
    rng = np.random.default_rng(4)
    p = rng.uniform(0, 0.2, 23)
    p[[3, 9]] = p[5]          # ties
    p[7] = np.nan             # an undefined test is not in the family
    np.testing.assert_allclose(holm(p), _holm_brute(p))
    comparisons = []
    for k in range(6):
        var, base = _design(0.05 * k, rng_seed=k)
        comparisons.append(compare_pair(f"v{k}", _crossed(var), "b", _crossed(base)))
    adjusted = adjust_family(comparisons)
    np.testing.assert_allclose([c.p_t_holm for c in adjusted], _holm_brute([c.p_t for c in comparisons]))
    np.testing.assert_allclose([c.unit_p_t_holm for c in adjusted], _holm_brute([c.unit_p_t for c in comparisons]))
    assert all(c.family == 6 for c in adjusted)


def test_split_key_names_the_training_seed_and_the_unit():
    assert split_key((("train_seed", 2), ("pair", 3))) == (2, (("pair", 3),))
    assert split_key(("pair", 3)) == (None, ("pair", 3))
    assert split_key(7) == (None, 7)


def test_success_with_one_training_seed_is_compared_by_exact_mcnemar():
    # 20 episodes: both succeed on 10, only the variant on 6, only the baseline on 1, neither on 3
    var = np.array([1] * 10 + [1] * 6 + [0] * 1 + [0] * 3, dtype=float)
    base = np.array([1] * 10 + [0] * 6 + [1] * 1 + [0] * 3, dtype=float)
    keys = [(("train_seed", 0), ("episode", i)) for i in range(20)]
    c = compare_pair("v", dict(zip(keys, var)), "b", dict(zip(keys, base)), units="episodes")
    assert (c.test, c.note) == (MCNEMAR, ONE_SEED_NOTE)
    assert c.p_t == pytest.approx(sst.binomtest(6, 7, 0.5).pvalue)   # only the 7 discordant episodes count
    assert c.unit_p_t == pytest.approx(sst.ttest_rel(var, base).pvalue)   # the t stays as the secondary
    same = compare_pair("v", dict(zip(keys, base)), "b", dict(zip(keys, base)))
    assert same.p_t == 1.0   # no discordant episode: nothing tells them apart
    # success stored in percent (0 or 100 per episode) is the same test
    pct = compare_pair("v", dict(zip(keys, 100 * var)), "b", dict(zip(keys, 100 * base)), units="episodes")
    assert pct.test == MCNEMAR and pct.p_t == c.p_t
    # a continuous metric with one seed stays the paired t
    cont = compare_pair("v", dict(zip(keys, var + 0.1 * np.arange(20))), "b", dict(zip(keys, base)))
    assert cont.test == "per unit"
    # with several training seeds success is tested across seeds like any metric
    keys3 = [(("train_seed", s), ("episode", i)) for s in range(3) for i in range(20)]
    c3 = compare_pair("v", dict(zip(keys3, np.tile(var, 3))), "b", dict(zip(keys3, np.roll(np.tile(base, 3), 5))))
    assert c3.test == "across seeds"


def test_the_minimum_detectable_effect_gives_the_power_it_promises():
    rng = np.random.default_rng(0)
    for n in (3, 5):
        d = min_detectable_effect(n)
        assert t_power(d, n) == pytest.approx(0.8, abs=1e-4)
        # Monte Carlo: per-seed differences of mean d and std 1 reject at 0.05 in about 80% of 4000 designs
        draws = rng.normal(d, 1.0, (4000, n))
        p = sst.ttest_1samp(draws, 0.0, axis=1).pvalue
        assert np.mean(p < 0.05) == pytest.approx(0.8, abs=0.025)
    # three seeds have little power: 47% at d_z 2, and Holm's first step over 22 tests needs d_z 15
    assert t_power(2.0, 3) == pytest.approx(0.471, abs=0.002)
    assert min_detectable_effect(3, alpha=0.05 / 22) > 15
    assert min_detectable_effect(10) < min_detectable_effect(5) < min_detectable_effect(3)
    assert math.isnan(min_detectable_effect(1))


@pytest.mark.parametrize("seeds", [3, 5])
@pytest.mark.parametrize("seed_sd,unit_sd", [(1.0, 0.5), (0.3, 1.0)])
def test_the_primary_interval_covers_95_percent_on_the_crossed_design(seeds, seed_sd, unit_sd):
    """Simulated crossed design (training seed x evaluation unit): the difference of a unit under a seed is
    effect + seed effect + unit effect + noise, the units the same under every seed. The primary interval
    (t on the per-seed differences) covers the effect on these units, for a new training seed, in 95% +- 2
    of 2000 designs; the cluster bootstrap, kept as the secondary interval, covers far less when seeds
    disagree (the issue's 87-92%)."""
    rng = np.random.default_rng(seeds * 100 + int(10 * seed_sd))
    hits = 0
    boot_hits, boot_designs = 0, 200
    for r in range(2000):
        unit = rng.normal(0.0, unit_sd, 20)
        d = 0.2 + rng.normal(0.0, seed_sd, (seeds, 1)) + unit[None] + rng.normal(0.0, 1.0, (seeds, 20))
        target = 0.2 + unit.mean()
        lo, hi = t_interval(d.mean(axis=1))
        hits += lo <= target <= hi
        if r < boot_designs and seed_sd > unit_sd:
            blo, bhi = cluster_bootstrap(d, seed=r, resamples=999)
            boot_hits += blo <= target <= bhi
    assert hits / 2000 == pytest.approx(0.95, abs=0.02)
    if seed_sd > unit_sd:
        assert boot_hits / boot_designs < 0.92
