"""A sweep with ``evaluate.solver.goal_start`` is refused (one line, exit 2, nothing written) where an arm or
the oracle reference has no goal-action head, and plans the arms that have one."""

from __future__ import annotations

import pytest
import yaml

from dalewm.errors import InputError
from orchestrator.cli import main
from orchestrator.job_graph import expand
from orchestrator.sweep import parse_sweep

BASE = {
    "name": "g", "task": "tworoom", "preset": "tiny", "baseline": "dalewm",
    "dataset": {"episodes": 80, "max_steps": 40},
    "variants": {"dalewm": {}, "all_heads": {}},
    "train": {"seeds": [0], "epochs": 1},
    "evaluate": {"episodes": 2, "seeds": [0], "references": ["greedy"],
                 "solver": {"samples": 16, "iterations": 2, "elites": 4, "goal_start": True}},
}


def test_arms_with_a_goal_head_plan_with_a_goal_start():
    graph = expand(parse_sweep(BASE, "g.yaml"))
    solvers = [j.config.solver for j in graph.jobs if j.kind == "evaluate" and j.config.solver is not None]
    assert len(solvers) == 2 and all(s.goal_start for s in solvers)


@pytest.mark.parametrize("change, reason", [
    ({"variants": {"lewm": {}, "dalewm": {}}}, "variant lewm"),
    ({"variants": {"inverse_only": {}, "dalewm": {}}}, "variant inverse_only"),
    ({"evaluate": {**BASE["evaluate"], "references": ["oracle", "greedy"]}}, "the oracle"),
])
def test_a_goal_start_without_a_goal_head_is_refused(tmp_path, capsys, change, reason):
    data = {**BASE, **change}
    with pytest.raises(InputError) as info:
        parse_sweep(data, "g.yaml")
    assert info.value.field == "evaluate.solver" and reason in info.value.reason
    assert "goal-action head" in info.value.reason
    path = tmp_path / "g.yaml"
    path.write_text(yaml.safe_dump(data))
    store = tmp_path / "store"
    assert main(["sweep", str(path), "--store", str(store), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "goal-action head" in err, err
    assert not store.exists()


def test_the_goal_head_control_is_a_solver_of_the_grid_beside_the_goal_started_cem():
    cem = {"samples": 16, "iterations": 2, "elites": 4}
    grid = [cem, {**cem, "goal_start": True}, {"kind": "goal_head"}]
    data = {**BASE, "variants": {"lewm": {}, "dalewm": {}}, "baseline": "dalewm",
            "evaluate": {**BASE["evaluate"], "solver": grid}}
    graph = expand(parse_sweep(data, "g.yaml"))
    planned = [(j.label, j.config.solver.kind) for j in graph.of_kind("evaluate") if j.config.solver is not None]
    # DA-LeWM is planned by all three on the same episodes; LeWM has no goal head: the plain CEM alone
    assert sorted((label.split()[1], kind) for label, kind in planned) == [
        ("dalewm", "cem"), ("dalewm", "cem"), ("dalewm", "goal_head"), ("lewm", "cem")]
    control = next(j for j in graph.of_kind("evaluate") if j.config.solver and j.config.solver.kind == "goal_head")
    assert control.config.solver.candidates_per_plan == 1 and control.config.solver.receding_horizon == 1
    assert control.label.endswith("evaluate goal_head")
    # it scores no population: no CEM-stage diagnosis runs with it
    diagnosed = expand(parse_sweep({**data, "diagnostics": {"run": ["cem_stage"], "cem_pairs": 3}}, "g.yaml"))
    stage_solvers = [j.config.diagnostics.solver.kind for j in diagnosed.of_kind("diagnose")]
    assert stage_solvers and set(stage_solvers) == {"cem"}
