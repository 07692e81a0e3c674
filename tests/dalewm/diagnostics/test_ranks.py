"""Rank statistics against brute-force references (and scipy where scipy has the statistic)."""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest
import scipy.stats

from dalewm.diagnostics.ranks import average_ranks, distinct_counts, kendall_tau_a, spearman, tie_groups
from dalewm.diagnostics.summary import summarize_pairs


def brute_ranks(x):
    """Rank of x_i = #(x_j < x_i) + (#(x_j == x_i) + 1) / 2, by explicit comparison."""
    return np.array([sum(v < xi for v in x) + (sum(v == xi for v in x) + 1) / 2 for xi in x])


def brute_spearman(a, b):
    ra, rb = brute_ranks(list(a)), brute_ranks(list(b))
    ra, rb = ra - ra.mean(), rb - rb.mean()
    return float((ra * rb).sum() / np.sqrt((ra ** 2).sum() * (rb ** 2).sum()))


def brute_tau_a(a, b):
    pairs = list(itertools.combinations(range(len(a)), 2))
    return sum(np.sign(a[i] - a[j]) * np.sign(b[i] - b[j]) for i, j in pairs) / len(pairs)


def tied(rng, shape, levels):
    """Random integers in [0, levels): many exact ties."""
    return rng.integers(0, levels, size=shape).astype(np.float64)


def test_average_ranks_match_brute_force_with_ties():
    rng = np.random.default_rng(0)
    for levels in (2, 3, 10, 1000):
        x = tied(rng, 40, levels)
        np.testing.assert_allclose(average_ranks(x), brute_ranks(list(x)))


@pytest.mark.parametrize("levels", [3, 7, 64, None])
def test_spearman_matches_brute_force_and_scipy(levels):
    rng = np.random.default_rng(levels or 1)
    shape = (25, 32)
    a = rng.normal(size=shape) if levels is None else tied(rng, shape, levels)
    b = a + rng.normal(size=shape) * 2 if levels is None else tied(rng, shape, levels) + a
    got = spearman(a, b)
    assert got.shape == (25,)
    for k in range(25):
        assert got[k] == pytest.approx(brute_spearman(a[k], b[k]), abs=1e-12)
        assert got[k] == pytest.approx(scipy.stats.spearmanr(a[k], b[k]).statistic, abs=1e-12)


def test_spearman_is_invariant_to_monotone_transforms_and_flips_sign():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=50), rng.normal(size=50)
    assert spearman(np.exp(a), b ** 3) == pytest.approx(spearman(a, b))
    assert spearman(-a, b) == pytest.approx(-spearman(a, b))
    assert spearman(a, a ** 2 * np.sign(a)) == pytest.approx(1.0)


def test_constant_or_nonfinite_rows_are_undefined():
    rows = np.array([[1.0, 1.0, 1.0, 1.0], [1.0, 2.0, 3.0, 4.0], [1.0, np.nan, 2.0, 3.0], [4.0, 3.0, 2.0, 1.0]])
    other = np.array([[1.0, 2.0, 3.0, 4.0], [5.0, 5.0, 5.0, 5.0], [1.0, 2.0, 3.0, 4.0], [1.0, 2.0, 3.0, 4.0]])
    got = spearman(rows, other)
    assert np.isnan(got[:3]).all()
    assert got[3] == pytest.approx(-1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert np.isnan(scipy.stats.spearmanr(rows[0], other[0]).statistic)  # scipy agrees: undefined


@pytest.mark.parametrize("levels", [2, 4, 16, None])
def test_kendall_tau_a_matches_brute_force(levels):
    rng = np.random.default_rng(10 + (levels or 0))
    shape = (12, 20)
    a = rng.normal(size=shape) if levels is None else tied(rng, shape, levels)
    b = rng.normal(size=shape) + a if levels is None else tied(rng, shape, levels) + (a > 1)
    got = kendall_tau_a(a, b)
    for k in range(12):
        assert got[k] == pytest.approx(brute_tau_a(a[k], b[k]), abs=1e-12)


def test_kendall_tau_a_equals_scipy_tau_b_without_ties_and_shrinks_with_ties():
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=30), rng.normal(size=30)
    assert kendall_tau_a(a, b) == pytest.approx(scipy.stats.kendalltau(a, b, variant="b").statistic, abs=1e-12)
    # With ties tau_a (ties count zero over all pairs) is smaller in magnitude than tau_b.
    at, bt = np.round(a), np.round(b)
    tb = scipy.stats.kendalltau(at, bt, variant="b").statistic
    assert abs(kendall_tau_a(at, bt)) < abs(tb)
    # A constant vector: every pair is a tie, so tau_a is exactly 0 (defined), Spearman undefined.
    assert kendall_tau_a(np.ones(10), a[:10]) == 0.0
    assert np.isnan(spearman(np.ones(10), a[:10]))


