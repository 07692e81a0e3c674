"""Scripted pick-and-place expert for Cube: OGBench's own Markov oracle, seeded and with action noise.

OGBench generates its cube datasets with ``CubeMarkovOracle``, a state machine over the gripper and
cube poses (move above the cube, descend, grasp, lift, move above the target, descend, release,
move away to a random final pose). This policy wraps that oracle unchanged, feeding it OGBench's
info dictionary for the current state, and adds what a dataset needs here:

- the target is the episode's goal, ``Cube.goal_xyz(state)`` (OGBench's mocap target), which
  ``Cube.reset(seed)`` draws from the episode seed; the recorded states therefore carry the goal
  the expert was aiming for;
- every random choice (the oracle's final arm pose, the action noise) comes from
  ``(seed, episode_seed)``, so an episode is the same in every worker (the oracle alone would use
  NumPy's global generator);
- Gaussian action noise (std ``noise``, as OGBench's data generation adds) varies the demonstrations.

``done`` is the oracle's own end (final pose reached, or 200 of its steps); ``succeeded`` is
OGBench's success rule against the episode goal. ``python -m dalewm.data.experts.cube`` measures
the success rate.
"""

from __future__ import annotations

import argparse

import numpy as np
from ogbench.manipspace.oracles.markov.cube_markov import CubeMarkovOracle

from dalewm.envs.cube import SUCCESS_DISTANCE

EPISODE_LIMIT = 200  # raw steps; OGBench's cube-single episodes are 200 steps too


class CubeExpert:
    """Policy protocol: ``reset(task, episode_seed)``, ``act(task, state) -> raw action`` (5-D)."""

    def __init__(self, seed: int = 0, noise: float = 0.1, min_norm: float = 0.4):
        self.seed = int(seed)
        self.noise = float(noise)
        self.min_norm = float(min_norm)
        self._oracle: CubeMarkovOracle | None = None
        self._rng: np.random.Generator | None = None

    def reset(self, task, episode_seed: int) -> None:
        """Start an episode on ``task`` (a ``Cube`` already reset for this episode)."""
        self._rng = np.random.default_rng(np.random.SeedSequence([self.seed, int(episode_seed)]))
        env = task.ogbench_env
        oracle = CubeMarkovOracle(env=env, min_norm=self.min_norm)
        saved = np.random.get_state()
        try:
            oracle.reset(None, task.oracle_info(task.get_state()))
        finally:
            np.random.set_state(saved)  # the oracle's draws from the global generator are replaced below
        oracle._final_pos = self._rng.uniform(*env._arm_sampling_bounds)
        oracle._final_yaw = self._rng.uniform(-np.pi, np.pi)
        self._oracle = oracle

    def act(self, task, state: np.ndarray) -> np.ndarray:
        if self._oracle is None:
            raise RuntimeError("CubeExpert.act before reset")
        action = np.asarray(self._oracle.select_action(None, task.oracle_info(state)), dtype=np.float64)
        if self.noise > 0:
            action = action + self._rng.normal(0.0, self.noise, size=action.shape)
        return np.clip(action, task.action_low, task.action_high)

    def done(self, task, state: np.ndarray) -> bool:
        return self._oracle is not None and bool(self._oracle.done)

    def succeeded(self, task, state: np.ndarray) -> bool:
        """Whether the cube of ``state`` lies within 0.04 m of the episode goal."""
        return bool(np.linalg.norm(task.task_state(state) - task.goal_xyz(state)) <= SUCCESS_DISTANCE)


def success_rate(episodes: int = 100, seed: int = 0, limit: int = EPISODE_LIMIT, noise: float = 0.1) -> float:
    """Fraction of episodes (reset seeds 0..episodes-1) ending with the cube within 4 cm of the goal."""
    from dalewm.envs.cube import Cube

    task = Cube(resolution=32)
    expert = CubeExpert(seed=seed, noise=noise)
    wins = 0
    try:
        for episode in range(episodes):
            state = task.reset(episode)
            expert.reset(task, episode)
            for _ in range(limit):
                state = task.step(expert.act(task, state))
                if expert.done(task, state):
                    break
            wins += expert.succeeded(task, state)
    finally:
        task.close()
    return wins / episodes


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="Success rate of the scripted Cube expert")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--limit", type=int, default=EPISODE_LIMIT, help="raw steps per episode at most")
    parser.add_argument("--noise", type=float, default=0.1, help="std of the Gaussian action noise")
    a = parser.parse_args()
    rate = success_rate(a.episodes, a.seed, a.limit, a.noise)
    print(f"cube expert: {rate:.1%} success over {a.episodes} episodes (limit {a.limit} steps, noise {a.noise})")
