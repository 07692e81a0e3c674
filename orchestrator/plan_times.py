"""Seconds per plan of a sweep's evaluations, per arm and solver: what each solver costs at its budget in
the sweep itself. Read from the evaluate jobs' own wall time and the plans their episodes made (a solved
episode stops early, so plans are counted from its steps, not assumed). The wall time also holds the
episodes' simulation and rendering and the checkpoint load, and a job may have run beside another on
shared cores, so the figures compare solvers within one sweep; ``bench/bench_solvers.py`` times planning
alone."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orchestrator.cost_estimate import plans_per_episode
from orchestrator.job_graph import JobKind
from orchestrator.read_model import ReadModel, read
from orchestrator.store import ResultStore


@dataclass
class PlanTime:
    """The summed wall time and plans of one (sweep, task, arm, solver)'s evaluate jobs."""
    jobs: int = 0
    plans: int = 0
    seconds: float = 0.0

    @property
    def per_plan(self) -> float:
        return self.seconds / self.plans if self.plans else math.nan


def episode_plans(steps_to_success: np.ndarray, budget: int, solver) -> int:
    """The plans an evaluation's episodes made: a solved episode (steps > 0) plans until its success step,
    an unsolved one until the budget (``cost_estimate.plans_per_episode``, the estimate's own rule)."""
    return sum(plans_per_episode(int(s) if s > 0 else budget, solver) for s in np.ravel(steps_to_success))


def plan_times(store: ResultStore | ReadModel,
               sweeps: list[str] | None = None) -> dict[tuple[str, str, str, str], PlanTime]:
    """(sweep, task, arm, solver label) -> its evaluate jobs' time and plans, over training seeds and epochs;
    evaluations without a solver (references that do not plan) or without stored steps are left out.
    ``store``: a store, or the read model of one that the caller has read already."""
    model = read(store)
    out: dict[tuple[str, str, str, str], PlanTime] = {}
    plans: dict[str, int | None] = {}   # job id -> its plans: a job two sweeps share is read once
    for unit, job in model.units:
        if job.kind != JobKind.EVALUATE or unit.solver is None or (sweeps is not None and unit.sweep not in sweeps):
            continue
        if job.id not in plans:
            stage = model.store.stage(job.id, "evaluate")
            plans[job.id] = (episode_plans(stage.arrays["steps_to_success"][1], job.config.budget, job.config.solver)
                             if "steps_to_success" in stage.arrays else None)
        if plans[job.id] is None or not job.record.get("duration_s"):
            continue
        t = out.setdefault((unit.sweep, unit.task, unit.arm, unit.solver), PlanTime())
        t.jobs += 1
        t.plans += plans[job.id]
        t.seconds += float(job.record["duration_s"])
    return out