def test_distinct_counts():
    x = np.array([[3.0, 3.0, 3.0], [1.0, 2.0, 1.0], [0.0, -0.0, 1e-300]])
    np.testing.assert_array_equal(distinct_counts(x), [1, 2, 2])


def test_tie_accounting_on_a_cube_like_population():
    """Cube: random plans that miss the cube all end with the same cube position (one big tie block)."""
    rng = np.random.default_rng(0)
    n, p = 64, 6
    real = np.full((p, n), 0.25)           # the no-contact cost, bit-equal
    real[1, :1] = 0.1                      # one contact: a 63-tie block plus one value -> 2 distinct
    real[2, :3] = [0.05, 0.1, 0.2]         # 4 distinct values
    real[3] = rng.uniform(0, 1, n)         # fully supported
    real[4, :2] = [0.1, 0.2]               # 3 distinct values: at the threshold, supported
    real[5, :] = 0.3                       # constant again
    latent = rng.uniform(1, 2, (p, n))
    rho = spearman(latent, real)
    assert np.isnan(rho[[0, 5]]).all() and np.isfinite(rho[1:5]).all()
    distinct = distinct_counts(real)
    np.testing.assert_array_equal(distinct, [1, 2, 4, 64, 3, 1])
    s = summarize_pairs(rho, distinct, low_support_below=3)
    assert (s.defined, s.undefined, s.low_support, s.supported) == (4, 2, 3, 3)
    assert s.mean == pytest.approx(np.mean(rho[1:5]))
    assert s.supported_mean == pytest.approx(np.mean(rho[[2, 3, 4]]))
    assert s.positive == int((rho[1:5] > 0).sum())
    assert s.std == pytest.approx(np.std(rho[1:5], ddof=1))
    assert summarize_pairs(rho, distinct, low_support_below=5).low_support == 5


def test_summary_of_no_defined_pair_is_nan_not_an_error():
    s = summarize_pairs(np.full(4, np.nan))
    assert np.isnan(s.mean) and np.isnan(s.std) and s.defined == 0 and s.undefined == 4


def brute_groups(x, tol):
    """Single-linkage groups over sorted values: a new group wherever the sorted gap exceeds tol."""
    order = sorted(range(len(x)), key=lambda i: x[i])
    gid, out = 0, [0.0] * len(x)
    for prev, cur in zip([None] + order[:-1], order):
        if prev is not None and x[cur] - x[prev] > tol:
            gid += 1
        out[cur] = float(gid)
    return np.array(out)


def test_tie_groups_make_near_ties_exact_and_keep_order():
    rng = np.random.default_rng(7)
    base = tied(rng, (10, 30), 5)
    jittered = base + rng.uniform(-1e-13, 1e-13, base.shape)      # solver-style jitter on exact ties
    groups = tie_groups(jittered, 1e-9)
    for k in range(10):
        np.testing.assert_array_equal(groups[k], brute_groups(list(jittered[k]), 1e-9))
        np.testing.assert_array_equal(groups[k], brute_groups(list(base[k]), 0.0))
    np.testing.assert_array_equal(distinct_counts(jittered, 1e-9), distinct_counts(base))
    assert (distinct_counts(jittered) > distinct_counts(base)).all()   # exact equality sees the jitter
    latent = rng.normal(size=base.shape)
    np.testing.assert_allclose(spearman(latent, groups), spearman(latent, base), atol=1e-12)
    x = np.array([0.0, 0.6, 1.2, 5.0, np.nan])                      # chaining: 0, 0.6, 1.2 link at tol 0.7
    np.testing.assert_array_equal(tie_groups(x, 0.7)[:4], [0, 0, 0, 1])
    assert np.isnan(tie_groups(x, 0.7)[4]) and distinct_counts(x, 0.7) == 2


