"""The Zarr dataset layout, its atomic commit, validation on open, and the trajectory split."""

from __future__ import annotations

import numpy as np
import pytest
import zarr

from dalewm.data.dataset import (EPISODE_ARRAYS, STEP_ARRAYS, DatasetWriter, EpisodeRecord, open_dataset,
                                 split_episodes)
from dalewm.errors import InputError


def _episode(rng, length: int, res: int = 8) -> EpisodeRecord:
    action = rng.normal(size=(length, 2))
    action[-1] = np.nan
    return EpisodeRecord(rng.integers(0, 256, (length, res, res, 3), dtype=np.uint8), action,
                         rng.normal(size=(length, 3)), rng.normal(size=(length, 2)), success=1)


def _write(path, lengths=(20, 25, 30)):
    rng = np.random.default_rng(0)
    w = DatasetWriter(path)
    eps = [_episode(rng, n) for n in lengths]
    for ep in eps:
        w.append(ep)
    w.commit({"task": "tworoom", "policy": "expert", "seed": 0, "resolution": 8, "code_version": "test"})
    return eps


def test_layout_offsets_and_round_trip(tmp_path):
    eps = _write(tmp_path / "ds")
    ds = open_dataset(tmp_path / "ds")
    assert ds.episode_length.tolist() == [20, 25, 30]
    assert ds.episode_offset.tolist() == [0, 20, 45]
    group = zarr.open_group(str(tmp_path / "ds"), mode="r")
    for name, dims in {**STEP_ARRAYS, **EPISODE_ARRAYS}.items():
        assert tuple(group[name].metadata.dimension_names) == dims
    e = 1
    rows = slice(ds.episode_offset[e], ds.episode_offset[e] + ds.episode_length[e])
    np.testing.assert_array_equal(ds.pixels[rows], eps[e].pixels)
    np.testing.assert_array_equal(ds.state[rows], eps[e].state)
    assert np.isnan(ds.action[rows][-1]).all() and np.isfinite(ds.action[rows][:-1]).all()
    assert np.asarray(group["step_index"][rows]).tolist() == list(range(25))
    assert set(np.asarray(group["episode_index"][rows]).tolist()) == {1}
    np.testing.assert_array_equal(ds.frames(np.array([44, 3, 20])), ds.pixels[[44, 3, 20]])
    assert ds.attrs["complete"] is True and len(ds.attrs["fingerprint"]) == 16


def test_fingerprint_depends_on_content(tmp_path):
    _write(tmp_path / "a")
    _write(tmp_path / "b")
    _write(tmp_path / "c", lengths=(20, 25, 31))
    fp = [open_dataset(tmp_path / n).attrs["fingerprint"] for n in "abc"]
    assert fp[0] == fp[1] != fp[2]


def test_uncommitted_dataset_is_invisible(tmp_path):
    out = tmp_path / "ds"
    w = DatasetWriter(out)
    w.append(_episode(np.random.default_rng(0), 10))
    assert not out.exists()  # an interrupted collection leaves only a hidden staging directory
    with pytest.raises(InputError, match="no such dataset"):
        open_dataset(out)
    w.abort()
    assert list(tmp_path.iterdir()) == []


def test_refuses_non_empty_out_unless_overwrite(tmp_path):
    _write(tmp_path / "ds")
    with pytest.raises(InputError, match="not empty"):
        DatasetWriter(tmp_path / "ds")
    _write_over = DatasetWriter(tmp_path / "ds", overwrite=True)
    _write_over.append(_episode(np.random.default_rng(1), 12))
    _write_over.commit({"task": "tworoom", "policy": "random", "seed": 1, "resolution": 8, "code_version": "t"})
    assert open_dataset(tmp_path / "ds").episode_length.tolist() == [12]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_open_rejects_missing_array_and_incomplete(tmp_path):
    _write(tmp_path / "ds")
    group = zarr.open_group(str(tmp_path / "ds"), mode="r+")
    del group["task_state"]
    with pytest.raises(InputError, match="task_state: dataset is missing this array"):
        open_dataset(tmp_path / "ds")
    _write(tmp_path / "ds2")
    zarr.open_group(str(tmp_path / "ds2"), mode="r+").attrs["complete"] = False
    with pytest.raises(InputError, match="incomplete"):
        open_dataset(tmp_path / "ds2")
    with pytest.raises(InputError, match="not a readable Zarr group|not a dataset"):
        open_dataset(tmp_path)


def test_split_is_fixed_by_seed_and_disjoint():
    a, b, c = split_episodes(50, seed=3), split_episodes(50, seed=3), split_episodes(50, seed=4)
    assert a.val.tolist() == b.val.tolist() and a.val.tolist() != c.val.tolist()
    assert len(a.val) == 5 and len(a.train) == 45
    assert not set(a.train) & set(a.val) and sorted([*a.train, *a.val]) == list(range(50))
    assert len(split_episodes(3).val) == 1
    with pytest.raises(ValueError):
        split_episodes(1)


def test_norm_stats_exclude_rows_without_action(tmp_path):
    _write(tmp_path / "ds")
    ds = open_dataset(tmp_path / "ds")
    stats = ds.norm_stats(np.array([0, 2]))
    rows = np.r_[0:19, 45:74]
    np.testing.assert_allclose(stats.action_mean, ds.action[rows].mean(0))
    np.testing.assert_allclose(stats.task_state_std, ds.task_state[rows].std(0))
