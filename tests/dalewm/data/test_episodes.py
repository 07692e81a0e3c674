"""Fixed (start, goal) selections: depend on the seed and purpose only, stay inside held-out episodes."""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.data.dataset import DatasetWriter, EpisodeRecord, open_dataset
from dalewm.data.episodes import GOAL_OFFSET, as_array, select_start_goals


@pytest.fixture()
def ds(tmp_path):
    rng = np.random.default_rng(0)
    w = DatasetWriter(tmp_path / "ds")
    for n in (30, 10, 50, 26):
        a = rng.normal(size=(n, 2))
        a[-1] = np.nan
        w.append(EpisodeRecord(np.zeros((n, 8, 8, 3), np.uint8), a, rng.normal(size=(n, 2)), rng.normal(size=(n, 2))))
    w.commit({"task": "tworoom", "policy": "expert", "seed": 0, "resolution": 8, "code_version": "t"})
    return open_dataset(tmp_path / "ds")


def test_pairs_are_valid_and_reproducible(ds):
    val = np.array([0, 1, 3])
    a = select_start_goals(ds, val, 20, seed=7, purpose="evaluate")
    b = select_start_goals(ds, val, 20, seed=7, purpose="evaluate")
    assert a == b
    for p in a:
        assert p.episode in (0, 3)  # episode 1 (10 rows) is shorter than the goal offset
        assert p.goal == p.start + GOAL_OFFSET < ds.episode_length[p.episode]
    assert as_array(a).shape == (20, 3)


def test_seed_and_purpose_change_the_selection(ds):
    val = np.array([0, 2, 3])
    base = select_start_goals(ds, val, 10, seed=0, purpose="plan_real")
    assert base != select_start_goals(ds, val, 10, seed=1, purpose="plan_real")
    assert base != select_start_goals(ds, val, 10, seed=0, purpose="cem_stage")


def test_without_replacement_while_enough_exist(ds):
    pairs = select_start_goals(ds, np.array([2]), 26, seed=0, purpose="evaluate")
    assert len({(p.episode, p.start) for p in pairs}) == 26  # 50 - 24 eligible starts, each once


def test_bad_requests(ds):
    with pytest.raises(ValueError, match="positive"):
        select_start_goals(ds, np.array([0]), 0, seed=0, purpose="evaluate")
    with pytest.raises(ValueError, match="longer than the goal offset"):
        select_start_goals(ds, np.array([1]), 3, seed=0, purpose="evaluate")
    with pytest.raises(ValueError, match="purpose"):
        select_start_goals(ds, np.array([0]), 3, seed=0, purpose="nope")
