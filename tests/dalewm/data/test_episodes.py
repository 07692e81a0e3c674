"""Fixed (start, goal) selections: seed and purpose only, held-out episodes only, one unit per trajectory."""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.data.dataset import DatasetWriter, EpisodeRecord, open_dataset
from dalewm.data.episodes import GOAL_OFFSET, as_array, eligible_trajectories, select_start_goals

LENGTHS = (30, 10, 50, 26) * 10  # every fourth-but-one episode (10 rows) is too short for a pair


@pytest.fixture()
def ds(tmp_path):
    rng = np.random.default_rng(0)
    w = DatasetWriter(tmp_path / "ds")
    for n in LENGTHS:
        a = rng.normal(size=(n, 2))
        a[-1] = np.nan
        w.append(EpisodeRecord(np.zeros((n, 8, 8, 3), np.uint8), a, rng.normal(size=(n, 2)), rng.normal(size=(n, 2))))
    w.commit({"task": "tworoom", "policy": "expert", "seed": 0, "resolution": 8, "code_version": "t"})
    return open_dataset(tmp_path / "ds")


def test_pairs_are_valid_and_reproducible(ds):
    val = np.arange(0, 40, 2)
    a = select_start_goals(ds, val, 8, seed=0, purpose="evaluate")
    assert a == select_start_goals(ds, val, 8, seed=0, purpose="evaluate")
    for p in a:
        assert p.episode in val and LENGTHS[p.episode] > GOAL_OFFSET
        assert p.goal == p.start + GOAL_OFFSET < ds.episode_length[p.episode]
    assert as_array(a).shape == (8, 3)


def test_no_two_units_share_a_trajectory_across_seeds(ds):
    val = np.arange(40)  # 30 eligible trajectories
    seeds = [select_start_goals(ds, val, 10, seed=s, purpose="evaluate") for s in (0, 1, 2)]
    trajectories = [p.episode for pairs in seeds for p in pairs]
    assert len(trajectories) == 30 == len(set(trajectories))
    # a seed's selection does not depend on which other seeds a run uses
    assert seeds[2] == select_start_goals(ds, val, 10, seed=2, purpose="evaluate")
    pairs = select_start_goals(ds, val, 30, seed=0, purpose="plan_real")
    assert len({p.episode for p in pairs}) == 30


def test_seed_and_purpose_change_the_selection(ds):
    val = np.arange(40)
    base = select_start_goals(ds, val, 10, seed=0, purpose="plan_real")
    assert base != select_start_goals(ds, val, 10, seed=1, purpose="plan_real")
    assert base != select_start_goals(ds, val, 10, seed=0, purpose="cem_stage")


def test_too_few_trajectories_say_how_many(ds):
    val = np.arange(8)  # 6 eligible
    assert len(eligible_trajectories(ds, val)) == 6
    with pytest.raises(ValueError, match=r"need 12 held-out trajectories .* has 6 \(of 8 held-out and 40 episodes\)"):
        select_start_goals(ds, val, 4, seed=2, purpose="evaluate")
    with pytest.raises(ValueError, match="need 7 held-out"):
        select_start_goals(ds, val, 7, seed=0, purpose="plan_real")
    assert len(select_start_goals(ds, val, 3, seed=1, purpose="evaluate")) == 3


def test_bad_requests(ds):
    with pytest.raises(ValueError, match="positive"):
        select_start_goals(ds, np.array([0]), 0, seed=0, purpose="evaluate")
    with pytest.raises(ValueError, match="longer than 24 steps"):
        select_start_goals(ds, np.array([1]), 1, seed=0, purpose="evaluate")
    with pytest.raises(ValueError, match="non-negative"):
        select_start_goals(ds, np.array([0]), 1, seed=-1, purpose="evaluate")
    with pytest.raises(ValueError, match="purpose"):
        select_start_goals(ds, np.array([0]), 3, seed=0, purpose="nope")
