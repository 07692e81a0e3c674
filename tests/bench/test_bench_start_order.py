"""bench/bench_start_order.py replays a sweep with the real scheduler, so it cannot rot. The replay here
uses the cost estimate's seconds as the durations of pusht_cpu.yaml's jobs, sped up so that it takes
seconds; it asserts on which jobs start first (deterministic), never on wall time."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from orchestrator.cost_estimate import job_seconds
from orchestrator.job_graph import expand
from orchestrator.job_priority import critical_path_seconds, start_order
from orchestrator.sweep import load_sweep

ROOT = Path(__file__).resolve().parents[2]


def _bench():
    spec = importlib.util.spec_from_file_location("bench_start_order", ROOT / "bench" / "bench_start_order.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_replay_starts_the_long_oracle_before_the_trainings_only_in_the_new_order(tmp_path):
    bench = _bench()
    graph = expand(load_sweep(ROOT / "sweeps" / "pusht_cpu.yaml"))
    seconds = job_seconds([graph])
    speedup = sum(seconds.values()) / 4.0          # the whole replay in a few seconds
    before = bench.replay(graph, seconds, 2, speedup, None)
    now = bench.replay(graph, seconds, 2, speedup, start_order(graph, seconds))
    # collection holds both CPUs (collect_workers: 2); then two one-CPU jobs start
    assert before["started"][0] == now["started"][0] == "pusht data"
    assert set(before["started"][1:3]) == {"pusht lewm s0", "pusht lewm s1"}
    assert set(now["started"][1:3]) == {"pusht oracle (reference) evaluate", "pusht lewm s0"}
    assert sorted(before["started"]) == sorted(now["started"]) == sorted(j.label for j in graph.jobs)
    longest = max(critical_path_seconds(graph, seconds).values())   # no order beats the longest chain
    assert before["makespan_s"] >= longest and now["makespan_s"] >= longest


def test_a_store_without_the_finished_sweep_is_refused(tmp_path):
    from orchestrator.store import ResultStore

    store = ResultStore(tmp_path / "s", writable=True)
    store.create()
    graph = expand(load_sweep(ROOT / "sweeps" / "pusht_cpu.yaml"))
    with pytest.raises(SystemExit, match="have not finished"):
        _bench().recorded_durations(graph, str(tmp_path / "s"))
