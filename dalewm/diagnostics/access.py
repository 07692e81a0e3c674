"""What the diagnostics need from a world model and from the real world, as two small interfaces.

Why: the same science runs in-process (a WorldModel and a local task) and through Ray (the model
server and the simulation workers). The diagnostics only ever ask for

  model: encode(obs) -> (B, D); latent_costs(start, goal, candidates) -> (R, S);
         plan(requests) -> PlanResults (with snapshots, elites and their predicted final latents)
  real:  final_states(states (N, Ds), raw_actions (N, T, A)) -> (N, Ds) after the T raw actions;
         real_costs: the names of the task's real costs (``paper`` first; PushT adds ``pose``, ``block``);
         reference_costs: costs scored like a latent cost beside them (PushT: ``agent``);
         real_cost(name, final_states, goal_states) -> (N,) for either; task_state(states) -> (N, Dt)

Calls that can run remotely return a ``Pending`` (``.result()`` blocks), so a caller can put model work
and simulator work in flight together; the local implementations compute eagerly and return ``Ready``.
"""

from __future__ import annotations

from typing import Any, Protocol, Sequence

import numpy as np
import torch

from dalewm.envs import task_states
from dalewm.envs.real_costs import real_cost_names, real_costs_batch, reference_cost_names
from dalewm.observations import Observations
from dalewm.planning.model_cost import context_grouped, default_requests_per_call, encode_grouped, goal_cost
from dalewm.planning.planner import plan_mixed
from dalewm.planning.protocol import WorldModel


class Pending(Protocol):
    def result(self) -> Any: ...


class Ready:
    """A value that is already there."""

    def __init__(self, value):
        self._value = value

    def result(self):
        return self._value


class ModelAccess(Protocol):
    def encode(self, obs: Observations) -> Pending: ...

    def latent_costs(self, start: Observations, goal: Observations, candidates: np.ndarray) -> Pending: ...

    def plan(self, requests: Sequence) -> Pending: ...


class RealWorld(Protocol):
    real_costs: tuple[str, ...]
    reference_costs: tuple[str, ...]

    def final_states(self, states: np.ndarray, raw_actions: np.ndarray) -> Pending: ...

    def real_cost(self, name: str, final_states: np.ndarray, goal_states: np.ndarray) -> np.ndarray: ...

    def task_state(self, states: np.ndarray) -> np.ndarray: ...


def _to_numpy(t: torch.Tensor) -> np.ndarray:
    return t.detach().to("cpu", torch.float64).numpy()


class LocalModel:
    """ModelAccess over an in-process WorldModel (a learned model or the oracle) and the CEM planner.

    Latent costs and plans go through the same grouped evaluation as the model server
    (``dalewm.planning.model_cost`` / ``planner``: one request per model call on a CPU), so in-process
    and server numbers agree bit for bit.
    """

    def __init__(self, model: WorldModel, requests_per_call: int | None | str = "auto"):
        self.model = model
        self.per_call = default_requests_per_call(model) if requests_per_call == "auto" else requests_per_call

    @torch.inference_mode()
    def encode(self, obs: Observations) -> Ready:
        return Ready(_to_numpy(self.model.encode(obs)))

    @torch.inference_mode()
    def latent_costs(self, start: Observations, goal: Observations, candidates: np.ndarray) -> Ready:
        context = context_grouped(self.model, start, self.per_call)
        cost = goal_cost(self.model, context, encode_grouped(self.model, goal, self.per_call), self.per_call)
        return Ready(_to_numpy(cost(torch.as_tensor(np.asarray(candidates, dtype=np.float32)))))

    def plan(self, requests: Sequence) -> Ready:
        return Ready(plan_mixed(self.model, list(requests), requests_per_call=self.per_call))


class LocalRealWorld:
    """RealWorld over one in-process task instance (``dalewm.envs.rollout_batch``)."""

    def __init__(self, task):
        self.task = task
        self.real_costs = real_cost_names(task)
        self.reference_costs = reference_cost_names(task)

    def final_states(self, states: np.ndarray, raw_actions: np.ndarray) -> Ready:
        from dalewm.envs.base import rollout_batch

        return Ready(rollout_batch(self.task, states, raw_actions)[:, -1].copy())

    def real_cost(self, name: str, final_states: np.ndarray, goal_states: np.ndarray) -> np.ndarray:
        return real_costs_batch(self.task, name, final_states, goal_states)

    def task_state(self, states: np.ndarray) -> np.ndarray:
        return task_states(self.task, states)
