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


def _scheduler(graph, store, rec, demand=lambda j: Demand(1, 0), capacity=Demand(2, 0)):
    runner = rec.runner(demand)
    return Scheduler(graph, store, {k: runner for k in ("collect", "train", "evaluate", "diagnose", "aggregate")},
                     demand, capacity)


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
