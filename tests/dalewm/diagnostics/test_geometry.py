"""Elite geometry (appendix E) on hand-made elites whose distances are known exactly."""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.diagnostics.geometry import elite_geometry, elite_geometry_result, pairwise_distances


def test_hand_made_elites():
    # Three elites. Task states on a line, sigma = (2, 1): Mahalanobis distances 1, 3, 2 (pairs 01, 02, 12).
    states = np.array([[0.0, 0.0], [2.0, 0.0], [6.0, 0.0]])
    sigma = np.array([2.0, 1.0])
    np.testing.assert_allclose(pairwise_distances(states, sigma), [1.0, 3.0, 2.0])
    # Latents: a triangle with side lengths |01| = 2, |02| = 3, |12| = 4.
    x = (4 + 9 - 16) / (2 * 2)                        # law of cosines: third point (x, y) with |p2| = 3
    latents = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [x, np.sqrt(9 - x * x), 0.0]])
    np.testing.assert_allclose(pairwise_distances(latents), [2.0, 3.0, 4.0])
    g = elite_geometry(latents, states, sigma)
    rho = np.array([2.0 / 1.0, 3.0 / 3.0, 4.0 / 2.0])
    assert g.distances == 3
    assert g.rho_mean == pytest.approx(rho.mean())
    assert g.rho_cv == pytest.approx(rho.std() / rho.mean())
    p5, p95 = np.percentile(rho, [5, 95])
    assert g.log_spread == pytest.approx(np.log(p95 / p5))
    dz, ds = np.log([2.0, 3.0, 4.0]), np.log([1.0, 3.0, 2.0])
    assert g.pearson_log == pytest.approx(np.corrcoef(dz, ds)[0, 1])


def test_isometric_latent_has_constant_ratio():
    rng = np.random.default_rng(0)
    states = rng.normal(size=(30, 3))
    sigma = np.array([0.5, 2.0, 1.0])
    latents = 3.0 * (states / sigma) @ np.linalg.qr(rng.normal(size=(3, 3)))[0]  # rotation x 3
    g = elite_geometry(latents, states, sigma)
    assert g.rho_mean == pytest.approx(3.0)
    assert g.rho_cv == pytest.approx(0.0, abs=1e-12)
    assert g.log_spread == pytest.approx(0.0, abs=1e-12)
    assert g.pearson_log == pytest.approx(1.0)


def test_identical_real_states_are_left_out_of_rho():
    states = np.array([[0.0], [0.0], [1.0], [3.0]])           # elites 0 and 1 end in the same state
    latents = np.array([[0.0], [0.5], [1.0], [3.0]])
    g = elite_geometry(latents, states, np.array([1.0]))
    assert g.distances == 5                                    # 6 pairs minus the one with d_s = 0
    collapsed = elite_geometry(latents, np.zeros((4, 1)), np.array([1.0]))
    assert collapsed.distances == 0 and np.isnan(collapsed.rho_mean) and np.isnan(collapsed.pearson_log)


def test_result_has_the_metric_names_and_counts():
    rng = np.random.default_rng(1)
    lat = rng.normal(size=(4, 10, 6))
    st = rng.normal(size=(4, 10, 2))
    st[2] = 0.0                                                # one pair with no real spread: undefined
    res = elite_geometry_result(lat, st, np.ones(2), np.zeros((4, 3), dtype=np.int64))
    assert set(res.metrics) == {"elite_rho_mean", "elite_rho_cv", "elite_log_spread", "elite_pearson_log"}
    assert all(m.n == 3 for m in res.metrics.values())
    assert np.isnan(res.arrays["rho_mean"][1][2])
