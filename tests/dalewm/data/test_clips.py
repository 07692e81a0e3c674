"""Training clips: frame offsets, action blocks, normalisation and no leakage across the split."""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.data.clips import ClipDataset, legacy_proxies
from dalewm.data.dataset import DatasetWriter, EpisodeRecord, open_dataset, split_episodes
from dalewm.data.normalization import ActionNormalizer, NormStats


@pytest.fixture()
def counting_dataset(tmp_path):
    """Episodes whose pixels, actions and states encode (episode, step), so clips can be checked by hand."""
    w = DatasetWriter(tmp_path / "ds")
    for e, n in enumerate((22, 16, 30, 18, 40, 25, 19, 21, 35, 17)):
        steps = np.arange(n)
        pixels = np.zeros((n, 8, 8, 3), dtype=np.uint8)
        pixels[:, 0, 0, 0] = e
        pixels[:, 0, 0, 1] = steps
        action = np.stack([e * 100.0 + steps, -steps.astype(float)], 1)
        action[-1] = np.nan
        state = np.stack([np.full(n, e), steps, steps * 0.01], 1).astype(float)
        w.append(EpisodeRecord(pixels, action, state, state.copy()))
    w.commit({"task": "tworoom", "policy": "expert", "seed": 0, "resolution": 8, "code_version": "t"})
    return open_dataset(tmp_path / "ds")


def test_clip_offsets_and_blocks_by_hand(counting_dataset):
    ds = counting_dataset
    stats = NormStats(np.zeros(2), np.ones(2), np.zeros(3), np.ones(3))
    clips = ClipDataset(ds, np.array([2]), stats)
    assert len(clips) == 30 - 15  # starts 0..14 of a 30-step episode
    item = clips[4]  # episode 2, start 4
    assert item["pixels"][:, 0, 0, 0].tolist() == [2, 2, 2, 2]
    assert item["pixels"][:, 0, 0, 1].tolist() == [4, 9, 14, 19]
    blocks = item["actions"].numpy()
    assert blocks.shape == (3, 10)
    # block k holds raw actions 4+5k .. 8+5k, interleaved (a_x, a_y) per raw step
    for k in range(3):
        raw = np.arange(4 + 5 * k, 9 + 5 * k)
        np.testing.assert_array_equal(blocks[k].reshape(5, 2), np.stack([200.0 + raw, -raw], 1))
    assert item["task_state"][:, 1].tolist() == [4, 9, 14, 19]


def test_clip_actions_are_z_scored_with_given_stats(counting_dataset):
    ds = counting_dataset
    split = split_episodes(ds.num_episodes, seed=0)
    stats = ds.norm_stats(split.train)
    item = ClipDataset(ds, split.train, stats)[0]
    norm = ActionNormalizer(stats.action_mean, stats.action_std, np.full(2, -1e9), np.full(2, 1e9))
    e = int(split.train[0])
    raw = ds.action[ds.episode_offset[e]: ds.episode_offset[e] + 15]
    np.testing.assert_allclose(item["actions"].numpy(), norm.to_blocks(raw), rtol=1e-6)
    np.testing.assert_allclose(norm.to_raw(norm.to_blocks(raw)), raw)


def test_no_validation_episode_in_training_clips(counting_dataset):
    ds = counting_dataset
    split = split_episodes(ds.num_episodes, seed=1)
    clips = ClipDataset(ds, split.train, ds.norm_stats(split.train))
    seen = {int(clips[i]["pixels"][0, 0, 0, 0]) for i in range(len(clips))}
    assert seen == set(split.train.tolist()) - {e for e in split.train if ds.episode_length[e] < 16}
    assert not seen & set(split.val.tolist())


def test_short_episodes_give_no_clips(counting_dataset):
    with pytest.raises(ValueError, match="long enough"):
        ClipDataset(counting_dataset, np.array([]), NormStats(np.zeros(2), np.ones(2), np.zeros(3), np.ones(3)))
    clips = ClipDataset(counting_dataset, np.array([1]), NormStats(np.zeros(2), np.ones(2), np.zeros(3), np.ones(3)))
    assert len(clips) == 1  # 16 rows: exactly one clip


def test_legacy_proxies_match_the_paper_formula():
    s = np.array([[0.0, 0.0, 3.0], [3.0, 4.0, -3.0], [6.0, 8.0, 0.5]])
    r, v = legacy_proxies(s)
    wrap = lambda a: (a + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
    expected_r = [-10.0 - 0.1 * abs(wrap(2.5)), -5.0 - 0.1 * abs(wrap(-3.5)), 0.0]
    np.testing.assert_allclose(r, expected_r)
    np.testing.assert_allclose(v, [expected_r[0] + 0.99 * expected_r[1], expected_r[1], 0.0])
    r2, _ = legacy_proxies(s[:, :2])  # 2-D states: no angle term
    np.testing.assert_allclose(r2, [-10.0, -5.0, 0.0])
