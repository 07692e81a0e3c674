"""The report's probe-outputs table: the state probe's R^2 per output, beside a perfect encoder's.

Why: the state probe's mean over outputs hides what a model holds: on PushT the agent's position is
easy, the T's pose is what planning needs, and the velocity is not in one frame at all. This table
shows every output (an output one frame cannot determine is marked *), each arm's mean over its
training seeds at the sweep's last epoch, and the ceiling row: the same probe fitted on a perfect
single-frame encoder on the same split (``dalewm.diagnostics.probes.perfect_encoder_scores``).
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from orchestrator.job_graph import JobKind
from orchestrator.markdown_table import markdown_table
from orchestrator.read_model import ReadModel

CEILING_ROW = "perfect single-frame encoder (ceiling)"


def _fmt(v: float) -> str:
    return f"{v:.3f}" if np.isfinite(v) else "-"


def probe_output_rows(model: ReadModel, sweep: str, last_epoch: dict) -> dict[str, dict]:
    """task -> {'names', 'single_frame', 'arms': arm -> [per-output R^2 of each seed], 'ceiling': [...]}, from the
    units of the read model the report already read."""
    out: dict[str, dict] = {}
    for unit, job in model.units:
        if unit.sweep != sweep or job.kind != JobKind.DIAGNOSE or "probes" not in job.record.get("stages", []):
            continue
        if unit.arm_value is None or unit.epoch != last_epoch.get((sweep, unit.task)):
            continue  # the references: the ceiling row stands for a perfect encoder
        stage = model.store.stage(job.id, "probes")
        names = stage.attrs.get("state_outputs")
        if not names or "r2_per_output_state" not in stage.arrays:
            continue  # a store written before the probes named their outputs
        task = out.setdefault(unit.task, {"names": list(names), "single_frame": list(stage.attrs["single_frame"]),
                                          "arms": defaultdict(list), "ceiling": []})
        if list(names) != task["names"]:
            continue
        task["arms"][unit.arm].append(np.asarray(stage.arrays["r2_per_output_state"][1], dtype=np.float64))
        if "ceiling_r2_per_output_state" in stage.arrays:
            task["ceiling"].append(np.asarray(stage.arrays["ceiling_r2_per_output_state"][1], dtype=np.float64))
    return out


def probe_outputs_section(model: ReadModel, sweep: str, last_epoch: dict, arm_order, task_order) -> list[str]:
    """One table per task: rows the trained arms (mean over training seeds) and the ceiling, columns the
    outputs."""
    lines = []
    for task, d in sorted(probe_output_rows(model, sweep, last_epoch).items(), key=lambda kv: task_order(kv[0])):
        names = [n + ("" if single else "*") for n, single in zip(d["names"], d["single_frame"])]
        rows = []
        for arm in sorted(d["arms"], key=arm_order):
            values = np.mean(d["arms"][arm], axis=0)
            rows.append([arm, str(len(d["arms"][arm])), *map(_fmt, values)])
        if d["ceiling"]:
            # the ceiling depends on the split alone; every model of the task shares it (the first stands for all)
            rows.append([CEILING_ROW, "-", *map(_fmt, d["ceiling"][0])])
        lines += [f"### State probe per output ({task})", "",
                  "Affine ridge probe R² of each state output on the test episodes, mean over the arm's "
                  "training seeds (seeds: how many). Angles are probed as (cos, sin). * marks an output one "
                  "frame cannot determine (a velocity). The ceiling row fits the same probe on a perfect "
                  "single-frame encoder (the unmarked outputs themselves) on the same split.", "",
                  *markdown_table(["variant", "seeds", *names], rows)]
    return lines
