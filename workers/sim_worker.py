"""Simulation workers: CPU actors that run MPC evaluation episodes and roll out action sequences.

A worker keeps one task instance per task name (made on first use, reset with a per-worker seed).
One instance is enough for any number of episodes: ``set_state`` is exact, so an episode's course is
the same whether it has a simulator of its own or shares one (``dalewm.planning.mpc.run_episodes``
restores each episode's state before rendering or stepping it).

``run_episodes`` steps its episodes in lock-step and asks the model server for the plans of all
active episodes in one call, so that the server can merge them (and those of other workers) into
one batch. ``run_controller`` runs the same episodes with a model-free reference controller
(``dalewm.planning.references``), no model server involved. ``rollout`` serves the diagnostics: real
final states of given raw action sequences.
"""

from __future__ import annotations

import os

import numpy as np
import ray

from dalewm.data.normalization import NormStats
from dalewm.envs import make, rollout_batch
from dalewm.planning.actions import task_normalizer
from dalewm.planning.solvers import SolverConfig
from dalewm.planning.mpc import BUDGET, EpisodeResult, EpisodeSpec, run_episodes
from dalewm.planning.references import make_controller, run_controller_episodes


@ray.remote(num_cpus=1)
class SimWorker:
    def __init__(self, resolution: int = 64, seed: int = 0):
        os.environ.setdefault("MUJOCO_GL", "egl")
        self.resolution, self.seed = int(resolution), int(seed)
        self._tasks: dict = {}
        self.episodes_run = 0

    def _task(self, name: str):
        if name not in self._tasks:
            task = make(name, resolution=self.resolution)
            task.reset(self.seed * 1000 + len(self._tasks))
            self._tasks[name] = task
        return self._tasks[name]

    def ready(self) -> dict:
        return {"pid": os.getpid(), "resolution": self.resolution, "seed": self.seed}

    def run_episodes(self, task_name: str, server, model_key: str, episodes: list[EpisodeSpec],
                     solver: SolverConfig, norm: NormStats, budget: int = BUDGET,
                     warm_start: bool = False) -> dict[tuple[int, int], EpisodeResult]:
        """Run ``episodes`` against the model server, planned by ``solver``; results keyed by (eval_seed, episode)."""
        task = self._task(task_name)

        def planner(requests):
            return ray.get(server.plan.remote(model_key, list(requests)))

        results = run_episodes(task, episodes, task_normalizer(task, norm), solver, planner, budget=budget,
                               warm_start=warm_start)
        self.episodes_run += len(results)
        return {r.key: r for r in results}

    def run_controller(self, task_name: str, controller: str, episodes: list[EpisodeSpec],
                       budget: int = BUDGET) -> dict[tuple[int, int], EpisodeResult]:
        """Run ``episodes`` with the reference controller ``controller``; results keyed by (eval_seed, episode)."""
        results = run_controller_episodes(self._task(task_name), episodes, make_controller(controller), budget=budget)
        self.episodes_run += len(results)
        return {r.key: r for r in results}

    def rollout(self, task_name: str, states: np.ndarray, raw_actions: np.ndarray,
                return_all: bool = False) -> np.ndarray:
        """Final states (N, state_dim) of raw action sequences (N, T, A) from full states (N, state_dim);
        with ``return_all`` the states after every step, (N, T, state_dim)."""
        states = np.asarray(states, dtype=np.float64)
        traj = rollout_batch(self._task(task_name), states, np.asarray(raw_actions, dtype=np.float64))
        if return_all:
            return traj
        return traj[:, -1].copy() if traj.shape[1] else states.copy()

    def close(self) -> None:
        for task in self._tasks.values():
            task.close()
        self._tasks.clear()
