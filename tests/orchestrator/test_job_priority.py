"""Start order: longest critical path first, from the cost estimate's per-job seconds; the scheduler starts
ready jobs in the order it is given and refuses one that does not name every job once."""

from __future__ import annotations

import pytest

from orchestrator.cost_estimate import estimate, job_seconds
from orchestrator.job_graph import expand
from orchestrator.job_priority import critical_path_seconds, start_order
from orchestrator.scheduler import Demand
from orchestrator.store import DONE, ResultStore
from orchestrator.sweep import load_sweep
from tests.orchestrator.test_scheduler import Recorder, _graph, _scheduler
from tests.orchestrator.test_sweep import SWEEPS


def test_job_seconds_sum_to_the_estimate():
    graph = expand(load_sweep(SWEEPS / "pusht_cpu.yaml"))
    seconds = job_seconds([graph])
    est = estimate([graph])
    assert set(seconds) == {j.id for j in graph.jobs}
    assert sum(seconds.values()) == pytest.approx((est.cpu_hours + est.gpu_hours) * 3600)


def test_a_path_is_a_job_and_its_longest_chain_of_dependants():
    graph = expand(load_sweep(SWEEPS / "pusht_cpu.yaml"))
    seconds = job_seconds([graph])
    path = critical_path_seconds(graph, seconds)
    for job in graph.jobs:
        dependants = [path[d.id] for d in graph.jobs if job.id in d.deps]
        assert path[job.id] == pytest.approx(seconds[job.id] + max(dependants, default=0.0))
    order = start_order(graph, seconds)
    label = {j.id: j.label for j in graph.jobs}
    # the oracle's evaluation (no dependant but the aggregate, yet the longest single job) starts before
    # the trainings, which start before any job that only they make ready
    oracle = next(j.id for j in graph.jobs if label[j.id].endswith("oracle (reference) evaluate"))
    trains = [j.id for j in graph.of_kind("train")]
    assert order[0] == graph.of_kind("collect")[0].id and order[1] == oracle
    assert set(order[2:2 + len(trains)]) == set(trains)
    assert order[2:2 + len(trains)] == trains  # ties keep the graph's order


def test_the_scheduler_starts_ready_jobs_in_the_order_given(tmp_path):
    graph = _graph()
    store = ResultStore(tmp_path / "s", writable=True)
    store.create()
    order = [j.id for j in reversed(graph.jobs)]  # any order; only ready jobs can start
    rec = Recorder()
    summary = _scheduler(graph, store, rec, capacity=Demand(1, 0), order=order).run()
    assert summary.counts() == {DONE: len(graph.jobs)}
    deps = {j.id: j.deps for j in graph.jobs}
    done: set[str] = set()
    for started in rec.order:   # one CPU: each start is the first ready job of the order
        ready = [i for i in order if i not in done and all(d in done for d in deps[i])]
        assert started == ready[0]
        done.add(started)


def test_an_order_that_misses_a_job_is_refused(tmp_path):
    graph = _graph()
    store = ResultStore(tmp_path / "s", writable=True)
    with pytest.raises(ValueError, match="every job"):
        _scheduler(graph, store, Recorder(), order=[j.id for j in graph.jobs][1:])
