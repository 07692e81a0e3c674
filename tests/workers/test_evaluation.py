"""Online evaluation through Ray: result layout, fixed episodes, and real actor faults (ray.kill)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from dalewm.data.dataset import split_episodes
from dalewm.data.episodes import as_array, select_start_goals
from dalewm.envs import make
from dalewm.errors import InputError
from dalewm.planning.actions import task_normalizer
from dalewm.planning.cem import CEMConfig
from dalewm.planning.mpc import evaluation_episodes, run_episodes
from dalewm.planning.oracle import OracleWorldModel
from dalewm.planning.planner import LocalPlanner

CFG = CEMConfig(samples=32, iterations=4, elites=5)
SEEDS = (0, 1)
EPISODES = 6
_names = itertools.count()


def oracle_spec(ds) -> dict:
    return {"kind": "oracle", "task": "tworoom", "dataset": str(ds.path)}


@pytest.fixture(scope="module")
def baseline(ray_session, tiny_tworoom):
    """An undisturbed evaluation of the oracle, and its run report."""
    from workers.evaluation import evaluate

    report = {}
    result = evaluate(oracle_spec(tiny_tworoom), tiny_tworoom.path, SEEDS, EPISODES, 2, CFG, report=report)
    return result, report


def test_result_layout_and_metric(baseline, tiny_tworoom):
    result, report = baseline
    assert result.stage == "evaluate"
    dims, success = result.arrays["success"]
    assert dims == ("eval_seed", "episode") and success.shape == (2, EPISODES) and success.dtype == bool
    assert result.arrays["steps_to_success"][1].shape == (2, EPISODES)
    assert result.arrays["pairs"][0] == ("eval_seed", "episode", "pair_field")
    steps = result.arrays["steps_to_success"][1]
    assert np.all((steps == -1) == ~success) and np.all(steps[success] >= 1) and np.all(steps <= 50)
    per_seed = 100.0 * success.mean(axis=1)
    metric = result.metrics["online_success"]
    assert metric.value == pytest.approx(per_seed.mean()) and metric.n == 2 * EPISODES
    assert result.attrs["online_success_per_seed"] == pytest.approx(per_seed.tolist())
    assert result.attrs["unit"] == "percent" and result.attrs["eval_seeds"] == list(SEEDS)
    assert metric.value >= 75.0  # the oracle solves most TwoRoom episodes
    # the pairs are the fixed selection of the held-out split
    split = split_episodes(tiny_tworoom.num_episodes, seed=0)
    for i, seed in enumerate(SEEDS):
        expect = as_array(select_start_goals(tiny_tworoom, split.val, EPISODES, seed, "evaluate"))
        assert np.array_equal(result.arrays["pairs"][1][i], expect)
    assert report["server"]["plans_served"] >= 2 * EPISODES and report.get("worker_failures", 0) == 0


def test_numbers_equal_the_in_process_run(baseline, tiny_tworoom):
    result, _ = baseline
    split = split_episodes(tiny_tworoom.num_episodes, seed=0)
    oracle = OracleWorldModel.for_dataset(tiny_tworoom)
    task = make("tworoom", resolution=tiny_tworoom.resolution)
    for i, seed in enumerate(SEEDS):
        local = run_episodes(task, evaluation_episodes(tiny_tworoom, split, seed, EPISODES),
                             task_normalizer(task, oracle.norm), CFG, LocalPlanner(oracle))
        assert result.arrays["success"][1][i].tolist() == [r.success for r in local]
        assert result.arrays["final_cost"][1][i].tolist() == [r.final_cost for r in local]


def test_every_model_gets_the_same_episodes(ray_session, baseline, tiny_tworoom):
    from dalewm.model.config import PRESETS, VARIANTS
    from dalewm.model.latent_world_model import LatentWorldModel
    from dalewm.model.world_model import LeWorldModel
    from workers.evaluation import evaluate

    module = LeWorldModel(PRESETS["tiny"], 2, VARIANTS["dalewm"], seed=1)
    split = split_episodes(tiny_tworoom.num_episodes, seed=0)
    spec = {"kind": "instance", "model": LatentWorldModel(module), "task": "tworoom",
            "norm": tiny_tworoom.norm_stats(split.train)}
    learned = evaluate(spec, tiny_tworoom.path, SEEDS, EPISODES, 1,
                       CEMConfig(samples=8, iterations=2, elites=2))
    assert np.array_equal(learned.arrays["pairs"][1], baseline[0].arrays["pairs"][1])
    assert learned.attrs["model"]["name"] == "LatentWorldModel"


def test_a_killed_simulation_worker_has_its_episodes_rerun(ray_session, baseline, tiny_tworoom):
    from workers.evaluation import evaluate

    name = f"evalkill{next(_names)}"
    killed = []

    def kill_first_worker(done, total):
        if not killed:
            actor = ray_session.get_actor(f"{name}/sim0.0")
            ray_session.kill(actor, no_restart=True)
            killed.append(done)

    report = {}
    result = evaluate(oracle_spec(tiny_tworoom), tiny_tworoom.path, SEEDS, EPISODES, 2, CFG,
                      progress=kill_first_worker, chunk_episodes=2, name=name, report=report)
    assert killed and report["worker_failures"] >= 1
    for key in ("success", "steps_to_success", "final_cost", "pairs"):
        assert np.array_equal(result.arrays[key][1], baseline[0].arrays[key][1]), key
    assert result.metrics["online_success"] == baseline[0].metrics["online_success"]


def test_a_killed_model_server_restarts_and_nothing_is_lost(ray_session, baseline, tiny_tworoom):
    from workers.evaluation import evaluate

    name = f"evalserver{next(_names)}"
    first = {}

    def kill_server(done, total):
        if not first:
            server = ray_session.get_actor(f"{name}/server")
            first.update(ray_session.get(server.ready.remote()))
            ray_session.kill(server, no_restart=False)

    report = {}
    result = evaluate(oracle_spec(tiny_tworoom), tiny_tworoom.path, SEEDS, EPISODES, 2, CFG,
                      progress=kill_server, chunk_episodes=2, name=name, report=report)
    assert first and report["server"]["pid"] != first["pid"]  # the stats come from a restarted server
    for key in ("success", "steps_to_success", "final_cost", "pairs"):
        assert np.array_equal(result.arrays[key][1], baseline[0].arrays[key][1]), key


def test_bad_arguments_are_input_errors(ray_session, tiny_tworoom, tmp_path):
    from workers.evaluation import evaluate

    spec = oracle_spec(tiny_tworoom)
    with pytest.raises(InputError, match="episodes"):
        evaluate(spec, tiny_tworoom.path, SEEDS, 0, 1, CFG)
    with pytest.raises(InputError, match="eval-seeds"):
        evaluate(spec, tiny_tworoom.path, (1, 1), 2, 1, CFG)
    with pytest.raises(InputError, match="no such dataset"):
        evaluate(spec, tmp_path / "missing", SEEDS, 2, 1, CFG)
    with pytest.raises(InputError, match="kind"):
        evaluate({"kind": "mystery"}, tiny_tworoom.path, SEEDS, 2, 1, CFG)
    bad = {"kind": "instance", "model": OracleWorldModel("pusht", 32, tiny_tworoom.norm_stats([0])), "task": "pusht",
           "norm": tiny_tworoom.norm_stats([0])}
    with pytest.raises(InputError, match="the model is for pusht"):
        evaluate(bad, tiny_tworoom.path, SEEDS, 2, 1, CFG)
    with pytest.raises(InputError, match="no such file"):
        evaluate({"kind": "checkpoint", "path": str(tmp_path / "none.ckpt")}, tiny_tworoom.path, SEEDS, 2, 1, CFG)
