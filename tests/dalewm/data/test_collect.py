"""Collection: per-episode seeds make a dataset independent of how it is split over workers."""

from __future__ import annotations

import numpy as np

from dalewm.data.collect import CollectConfig, chunk_indices, collect_range, episode_seed, write_dataset
from dalewm.data.dataset import open_dataset


def test_episode_seeds_are_distinct_and_stable():
    seeds = [episode_seed(0, i) for i in range(100)]
    assert len(set(seeds)) == 100
    assert seeds == [episode_seed(0, i) for i in range(100)]
    assert episode_seed(1, 0) != episode_seed(0, 0)


def test_collect_range_does_not_depend_on_chunking():
    cfg = CollectConfig(task="tworoom", policy="expert", episodes=4, resolution=16, seed=3, max_steps=30)
    together = collect_range(cfg, [0, 1, 2, 3])
    apart = collect_range(cfg, [2, 3]) + collect_range(cfg, [0, 1])
    apart = [apart[2], apart[3], apart[0], apart[1]]
    for a, b in zip(together, apart):
        np.testing.assert_array_equal(a.pixels, b.pixels)
        np.testing.assert_array_equal(a.state, b.state)
        np.testing.assert_array_equal(a.action, b.action)


def test_episode_rows_are_consistent():
    cfg = CollectConfig(task="tworoom", policy="random", episodes=1, resolution=16, seed=0, max_steps=12)
    (ep,) = collect_range(cfg, [0])
    assert len(ep) == 13 and ep.pixels.dtype == np.uint8 and ep.pixels.shape[1:] == (16, 16, 3)
    assert np.isnan(ep.action[-1]).all() and np.all(np.abs(ep.action[:-1]) <= 1)
    np.testing.assert_array_equal(ep.task_state, ep.state)  # TwoRoom: the diagnostic state is the state


def test_out_of_order_chunks_are_written_in_episode_order(tmp_path):
    cfg = CollectConfig(task="tworoom", policy="random", episodes=5, resolution=16, seed=1, max_steps=10)
    chunks = [([3, 4], collect_range(cfg, [3, 4])), ([0], collect_range(cfg, [0])), ([1, 2], collect_range(cfg, [1, 2]))]
    write_dataset(cfg, tmp_path / "a", iter(chunks))
    write_dataset(cfg, tmp_path / "b", ((i, collect_range(cfg, i)) for i in chunk_indices(5, 5)))
    a, b = open_dataset(tmp_path / "a"), open_dataset(tmp_path / "b")
    assert a.attrs["fingerprint"] == b.attrs["fingerprint"]
    np.testing.assert_array_equal(a.state, b.state)


def test_one_and_two_ray_workers_give_the_same_dataset(tmp_path, ray_session):
    from workers.collector import collect_dataset

    cfg = CollectConfig(task="tworoom", policy="expert", episodes=6, resolution=16, seed=5, max_steps=30)
    one = open_dataset(collect_dataset(cfg, tmp_path / "one", workers=1))
    two = open_dataset(collect_dataset(cfg, tmp_path / "two", workers=2))
    assert one.attrs["fingerprint"] == two.attrs["fingerprint"]
    np.testing.assert_array_equal(one.pixels, two.pixels)
    np.testing.assert_array_equal(one.action, two.action)
    assert one.attrs["task"] == "tworoom" and one.attrs["policy"] == "expert" and one.attrs["seed"] == 5
    assert one.attrs["resolution"] == 16 and one.attrs["code_version"]
