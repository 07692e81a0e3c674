"""Paired statistics: Holm, pairing by explicit keys, NaN handling, and the scipy tests they wrap."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as sst

from orchestrator.stats import PairingError, compare_pair, compare_table, holm, summarize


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
