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
