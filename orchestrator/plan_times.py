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

from dalewm.planning.actions import FRAMESKIP
from orchestrator.query import _units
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


def episode_plans(steps_to_success: np.ndarray, budget: int, receding_horizon: int) -> int:
    """The plans an evaluation's episodes made: each plan executes ``receding_horizon`` blocks of
    ``FRAMESKIP`` raw steps, a solved episode (steps > 0) stops at its success step, an unsolved one at
    the budget."""
    steps = np.where(np.asarray(steps_to_success) > 0, steps_to_success, budget)
    return int(np.ceil(steps / (receding_horizon * FRAMESKIP)).sum())


def plan_times(store: ResultStore, sweeps: list[str] | None = None) -> dict[tuple[str, str, str, str], PlanTime]:
    """(sweep, task, arm, solver label) -> its evaluate jobs' time and plans, over training seeds and epochs;
    evaluations without a solver (references that do not plan) or without stored steps are left out."""
    out: dict[tuple[str, str, str, str], PlanTime] = {}
    for unit, job, rec in _units(store):
        if job["kind"] != "evaluate" or unit.solver is None or (sweeps is not None and unit.sweep not in sweeps):
            continue
        stage = store.stage(job["id"], "evaluate")
        if "steps_to_success" not in stage.arrays or not rec.get("duration_s"):
            continue
        c = job["config"]
        t = out.setdefault((unit.sweep, unit.task, unit.arm, unit.solver), PlanTime())
        t.jobs += 1
        t.plans += episode_plans(stage.arrays["steps_to_success"][1], int(c["budget"]),
                                 int(c["solver"]["receding_horizon"]))
        t.seconds += float(rec["duration_s"])
    return out