def test_cube_candidates_that_miss_the_cube_tie_only_up_to_solver_jitter():
    """Why real costs need the tie tolerance: the resting cube ends bit-different for different arm motions."""
    from dalewm.envs import make, rollout_batch

    task = make("cube", resolution=32)
    try:
        start = task.reset(0)
        actions = np.random.default_rng(0).normal(0, 0.3, (6, 10, task.action_dim))
        final = rollout_batch(task, np.repeat(start[None], 6, 0), actions)[:, -1]
        costs = np.array([task.task_cost(f, start) for f in final])
    finally:
        task.close()
    assert np.ptp(costs) < 1e-9                  # the cube did not move beyond jitter
    assert distinct_counts(costs, 1e-9) == 1     # one tie group: a constant vector, Spearman undefined
    assert np.isnan(spearman(np.arange(6.0), tie_groups(costs, 1e-9)))


def test_plan_real_and_cem_stage_results_count_cube_style_ties():
    from dalewm.data.episodes import StartGoal
    from dalewm.diagnostics.cem_stage import CemRuns, cem_stage_result
    from dalewm.diagnostics.config import DiagnosticsConfig
    from dalewm.diagnostics.pairs import PairSet
    from dalewm.diagnostics.plan_real import ScoredPopulation, plan_real_result
    from dalewm.observations import Observations

    rng = np.random.default_rng(11)
    p, n = 5, 64
    obs = Observations(np.zeros((p, 4, 4, 3), np.uint8), np.zeros((p, 3)))
    pairs = PairSet([StartGoal(e, 0, 24) for e in range(p)], obs, obs, obs.state, obs.state)
    real = np.full((p, n), 0.031) + rng.uniform(-1e-13, 1e-13, (p, n))  # no contact: one jittered tie block
    real[1, :1] = 0.02                                  # 2 distinct: defined but low support
    real[2] = rng.uniform(0, 0.1, n)                    # supported
    real[3, :5] = [0.01, 0.012, 0.015, 0.018, 0.02]     # 6 distinct: supported
    latent = rng.uniform(1, 2, (p, n))                  # pair 4 stays a constant (jittered) block
    cfg = DiagnosticsConfig()
    res = plan_real_result(ScoredPopulation(pairs, np.zeros((p, n, 5, 10), np.float32), latent, {"paper": real}), cfg)
    np.testing.assert_array_equal(res.arrays["real_distinct"][1], [1, 2, 64, 6, 1])
    s = res.attrs["summary"]
    assert (s["defined"], s["undefined"], s["low_support"], s["supported"]) == (3, 2, 3, 2)
    assert res.metrics["plan_real_spearman"].n == 3
    assert np.isnan(res.arrays["spearman"][1][[0, 4]]).all()

    stage_real = {"random": real, "mid": real[:, :32], "elite": real[:, :30]}
    stage_lat = {"random": latent, "mid": latent[:, :32], "elite": latent[:, :30]}
    runs = CemRuns(pairs, [], {"random": 0, "mid": 15, "elite": 29}, stage_lat, {"paper": stage_real},
                   np.zeros((p, 30, 3)))
    cem = cem_stage_result(runs, cfg)
    np.testing.assert_array_equal(cem.arrays["real_distinct"][1][:, 2], [1, 2, 30, 6, 1])
    assert cem.metrics["cem_stage_spearman_elite"].n == 3
    assert cem.attrs["summary"]["elite"]["low_support"] == 3
