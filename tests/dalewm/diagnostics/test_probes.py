"""Affine ridge probes and their R^2: closed form, the unpenalised intercept, the episode split."""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.diagnostics.probe_targets import STATE_TARGETS, state_targets
from dalewm.diagnostics.probes import PROBES, probe_split, probes_result, run_probes
from dalewm.diagnostics.ridge import fit_ridge, r2_per_output, r2_score
from dalewm.diagnostics.transitions import Transitions
from dalewm.errors import InputError


def test_ridge_without_penalty_is_least_squares_with_intercept():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 6))
    y = rng.normal(size=(200, 3))
    m = fit_ridge(x, y, l2=0.0)
    xa = np.concatenate([x, np.ones((200, 1))], 1)
    ref = np.linalg.lstsq(xa, y, rcond=None)[0]
    np.testing.assert_allclose(m.coef, ref[:6], atol=1e-10)
    np.testing.assert_allclose(m.intercept, ref[6], atol=1e-10)


def test_ridge_penalises_coefficients_not_the_intercept():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(100, 4))
    y = 1000.0 + x @ np.array([1.0, -2.0, 0.5, 0.0])
    heavy = fit_ridge(x, y, l2=1e9)           # coefficients shrunk to ~0 ...
    assert np.abs(heavy.coef).max() < 1e-4
    assert heavy.intercept[0] == pytest.approx(y.mean(), rel=1e-6)  # ... the intercept is not
    # The closed form: (Xc'Xc + l2 I) W = Xc'yc on centred data.
    l2 = 3.0
    m = fit_ridge(x, y, l2=l2)
    xc, yc = x - x.mean(0), y - y.mean()
    np.testing.assert_allclose(m.coef[:, 0], np.linalg.solve(xc.T @ xc + l2 * np.eye(4), xc.T @ yc), atol=1e-10)


def test_r2_definition_mean_over_outputs():
    y = np.array([[0.0, 10.0], [1.0, 20.0], [2.0, 30.0], [3.0, 40.0]])
    pred = y.copy()
    pred[:, 1] = 25.0                        # output 1 predicted by its mean: R^2 = 0
    np.testing.assert_allclose(r2_per_output(y, pred), [1.0, 0.0])
    assert r2_score(y, pred) == pytest.approx(0.5)
    pred[:, 0] = y[:, 0] + 1.0               # SSE 4, SST 5
    assert r2_per_output(y, pred)[0] == pytest.approx(1 - 4 / 5)
    const = np.ones((4, 1))
    assert r2_score(const, const) == 1.0 and r2_score(const, const + 1) == 0.0
    # jitter on a constant output (a block at rest) is no variance: 0, not -1e16
    wobble = 256.0 + 1e-13 * np.array([[0.0], [1.0], [-1.0], [0.5]])
    assert r2_score(wobble, np.full((4, 1), 255.0)) == 0.0 and r2_score(wobble, wobble.mean() + 0 * wobble) == 1.0


RAW = state_targets("synthetic", 3)  # a task without named targets: its raw task state, one group


def _synthetic_transitions(rng, episodes=10, per_episode=40, latent=16, state_dim=3, block_dim=10):
    """Latents that determine every probe target linearly (plus a little noise)."""
    m = episodes * per_episode
    z = rng.normal(size=(m, latent))
    z_next = rng.normal(size=(m, latent))
    z_goal = rng.normal(size=(m, latent))
    w_s = rng.normal(size=(latent, state_dim))
    w_a = rng.normal(size=(latent, block_dim))
    block = (z_next - z) @ w_a + 0.3                           # inverse action: linear in [z, z_next]
    tr = Transitions(
        episode=np.repeat(np.arange(episodes), per_episode), step=np.tile(np.arange(per_episode), episodes),
        rows=np.arange(m), next_rows=np.arange(m) + 5, goal_rows=np.arange(m) + 15,
        block=block, task_state=z @ w_s + 5.0 + 1e-3 * rng.normal(size=(m, state_dim)),
        reward=z[:, 0] - 2 * block[:, 1], value=z @ rng.normal(size=latent),
    )
    return tr, z, z_next, z_goal


def test_probes_on_linear_targets_score_about_one():
    tr, z, z_next, z_goal = _synthetic_transitions(np.random.default_rng(2))
    scores = run_probes(tr, z, z_next, z_goal, seed=0, targets=RAW)
    for name in ("state", "inverse_action", "reward", "value"):
        assert scores.r2[name] > 0.999, name
    # The goal probe sees [z_t, z_g], which carries no information about z_t+5: it cannot be ~1.
    assert scores.r2["goal_action"] < 0.5
    assert scores.test_count + scores.train_count == len(tr)
    res = probes_result(scores, tr, RAW)
    assert set(res.metrics) == {f"probe_r2_{p}" for p in PROBES} | {"probe_r2_state_state"}
    assert res.metrics["probe_r2_state"].n == scores.test_count


