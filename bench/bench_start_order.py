"""Makespan of a finished sweep replayed in the graph's order and in the sweep's start order.

The sweep starts ready jobs longest critical path first (``orchestrator.job_priority``, weighted by the
cost estimate's seconds per job). This replays a sweep whose every job has finished in a store: the real
scheduler, the sweep's own resource demands on ``--cpus`` CPUs, each job a sleep of its recorded
``duration_s`` divided by ``--speedup``, once in the graph's order (the order before) and once in the start
order. The recorded durations were measured in the run that made the store, so a job that ran beside
different neighbours in the replay would have taken somewhat other times; the replay compares the two
orders on the same durations.

    .venv/bin/python bench/bench_start_order.py --sweep sweeps/pusht_cpu.yaml --store runs/pusht_cpu
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from orchestrator.cost_estimate import job_seconds  # noqa: E402
from orchestrator.job_graph import expand  # noqa: E402
from orchestrator.job_kinds import KINDS, Resources  # noqa: E402
from orchestrator.job_priority import start_order  # noqa: E402
from orchestrator.scheduler import Demand, Outcome, Scheduler  # noqa: E402
from orchestrator.store import DONE, ResultStore  # noqa: E402
from orchestrator.sweep import load_sweep  # noqa: E402


def recorded_durations(graph, store_dir: str) -> dict[str, float]:
    """Job id -> the duration_s its finished record holds; every job of the graph must have one."""
    records = ResultStore(store_dir).records()
    missing = [j.label for j in graph.jobs if (records.get(j.id) or {}).get("state") != DONE]
    if missing:
        raise SystemExit(f"{store_dir}: {len(missing)} jobs of the sweep have not finished there "
                         f"(first: {missing[0]}); run the sweep on it first")
    return {j.id: float(records[j.id]["duration_s"]) for j in graph.jobs}


def replay(graph, durations: dict[str, float], cpus: int, speedup: float, order: list[str] | None) -> dict:
    """Run the graph with the real scheduler, every job sleeping its duration / speedup."""
    started: list[str] = []

    def run(job, ctx):
        started.append(job.label)
        time.sleep(durations[job.id] / speedup)
        return Outcome(outputs={})

    resources = Resources(graph, Demand(float(cpus), 0.0))
    with tempfile.TemporaryDirectory(prefix="bench_start_order_") as tmp:
        store = ResultStore(Path(tmp) / "store", writable=True)
        store.create()
        sched = Scheduler(graph, store, {str(k): run for k in KINDS}, resources.demand, Demand(float(cpus), 0.0),
                          max_threads=cpus + 2, order=order)
        summary = sched.run()
    assert summary.exit_code == 0, summary.counts()
    return {"makespan_s": summary.wall_s * speedup, "started": started}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", required=True)
    ap.add_argument("--store", required=True, help="a store on which the sweep has finished")
    ap.add_argument("--cpus", type=int, default=2)
    ap.add_argument("--speedup", type=float, default=100.0, help="recorded seconds per replayed second")
    args = ap.parse_args()

    graph = expand(load_sweep(args.sweep))
    durations = recorded_durations(graph, args.store)
    work = sum(durations.values())
    rows = [("graph order (before)", replay(graph, durations, args.cpus, args.speedup, None)),
            ("longest critical path first (now)",
             replay(graph, durations, args.cpus, args.speedup, start_order(graph, job_seconds([graph]))))]
    print(f"{graph.sweep.name}: {len(graph.jobs)} jobs, {work:,.0f} s of recorded job time, {args.cpus} CPUs, "
          f"replayed {args.speedup:g}x faster")
    print(f"{'order':36s} {'makespan s':>11s} {'x before':>9s}  first five started")
    base = rows[0][1]["makespan_s"]
    for name, r in rows:
        print(f"{name:36s} {r['makespan_s']:11,.0f} {r['makespan_s'] / base:9.3f}  {', '.join(r['started'][:5])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
