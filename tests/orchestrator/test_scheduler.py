"""The scheduler on a real sweep graph with job functions written here (isolating scheduling from the
science): dependency order, failure blocking dependants, resume, and GPU admission in phases."""

from __future__ import annotations

import threading
import time

from orchestrator.scheduler import BLOCKED, Demand, Outcome, Scheduler
from orchestrator.store import DONE, FAILED, ResultStore
from orchestrator.job_graph import expand
from orchestrator.sweep import parse_sweep
from tests.orchestrator.synthetic import SWEEP


def _graph():
    return expand(parse_sweep(dict(SWEEP), "synth.yaml"))


class Recorder:
    """Job functions that record their order and can fail on request."""

    def __init__(self, fail: set[str] = frozenset(), sleep: float = 0.0):
        self.order, self.fail, self.sleep = [], set(fail), sleep
        self.running, self.peak_gpu, self.lock = {}, 0.0, threading.Lock()

    def runner(self, demand=None):
        def run(job, ctx):
            with self.lock:
                self.order.append(job.id)
                self.running[job.id] = demand(job).gpus if demand else 0.0
                self.peak_gpu = max(self.peak_gpu, sum(self.running.values()))
            time.sleep(self.sleep)
            with self.lock:
                del self.running[job.id]
            if job.id in self.fail:
                raise RuntimeError(f"boom in {job.label}")
            for dep in job.deps:
                ctx.outputs_of(dep)  # upstream outputs are there
            return Outcome(outputs={"ran": job.id})
        return run


def _scheduler(graph, store, rec, demand=lambda j: Demand(1, 0), capacity=Demand(2, 0), order=None):
    runner = rec.runner(demand)
    return Scheduler(graph, store, {k: runner for k in ("collect", "train", "evaluate", "diagnose", "aggregate")},
                     demand, capacity, order=order)


def test_jobs_run_after_their_inputs_and_everything_is_recorded(tmp_path):
    graph = _graph()
    store = ResultStore(tmp_path / "s", writable=True)
    store.create()
    rec = Recorder()
    summary = _scheduler(graph, store, rec).run()
    assert summary.exit_code == 0 and summary.counts() == {DONE: len(graph.jobs)}
    pos = {j: i for i, j in enumerate(rec.order)}
    for job in graph.jobs:
        assert all(pos[d] < pos[job.id] for d in job.deps)
    assert {k: v["state"] for k, v in store.records().items()} == {j.id: DONE for j in graph.jobs}
    assert 0 < summary.busy_s <= summary.wall_s


def test_a_failure_blocks_its_dependants_and_a_rerun_retries_only_what_is_missing(tmp_path):
    graph = _graph()
    store = ResultStore(tmp_path / "s", writable=True)
    store.create()
    bad = graph.of_kind("train")[0]
    summary = _scheduler(graph, store, Recorder(fail={bad.id})).run()
    assert summary.exit_code == 1 and summary.states[bad.id] == FAILED
    dependants = [j.id for j in graph.jobs if bad.id in j.deps]
    assert dependants and all(summary.states[d] == BLOCKED for d in dependants)
    assert store.record(bad.id)["error"].startswith("RuntimeError: boom")
    others = [j.id for j in graph.jobs if j.id not in dependants and j.id != bad.id and j.kind != "aggregate"]
    assert all(summary.states[j] == DONE for j in others)

    rec = Recorder()
    again = _scheduler(graph, store, rec).run()
    assert again.exit_code == 0
    assert sorted(rec.order) == sorted([bad.id, *dependants])
    assert all(again.states[j] == "skipped" for j in others)


def test_gpu_demands_that_cannot_coexist_run_in_phases(tmp_path):
    graph = _graph()
    store = ResultStore(tmp_path / "s", writable=True)
    store.create()

    def demand(job):
        return {"train": Demand(1, 1.0), "evaluate": Demand(1, 0.5), "diagnose": Demand(1, 0.5)}.get(job.kind, Demand(1, 0))

    rec = Recorder(sleep=0.02)
    summary = _scheduler(graph, store, rec, demand, capacity=Demand(8, 1.0)).run()
    assert summary.exit_code == 0 and rec.peak_gpu <= 1.0


def test_a_failed_ray_task_is_reported_by_its_own_error():
    from ray.exceptions import RayTaskError

    from dalewm.errors import InputError
    from orchestrator.scheduler import _headline

    cause = InputError("train config", "preset", "dataset is 64 px, preset tiny needs 32")
    wrapped = RayTaskError("train_job", "Traceback (most recent call last):\n  ...", cause)
    assert _headline(wrapped) == "InputError: train config: preset: dataset is 64 px, preset tiny needs 32"
    assert _headline(ValueError("bad\nmore")) == "ValueError: bad"


def test_a_job_whose_ray_work_was_lost_runs_again_and_a_bug_does_not(tmp_path):
    """A job that fails because Ray lost its worker or node is run again (up to ``retries``); the job's
    own error is recorded at once."""
    import ray.exceptions

    from orchestrator.scheduler import is_lost_work

    graph = _graph()
    store = ResultStore(tmp_path / "s", writable=True)
    store.create()
    lost, bug = graph.of_kind("train")[:2]
    tries: dict[str, int] = {}
    base = Recorder().runner()

    def run(job, ctx):
        tries[job.id] = tries.get(job.id, 0) + 1
        if job.id == lost.id and tries[job.id] == 1:
            raise ray.exceptions.NodeDiedError("node 1234 died")
        if job.id == bug.id:
            raise ValueError("a bug")
        return base(job, ctx)

    summary = Scheduler(graph, store, {k: run for k in ("collect", "train", "evaluate", "diagnose", "aggregate")},
                        lambda j: Demand(1, 0), Demand(2, 0), retries=2).run()
    assert summary.states[lost.id] == DONE and summary.retried == {lost.id: 1} and tries[lost.id] == 2
    assert summary.states[bug.id] == FAILED and tries[bug.id] == 1
    assert is_lost_work(ray.exceptions.RayTaskError("f", "tb", ray.exceptions.WorkerCrashedError()))
    assert not is_lost_work(RuntimeError("boom"))


def test_a_job_waits_while_others_hold_what_it_needs_and_shows_what_it_waits_for(tmp_path):
    """On a shared cluster a job is started only when its demand is free; meanwhile the snapshot (what
    ``status`` and the live view show) lists it as waiting for what it needs, not as running."""
    graph = _graph()
    store = ResultStore(tmp_path / "s", writable=True)
    store.create()
    free = {"cpus": 0.0}  # another sweep holds both CPUs at first
    seen = []

    def cluster():
        return Demand(2, 0), Demand(free["cpus"], 0)

    rec = Recorder()
    sched = Scheduler(graph, store, {k: rec.runner() for k in ("collect", "train", "evaluate", "diagnose",
                                                               "aggregate")},
                      lambda j: Demand(1, 0), Demand(2, 0), cluster=cluster)

    def release():
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not sched.snapshot().get("waiting"):
            time.sleep(0.05)
        seen.append(sched.snapshot())
        free["cpus"] = 2.0

    helper = threading.Thread(target=release)
    helper.start()
    summary = sched.run()
    helper.join()
    snap = seen[0]
    assert not snap["running"] and snap["counts"]["waiting"] == 1 and rec.order[0] == graph.jobs[0].id
    (waiting,) = snap["waiting"].values()
    assert waiting["waiting_for"] == "1 CPU (free now: 0 of 2 CPU; others hold 2 CPU)"
    assert summary.exit_code == 0 and summary.counts() == {DONE: len(graph.jobs)}
