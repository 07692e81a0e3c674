"""Training clips: 4 frames at raw offsets 0, 5, 10, 15 and the action blocks between them.

Each item is a dict of tensors:
  pixels  uint8 (F, R, R, 3)          frames at offsets 0, s, 2s, ... (F = num_frames, s = frameskip)
  actions float32 (F - 1, s * A)      block k = the s raw actions from frame k to frame k + 1, z-scored
  task_state float32 (F, Dt)          diagnostic states of the frames (raw units)
  reward, value float32 (F,)          the paper's legacy reward / value proxies (appendix A)
Only episodes passed in ``episodes`` contribute, so a trajectory-level split cannot leak.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset as TorchDataset

from dalewm.data.dataset import Dataset
from dalewm.data.normalization import NormStats
from dalewm.envs.base import wrap_angle

GAMMA = 0.99


def legacy_proxies(task_state: np.ndarray, gamma: float = GAMMA) -> tuple[np.ndarray, np.ndarray]:
    """Reward / value proxies of the paper's all-heads checkpoint, goal = the clip's final frame.

    r_t = -||s_t[:2] - s_g[:2]|| - 0.1 d_angle(s_t[2], s_g[2]) (the angle term only when the state has a
    third coordinate) and V_t = sum_{k >= t} gamma^(k - t) r_k over the clip's frames. As the paper notes,
    on the PushT layout these indices are the agent position and the block x, not the block pose: the
    proxy is reproduced as used, an implementation-specific target.
    """
    s = np.asarray(task_state, dtype=np.float64)
    goal = s[..., -1:, :]
    r = -np.linalg.norm(s[..., :2] - goal[..., :2], axis=-1)
    if s.shape[-1] > 2:
        r = r - 0.1 * np.abs(wrap_angle(s[..., 2] - goal[..., 2]))
    v = np.zeros_like(r)
    acc = np.zeros(r.shape[:-1])
    for t in range(r.shape[-1] - 1, -1, -1):
        acc = r[..., t] + gamma * acc
        v[..., t] = acc
    return r, v


def clip_starts(ds: Dataset, episodes: np.ndarray, span: int) -> np.ndarray:
    """(episode, start step) of every clip covering raw steps start .. start + span inside an episode."""
    out = [np.stack([np.full(max(0, n), e), np.arange(max(0, n))], 1)
           for e in np.asarray(episodes) for n in [int(ds.episode_length[e]) - span]]
    out = [o for o in out if len(o)]
    return np.concatenate(out).astype(np.int64) if out else np.zeros((0, 2), dtype=np.int64)


class ClipDataset(TorchDataset):
    def __init__(self, ds: Dataset, episodes: np.ndarray, stats: NormStats, num_frames: int = 4,
                 frameskip: int = 5):
        if num_frames < 2:
            raise ValueError("a clip needs at least 2 frames")
        self.ds, self.stats = ds, stats
        self.num_frames, self.frameskip = num_frames, frameskip
        self.span = (num_frames - 1) * frameskip
        self.starts = clip_starts(ds, episodes, self.span)
        if len(self.starts) == 0:
            raise ValueError(f"no episode is long enough for a clip of {self.span + 1} raw steps")
        self._frame_offsets = np.arange(num_frames) * frameskip
        self._action_offsets = np.arange(self.span)

    def __len__(self) -> int:
        return len(self.starts)

    def rows(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        e, t = self.starts[i]
        base = self.ds.episode_offset[e] + t
        return base + self._frame_offsets, base + self._action_offsets

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        frame_rows, action_rows = self.rows(i)
        raw = self.ds.action[action_rows]
        z = (raw - self.stats.action_mean) / self.stats.action_std
        blocks = z.reshape(self.num_frames - 1, self.frameskip * raw.shape[-1])
        ts = self.ds.task_state[frame_rows]
        reward, value = legacy_proxies(ts)
        return {
            "pixels": torch.from_numpy(self.ds.pixels[frame_rows]),
            "actions": torch.from_numpy(blocks.astype(np.float32)),
            "task_state": torch.from_numpy(ts.astype(np.float32)),
            "reward": torch.from_numpy(reward.astype(np.float32)),
            "value": torch.from_numpy(value.astype(np.float32)),
        }
