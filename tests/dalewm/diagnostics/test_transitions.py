"""Held-out transitions: the right frames, action blocks and proxy targets, and encoding each frame once."""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.data.clips import legacy_proxies
from dalewm.data.dataset import DatasetWriter, EpisodeRecord, open_dataset
from dalewm.data.normalization import NormStats
from dalewm.diagnostics.access import Ready
from dalewm.diagnostics.transitions import encode_rows, held_out_transitions


@pytest.fixture()
def ds(tmp_path):
    rng = np.random.default_rng(0)
    w = DatasetWriter(tmp_path / "ds")
    for n in (30, 12, 21):
        a = rng.normal(size=(n, 2))
        a[-1] = np.nan
        pixels = rng.integers(0, 255, size=(n, 8, 8, 3), dtype=np.uint8)
        ts = rng.normal(size=(n, 3))
        w.append(EpisodeRecord(pixels, a, np.concatenate([ts, rng.normal(size=(n, 1))], 1), ts))
    w.commit({"task": "tworoom", "policy": "expert", "seed": 0, "resolution": 8, "code_version": "t"})
    return open_dataset(tmp_path / "ds")


def test_transitions_with_goal_use_the_clip_frames(ds):
    norm = NormStats(np.array([0.5, -1.0]), np.array([2.0, 4.0]), np.zeros(3), np.ones(3))
    tr = held_out_transitions(ds, np.array([0, 1, 2]), norm, max_count=10_000, seed=0, goal_offset=15)
    # Episode 0 (30 rows): t = 0..14; episode 1 (12 rows) is too short; episode 2 (21 rows): t = 0..5.
    assert len(tr) == 15 + 6
    assert set(tr.episode) == {0, 2}
    k = 17                                           # episode 2, t = 2
    e, t = tr.episode[k], tr.step[k]
    assert (e, t) == (2, 2)
    base = ds.episode_offset[2] + 2
    assert (tr.rows[k], tr.next_rows[k], tr.goal_rows[k]) == (base, base + 5, base + 15)
    raw = ds.action[base:base + 5]
    np.testing.assert_allclose(tr.block[k], ((raw - norm.action_mean) / norm.action_std).reshape(-1))
    np.testing.assert_array_equal(tr.task_state[k], ds.task_state[base])
    r, v = legacy_proxies(ds.task_state[[base, base + 5, base + 10, base + 15]])
    assert tr.reward[k] == pytest.approx(r[0]) and tr.value[k] == pytest.approx(v[0])
    assert np.isfinite(tr.block).all()               # never the NaN action of an episode's last row


def test_transitions_without_goal_and_the_cap(ds):
    norm = NormStats(np.zeros(2), np.ones(2), np.zeros(3), np.ones(3))
    full = held_out_transitions(ds, np.array([0, 1, 2]), norm, max_count=10_000, seed=0)
    assert len(full) == 25 + 7 + 16 and full.goal_rows is None and full.reward is None
    capped = held_out_transitions(ds, np.array([0, 1, 2]), norm, max_count=10, seed=3)
    again = held_out_transitions(ds, np.array([0, 1, 2]), norm, max_count=10, seed=3)
    assert len(capped) == 10
    np.testing.assert_array_equal(capped.rows, again.rows)
    assert set(capped.rows) <= set(full.rows) and np.all(np.diff(capped.rows) > 0)


def test_encode_rows_encodes_each_frame_once_in_any_order(ds):
    calls = []

    def encode(obs):
        calls.append(len(obs))
        return Ready(obs.pixels.reshape(len(obs), -1)[:, :4].astype(np.float64))

    rows = np.array([5, 3, 5, 40, 3, 0])
    z = encode_rows(ds, rows, encode, batch=2, in_flight=2)
    assert sum(calls) == 4                           # 4 distinct rows
    np.testing.assert_array_equal(z, ds.pixels[rows].reshape(len(rows), -1)[:, :4])
