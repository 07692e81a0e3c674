"""The soft-margin check (appendix F) and the cost-range ratio against brute-force definitions."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from dalewm.diagnostics.cost_range import cost_range_ratios, cost_range_result
from dalewm.diagnostics.margin import margin_check, margin_result


def brute_margin(lat_sq, real):
    lat = np.sqrt(lat_sq)
    kappa = (lat * real).sum() / (real * real).sum()
    eta = np.abs(lat - kappa * real)
    sat = dist = conc = 0
    pairs = list(itertools.combinations(range(len(real)), 2))
    for i, j in pairs:
        conc += np.sign(lat[i] - lat[j]) * np.sign(real[i] - real[j])
        if real[i] == real[j]:
            continue
        lo, hi = (i, j) if real[i] < real[j] else (j, i)
        dist += 1
        sat += kappa * (real[hi] - real[lo]) > eta[lo] + eta[hi]
    return kappa, eta, sat / dist, conc / len(pairs), dist / len(pairs)


def test_matches_brute_force_on_noisy_tied_costs():
    rng = np.random.default_rng(0)
    real = np.round(rng.uniform(0, 5, (8, 24)), 0)           # heavy ties in the real costs
    lat_sq = (2.0 * real + rng.normal(0, 1.0, real.shape)) ** 2
    m = margin_check(lat_sq, real)
    for k in range(8):
        kappa, eta, p, tau, q = brute_margin(lat_sq[k], real[k])
        assert m.kappa[k] == pytest.approx(kappa)
        np.testing.assert_allclose(m.eta[k], eta)
        assert m.p[k] == pytest.approx(p) and m.tau_a[k] == pytest.approx(tau) and m.q[k] == pytest.approx(q)
        assert q < 1
    assert m.holds.all()


def test_bound_holds_on_many_random_populations():
    rng = np.random.default_rng(1)
    for trial in range(20):
        real = rng.gamma(2.0, size=(5, 16))
        if trial % 2:
            real = np.round(real)
        lat_sq = rng.uniform(0, 3, (5, 16)) * (1 + trial % 3 * real) ** 2
        m = margin_check(lat_sq, real)
        defined = np.isfinite(m.p)
        assert np.all(m.tau_a[defined] >= m.q[defined] * (2 * m.p[defined] - 1) - 1e-12)
        assert m.holds[defined].all()


def test_oracle_like_costs_give_kappa_one_eta_zero_p_one():
    real = np.random.default_rng(2).uniform(1, 10, (3, 64))
    m = margin_check(real ** 2, real)                         # latent cost = squared real cost
    np.testing.assert_allclose(m.kappa, 1.0)
    np.testing.assert_allclose(m.eta, 0.0, atol=1e-12)
    np.testing.assert_array_equal(m.p, 1.0)
    np.testing.assert_array_equal(m.tau_a, 1.0)
    assert m.holds.all()


def test_degenerate_pairs():
    real = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    m = margin_check(np.array([[1.0, 2.0, 3.0], [1.0, 4.0, 9.0]]), real)
    assert np.isnan(m.kappa[0]) and np.isnan(m.p[0])         # all real costs 0: no kappa, no distinct pair
    assert np.isnan(m.p[1]) and m.q[1] == 0 and m.tau_a[1] == 0
    assert not m.holds.any()                                  # nothing to check
    res = margin_result(np.array([[1.0, 2.0, 3.0], [1.0, 4.0, 9.0]]), real, np.zeros((2, 3), np.int64))
    assert res.metrics["margin_p"].n == 0 and res.metrics["margin_tau_a"].n == 2
    assert res.metrics["margin_kappa"].n == 1
    with pytest.raises(ValueError):
        margin_check(-np.ones((1, 3)), real[:1])


def test_cost_range_ratio():
    lat = np.array([[1.0, 2.0, 30.0], [2.0, 2.01, 2.0], [0.0, 1.0, 2.0]])
    r = cost_range_ratios(lat)
    assert r[0] == pytest.approx(30.0) and r[1] == pytest.approx(1.005) and np.isnan(r[2])
    res = cost_range_result(lat, np.zeros((3, 3), np.int64))
    assert res.metrics["cost_range_ratio"].value == pytest.approx((30.0 + 1.005) / 2)
    assert res.metrics["cost_range_ratio"].n == 2 and res.attrs["undefined"] == 1


def test_near_tied_real_costs_count_as_ties_with_the_tolerance():
    rng = np.random.default_rng(4)
    real = np.round(rng.uniform(0, 4, (4, 20)))
    lat_sq = (real + rng.normal(0, 0.5, real.shape)) ** 2
    jittered = real + rng.uniform(-1e-13, 1e-13, real.shape)
    exact = margin_check(lat_sq, real)
    tol = margin_check(lat_sq, jittered, tie_tolerance=1e-9)
    np.testing.assert_array_equal(tol.q, exact.q)
    np.testing.assert_allclose(tol.p, exact.p)
    np.testing.assert_allclose(tol.tau_a, exact.tau_a)
    assert (margin_check(lat_sq, jittered).q > exact.q).all()  # without it, jitter breaks every tie
    assert tol.holds.all()
