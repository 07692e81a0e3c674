"""Goal difficulty: the start-to-goal distances of exactly the episodes that evaluation plans."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dalewm.data.dataset import split_episodes
from dalewm.data.goal_difficulty import episode_quantities, goal_difficulty, main
from dalewm.planning.mpc import evaluation_episodes


def test_quantities_are_those_of_the_evaluation_episodes(tiny_pusht):
    ds = tiny_pusht
    seeds, n = (0, 1), 3
    q = episode_quantities(ds, seeds, n)
    split = split_episodes(ds.num_episodes, seed=0)
    eps = [e for s in seeds for e in evaluation_episodes(ds, split, s, n)]
    assert set(q) == {"block_rotation", "block_translation", "agent_distance", "agent_travel"}
    for i, e in enumerate(eps):
        s, g = e.start_state, e.goal_state
        turn = (g[4] - s[4]) % (2 * math.pi)
        assert q["block_rotation"][i] == pytest.approx(min(turn, 2 * math.pi - turn), abs=1e-12)
        assert q["block_translation"][i] == pytest.approx(math.dist(s[2:4], g[2:4]))
        assert q["agent_distance"][i] == pytest.approx(math.dist(s[:2], g[:2]))
        rows = [ds.state[ds.row(e.dataset_episode, t)] for t in range(e.start, e.goal + 1)]
        travel = sum(math.dist(a[:2], b[:2]) for a, b in zip(rows, rows[1:]))
        assert q["agent_travel"][i] == pytest.approx(travel)
        assert q["agent_travel"][i] >= q["agent_distance"][i] - 1e-9
    assert np.all((q["block_rotation"] >= 0) & (q["block_rotation"] <= math.pi))


def test_summary_has_quartiles_and_the_fraction_beyond_the_angle_tolerance(tiny_pusht):
    q = episode_quantities(tiny_pusht, (0, 1), 3)
    summary = goal_difficulty(tiny_pusht, (0, 1), 3)
    for name, v in q.items():
        row = summary[name]
        assert row["q1"] <= row["median"] <= row["q3"] <= row["max"] and row["n"] == 6
        assert row["median"] == pytest.approx(float(np.median(v)))
    assert summary["block_rotation"]["beyond_pi_9"] == pytest.approx(float(np.mean(q["block_rotation"] > math.pi / 9)))
    assert "beyond_pi_9" not in summary["block_translation"]


def test_cli_prints_json_and_refuses_too_many_episodes(tiny_pusht, capsys):
    assert main(["--dataset", str(tiny_pusht.path), "--episodes", "2", "--eval-seeds", "0", "2",
                 "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["task"] == "pusht" and out["quantities"]["block_rotation"]["n"] == 4
    assert main(["--dataset", str(tiny_pusht.path), "--episodes", "50"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "held-out trajectories" in err[0]


def test_tworoom_has_agent_quantities_only(tiny_tworoom):
    summary = goal_difficulty(tiny_tworoom, (0,), 4)
    assert set(summary) == {"agent_distance", "agent_travel"}
