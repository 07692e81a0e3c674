"""The noisy oracle: the oracle plus N(0, sigma^2) error on its predictions, a hash of each candidate."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import stats

from dalewm.data.normalization import NormStats
from dalewm.planning.noisy_oracle import NoisyOracleWorldModel, hashed_normals, row_keys
from dalewm.planning.oracle import OracleWorldModel

NORM = NormStats(action_mean=np.array([0.1, -0.2]), action_std=np.array([0.5, 0.4]),
                 task_state_mean=np.zeros(2), task_state_std=np.ones(2))


def _inputs(rng, r=3, s=40, h=4):
    states = torch.from_numpy(np.column_stack([rng.uniform(30, 90, r), rng.uniform(30, 200, r)]))
    actions = torch.from_numpy(rng.normal(size=(r, s, h, 10)).astype(np.float32))
    return states, actions


def test_sigma_zero_is_the_oracle_bit_for_bit_and_sigma_adds_gaussian_error():
    rng = np.random.default_rng(0)
    states, actions = _inputs(rng, s=400)
    exact = OracleWorldModel("tworoom", 32, NORM).rollout(states, actions)
    assert torch.equal(NoisyOracleWorldModel("tworoom", 32, NORM, 0.0).rollout(states, actions), exact)
    err = (NoisyOracleWorldModel("tworoom", 32, NORM, 3.0).rollout(states, actions) - exact).numpy().ravel()
    assert err.std() == pytest.approx(3.0, rel=0.05) and abs(err.mean()) < 0.1
    assert stats.kstest(err / 3.0, "norm").pvalue > 1e-3


def test_the_error_of_a_candidate_is_the_same_in_any_batch_and_differs_by_seed():
    rng = np.random.default_rng(1)
    states, actions = _inputs(rng)
    model = NoisyOracleWorldModel("tworoom", 32, NORM, 2.0, noise_seed=7)
    assert model.batch_invariant
    full = model.rollout(states, actions)
    part = model.rollout(states[1:2], actions[1:2, 5:9])
    torch.testing.assert_close(part, full[1:2, 5:9], rtol=0, atol=0)
    again = NoisyOracleWorldModel("tworoom", 32, NORM, 2.0, noise_seed=7).rollout(states, actions)
    assert torch.equal(again, full)
    other = NoisyOracleWorldModel("tworoom", 32, NORM, 2.0, noise_seed=8).rollout(states, actions)
    assert not torch.allclose(other, full)


def test_hashed_normals_are_independent_standard_normals():
    keys = row_keys(np.arange(20000, dtype=np.float64)[:, None], seed=0)
    assert len(np.unique(keys)) == 20000
    z = hashed_normals(keys, 3)
    assert stats.kstest(z.ravel(), "norm").pvalue > 1e-3
    assert abs(np.corrcoef(z.T)[0, 1]) < 0.03 and abs(np.corrcoef(z[:-1, 0], z[1:, 0])[0, 1]) < 0.03


def test_a_bad_sigma_is_refused():
    with pytest.raises(ValueError, match="sigma"):
        NoisyOracleWorldModel("tworoom", 32, NORM, -1.0)
    with pytest.raises(ValueError, match="sigma"):
        NoisyOracleWorldModel("tworoom", 32, NORM, float("nan"))