def test_probes_on_unrelated_latents_score_about_zero_or_below():
    rng = np.random.default_rng(3)
    tr, z, z_next, z_goal = _synthetic_transitions(rng)
    noise = [rng.normal(size=z.shape) for _ in range(3)]
    scores = run_probes(tr, *noise, seed=0, targets=RAW)
    assert all(scores.r2[p] < 0.1 for p in ("state", "inverse_action", "goal_action", "value"))
    # The reward probe also sees a_t, and this synthetic reward is linear in a_t.
    assert scores.r2["reward"] > 0.5


def test_probe_split_is_by_episode_fixed_by_seed():
    eps = np.repeat(np.arange(20), 7)
    a, b = probe_split(eps, seed=4), probe_split(eps, seed=4)
    np.testing.assert_array_equal(a, b)
    assert len(a) == 4 and len(np.unique(a)) == 4 and set(a) <= set(range(20))
    assert not np.array_equal(a, probe_split(eps, seed=5))
    assert len(probe_split(np.array([3, 3, 9]), seed=0)) == 1  # at least one test and one fit episode
    with pytest.raises(InputError):
        probe_split(np.array([2, 2, 2]), seed=0)



def test_pusht_state_targets_hold_the_angle_as_cos_sin_and_mark_velocity():
    t = STATE_TARGETS["pusht"]
    s = np.array([[10.0, 20.0, 30.0, 40.0, 2 * np.pi + 0.5, 7.0, -8.0]])
    np.testing.assert_allclose(t(s), [[10, 20, 30, 40, np.cos(0.5), np.sin(0.5), 7, -8]], atol=1e-12)
    assert [n for n, f in zip(t.names, t.single_frame) if not f] == ["agent_vx", "agent_vy"]
    assert t.group_names() == ("agent", "block", "velocity")
    np.testing.assert_allclose(t.single_frame_features(s), t(s)[:, :6])
    r = STATE_TARGETS["reacher"](np.array([[np.pi - 0.1, 0.3]]))
    np.testing.assert_allclose(r, [[np.cos(np.pi - 0.1), np.sin(np.pi - 0.1), 0.3]])


def test_the_oracle_encoder_reaches_the_perfect_encoder_ceiling_on_pusht(tiny_pusht):
    """The PushT oracle's latent (agent xy, the T's centroid and gyration * (cos, sin)) is an invertible linear
    map of the single-frame outputs: its state probe scores the ceiling, output by output."""
    from dalewm.diagnostics.runner import run_local_spec

    res = run_local_spec(["probes"], {"kind": "oracle", "task": "pusht", "dataset": str(tiny_pusht.path)},
                         tiny_pusht)["probes"]
    names = res.attrs["state_outputs"]
    per_output = res.arrays["r2_per_output_state"][1]
    ceiling = res.arrays["ceiling_r2_per_output_state"][1]
    single = np.asarray(res.attrs["single_frame"])
    assert len(names) == len(per_output) == len(ceiling) == 8
    np.testing.assert_allclose(per_output[single], ceiling[single], atol=1e-6)
    np.testing.assert_array_less(0.999, per_output[:2])  # the agent moves in every episode
    m = res.metrics
    assert m["probe_r2_state_block"].value == pytest.approx(m["probe_ceiling_r2_state_block"].value, abs=1e-6)
    assert m["probe_r2_state"].value == pytest.approx(float(per_output.mean()))
    assert m["probe_ceiling_r2_state"].value == pytest.approx(float(ceiling.mean()))
    # the velocity is not in one frame: the ceiling stays well below 1 there
    assert m["probe_ceiling_r2_state_velocity"].value < 0.9


def test_the_paper_probe_ceiling_tool_scores_the_raw_state_on_a_perfect_encoder(tiny_pusht):
    import json
    import subprocess
    import sys
    from pathlib import Path

    tool = Path(__file__).resolve().parents[3] / "tools" / "paper_state_probe_ceiling.py"
    out = subprocess.run([sys.executable, str(tool), "--dataset", str(tiny_pusht.path), "--format", "json"],
                         check=True, capture_output=True, text=True).stdout
    result = json.loads(out)
    r2 = result["r2_per_raw_output"]
    assert result["task"] == "pusht" and len(r2) == 7
    assert r2[0] == r2[1] == 1.0   # the agent's position is in the frame
    assert result["r2_mean"] == pytest.approx(float(np.mean(r2)), abs=1e-3) and result["r2_mean"] < 1
