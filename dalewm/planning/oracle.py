"""The oracle world model: the simulator itself, with the task's diagnostic state as its latent.

Its context is the full simulator state carried in ``Observations.state`` (the pixels are ignored)
and its rollout runs the simulator (``dalewm.envs.rollout_batch`` on a private task instance) on the
raw actions that the candidate blocks decode to, returning the latent after each block of
``frameskip`` raw steps. Its latent cost is the square of one of the task's real costs (``cost``):

* ``paper``: the latent is ``task.task_state`` and the cost its squared L2, the squared paper real
  cost wherever that is the plain L2 of task states (PushT, TwoRoom, Cube; Reacher's real cost wraps
  the shoulder angle, the latent difference does not).
* ``pose`` (PushT, its default): the latent is ``pusht.pose_latent`` (agent position and the T's
  pose embedding) and the cost the squared pose cost. The paper's 7-D cost cannot see the block's
  angle (0.001% of it on random candidates), so an oracle planning on it fails with the block at the
  goal position and the angle off.

It ranks candidates exactly as that real cost does; whether it solves the evaluation episodes is then
a property of the planner, the cost and the episodes, which is why every evaluation runs it as a
reference. Everything is float64 and exact.
"""

from __future__ import annotations

import numpy as np
import torch

from dalewm.data.normalization import NormStats
from dalewm.envs import make, rollout_batch, task_states
from dalewm.envs.real_costs import PAPER, POSE, check_real_cost
from dalewm.observations import Observations
from dalewm.planning.actions import FRAMESKIP, task_normalizer

ORACLE_COST = {"pusht": POSE}
"""The real cost each task's oracle plans on when none is named (``paper`` for tasks not listed)."""


def oracle_cost(task_name: str, cost: str | None = None) -> str:
    """The real cost an oracle of ``task_name`` plans on: ``cost``, or the task's default."""
    return cost or ORACLE_COST.get(task_name, PAPER)


def oracle_latent_dim(task_name: str, cost: str | None = None) -> int:
    """The latent width of the oracle of ``task_name`` planning on ``cost`` (without building it)."""
    from dalewm.envs import task_class
    from dalewm.envs.pusht import POSE_LATENT_DIM

    return POSE_LATENT_DIM if oracle_cost(task_name, cost) == POSE else int(task_class(task_name).task_state_dim)


class OracleWorldModel:
    """The WorldModel protocol backed by the simulator of ``task_name``."""

    batch_invariant = True  # every candidate is simulated on its own: batching changes no bit
    differentiable = False  # a simulator: no gradient solver can plan with it

    def __init__(self, task_name: str, resolution: int, norm: NormStats, frameskip: int = FRAMESKIP,
                 cost: str | None = None):
        self.task = make(task_name, resolution=int(resolution))
        self.task_name = task_name
        self.cost = check_real_cost(self.task, oracle_cost(task_name, cost))
        if self.cost not in (PAPER, POSE):
            raise ValueError(f"{task_name} oracle: no latent for real cost {self.cost!r}")
        self.resolution = int(resolution)
        self.norm = norm
        self.normalizer = task_normalizer(self.task, norm, frameskip)
        self.frameskip = int(frameskip)
        self.latent_dim = oracle_latent_dim(task_name, self.cost)
        self.block_dim = self.normalizer.block_dim
        self.device = torch.device("cpu")

    @classmethod
    def for_dataset(cls, ds, split_seed: int = 0, cost: str | None = None) -> "OracleWorldModel":
        """The oracle for a dataset's task, with the action statistics of its training split."""
        from dalewm.data.dataset import split_episodes

        split = split_episodes(ds.num_episodes, seed=split_seed)
        return cls(ds.task, ds.resolution, ds.norm_stats(split.train), cost=cost)

    def _latent(self, states: np.ndarray) -> np.ndarray:
        if self.cost == POSE:
            from dalewm.envs.pusht import pose_latent

            return pose_latent(states)
        return task_states(self.task, states)

    @property
    def latent_cost(self):
        """None for the paper cost (the protocol's squared L2); the squared pose cost for ``pose``."""
        if self.cost == PAPER:
            return None
        from dalewm.envs.pusht import pose_latent_distance

        return lambda final, goal: pose_latent_distance(final, goal) ** 2

    def _check(self, obs: Observations) -> np.ndarray:
        if obs.state.shape[1] != self.task.state_dim:
            raise ValueError(f"{self.task_name} oracle: states must have {self.task.state_dim} columns, "
                             f"got {obs.state.shape[1]}")
        return np.asarray(obs.state, dtype=np.float64)

    def encode(self, obs: Observations) -> torch.Tensor:
        """The latents of the observations' simulator states, (B, latent_dim) float64."""
        return torch.from_numpy(self._latent(self._check(obs)))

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
        return torch.from_numpy(self._latent(ends).reshape(r, s, h, self.latent_dim))

    def close(self) -> None:
        self.task.close()
