"""The oracle world model: the simulator itself, with the task's diagnostic state as its latent.

Its latent is ``task.task_state`` of the full simulator state carried in ``Observations.state`` (the
pixels are ignored), its context is the full simulator state, and its rollout runs the simulator
(``dalewm.envs.rollout_batch`` on a private task instance) on the raw actions that the candidate
blocks decode to, returning the task state after each block of ``frameskip`` raw steps. Its latent
cost is therefore the squared L2 distance of task states, i.e. the squared real cost wherever the
task's real cost is the plain L2 of task states (PushT, TwoRoom, Cube; Reacher's real cost wraps the
shoulder angle, the latent difference does not): it ranks candidates as the real cost does, so
planning quality with it depends only on the planner. Everything is float64 and exact.
"""

from __future__ import annotations

import numpy as np
import torch

from dalewm.data.normalization import NormStats
from dalewm.envs import make, rollout_batch, task_states
from dalewm.planning.actions import FRAMESKIP, task_normalizer
from dalewm.planning.protocol import Observations


class OracleWorldModel:
    """The WorldModel protocol backed by the simulator of ``task_name``."""

    batch_invariant = True  # every candidate is simulated on its own: batching changes no bit

    def __init__(self, task_name: str, resolution: int, norm: NormStats, frameskip: int = FRAMESKIP):
        self.task = make(task_name, resolution=int(resolution))
        self.task_name = task_name
        self.resolution = int(resolution)
        self.norm = norm
        self.normalizer = task_normalizer(self.task, norm, frameskip)
        self.frameskip = int(frameskip)
        self.latent_dim = int(self.task.task_state_dim)
        self.block_dim = self.normalizer.block_dim
        self.device = torch.device("cpu")

    @classmethod
    def for_dataset(cls, ds, split_seed: int = 0) -> "OracleWorldModel":
        """The oracle for a dataset's task, with the action statistics of its training split."""
        from dalewm.data.dataset import split_episodes

        split = split_episodes(ds.num_episodes, seed=split_seed)
        return cls(ds.task, ds.resolution, ds.norm_stats(split.train))

    def _check(self, obs: Observations) -> np.ndarray:
        if obs.state.shape[1] != self.task.state_dim:
            raise ValueError(f"{self.task_name} oracle: states must have {self.task.state_dim} columns, "
                             f"got {obs.state.shape[1]}")
        return np.asarray(obs.state, dtype=np.float64)

    def encode(self, obs: Observations) -> torch.Tensor:
        """The task states of the observations' simulator states, (B, task_state_dim) float64."""
        return torch.from_numpy(task_states(self.task, self._check(obs)))

    def context(self, obs: Observations) -> torch.Tensor:
        """The full simulator states, (R, state_dim) float64."""
        return torch.from_numpy(self._check(obs).copy())

    def rollout(self, context: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Simulate every candidate from its request's state: (R, S, H, block_dim) -> (R, S, H, task_state_dim)."""
        states = np.asarray(torch.as_tensor(context).cpu().numpy(), dtype=np.float64)
        blocks = np.asarray(torch.as_tensor(actions).cpu().numpy(), dtype=np.float64)
        shapes_ok = blocks.ndim == 4 and blocks.shape[-1] == self.block_dim
        if not shapes_ok or states.shape != (blocks.shape[0], self.task.state_dim):
            raise ValueError(f"{self.task_name} oracle: need context (R, {self.task.state_dim}) and actions "
                             f"(R, S, H, {self.block_dim}), got {states.shape} and {blocks.shape}")
        r, s, h, _ = blocks.shape
        raw = self.normalizer.to_raw(blocks).reshape(r * s, h * self.frameskip, self.task.action_dim)
        traj = rollout_batch(self.task, np.repeat(states, s, axis=0), raw)
        ends = traj[:, self.frameskip - 1::self.frameskip].reshape(r * s * h, self.task.state_dim)
        return torch.from_numpy(task_states(self.task, ends).reshape(r, s, h, self.latent_dim))

    def close(self) -> None:
        self.task.close()
