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
    from dalewm.model.config import PRESETS
    from dalewm.model.objective import VARIANTS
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


def sim_worker_dying_at_start(marker, every_start: bool = False, raises: bool = False):
    """The SimWorker actor (its own code, its process title) with a process that exits inside ``__init__``:
    on the first start only (the start that removes ``marker`` dies), or at every start while ``marker``
    exists (``every_start``: a worker that can never start). ``raises``: ``__init__`` raises instead (bad
    arguments), the process lives on."""
    import os

    import ray

    from workers.sim_worker import SimWorker as Actor

    class SimWorker(Actor.__ray_metadata__.modified_class):   # the plain class under Ray's actor wrapper
        def __init__(self, *args, **kwargs):
            if every_start:
                dies = marker.exists()
            else:
                try:
                    marker.unlink()
                    dies = True
                except FileNotFoundError:
                    dies = False
            if dies and raises:
                raise ValueError("no such simulator")
            if dies:
                os._exit(1)
            super().__init__(*args, **kwargs)

    return ray.remote(num_cpus=1)(SimWorker)


def test_a_worker_that_dies_while_starting_is_replaced_without_a_job_retry(ray_session, baseline, tiny_tworoom,
                                                                           tmp_path, monkeypatch):
    """The oracle's evaluate job, run by the scheduler with the real job runner: the first simulation
    worker to start dies in ``__init__``; the job finishes at its first run with the undisturbed numbers."""
    import workers.evaluation
    from orchestrator.job_graph import expand
    from orchestrator.job_kinds import KINDS, Resources
    from orchestrator.scheduler import DONE, Demand, Outcome, Scheduler
    from orchestrator.store import ResultStore
    from orchestrator.sweep import parse_sweep

    sweep = {"name": "start_fault", "task": "tworoom", "preset": "tiny", "dataset": {"episodes": 300, "max_steps": 60},
             "variants": {"lewm": {}}, "train": {"seeds": [0], "epochs": 1},
             "evaluate": {"episodes": EPISODES, "seeds": list(SEEDS), "references": ["oracle"],
                          "solver": {"samples": CFG.samples, "iterations": CFG.iterations, "elites": CFG.elites}},
             "resources": {"sim_workers": 2, "gpus_per_train": 0, "model_server_gpus": 0}}
    graph = expand(parse_sweep(sweep, "start_fault.yaml"))
    (oracle,) = [job for job in graph.of_kind("evaluate") if job.config.is_reference]
    capacity = Demand(2, 0)
    resources = Resources(graph, capacity)
    runs = []

    def run(job, ctx):
        if job.id == oracle.id:
            runs.append(job.id)
            return KINDS[job.kind].run(job, ctx, resources)
        return Outcome(outputs={"dataset": str(tiny_tworoom.path)} if job.kind == "collect" else {})

    marker = tmp_path / "die-at-start"
    marker.touch()
    monkeypatch.setattr(workers.evaluation, "SimWorker", sim_worker_dying_at_start(marker))
    store = ResultStore(tmp_path / "store", writable=True)
    store.create()
    summary = Scheduler(graph, store, {kind: run for kind in KINDS}, resources.demand, capacity, retries=2).run()
    assert not marker.exists()                    # a worker did die while starting
    assert summary.states[oracle.id] == DONE, summary.errors.get(oracle.id)
    assert summary.retried == {} and runs == [oracle.id]   # no job-level retry spent on it
    stage = store.stage(oracle.id, "evaluate")
    for key in ("success", "steps_to_success", "final_cost", "pairs"):
        assert np.array_equal(stage.arrays[key][1], baseline[0].arrays[key][1]), key
    assert stage.metrics["online_success"].value == baseline[0].metrics["online_success"].value


@pytest.mark.parametrize("raises", [False, True], ids=["process_dies_at_every_start", "init_raises"])
def test_a_worker_that_cannot_start_fails_the_evaluation_once_naming_it(ray_session, tiny_tworoom, tmp_path,
                                                                        monkeypatch, raises):
    """Bounded: a process that dies at every start is replaced ``max_failures`` times, an ``__init__`` that
    raises not at all; then one clear error that the scheduler does not take for lost work (no job retry)."""
    import workers.evaluation
    from orchestrator.scheduler import is_lost_work

    marker = tmp_path / "never-starts"
    marker.touch()
    monkeypatch.setattr(workers.evaluation, "SimWorker", sim_worker_dying_at_start(marker, every_start=True,
                                                                                   raises=raises))
    report = {}
    with pytest.raises(workers.evaluation.WorkerStartError) as caught:
        workers.evaluation.evaluate_reference("greedy", tiny_tworoom.path, SEEDS, EPISODES, workers=1,
                                              max_failures=1, report=report)
    if raises:
        assert "cannot start" in str(caught.value) and "no such simulator" in str(caught.value)
        assert report.get("worker_start_failures", 0) == 0
    else:
        assert "simulation worker 0 died while starting, 2 times" in str(caught.value)
        assert report["worker_start_failures"] == 1
    assert not is_lost_work(caught.value)
