"""Wall time of sweeps/smoke.yaml and the share spent outside training, evaluation and diagnostics.

Overhead = Ray start-up + the sweep's wall time during which no job function was running (scheduling,
store writes, the final flush). The store's write time is printed separately (it overlaps running jobs
when jobs run in parallel). A second, resumed run of the same sweep on the same store is timed too:
it must run nothing, so its wall time is pure orchestrator overhead. The figures of a sweep that
succeeded are written to ``bench/results/bench_sweep.json`` (``--results`` elsewhere):

    .venv/bin/python bench/bench_sweep.py [--sweep sweeps/smoke.yaml] [--num-cpus 2] [--store DIR]
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from results_file import add_results_argument, write_results  # noqa: E402
from orchestrator.commands.sweep import execute  # noqa: E402
from orchestrator.store import ResultStore  # noqa: E402
from orchestrator.job_graph import expand  # noqa: E402
from orchestrator.sweep import load_sweep  # noqa: E402
from workers.runtime import init_ray, shutdown_ray  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", default=str(Path(__file__).resolve().parent.parent / "sweeps" / "smoke.yaml"))
    ap.add_argument("--num-cpus", type=int, default=2)
    ap.add_argument("--store", default=None, help="store directory (default: a fresh temporary one)")
    add_results_argument(ap)
    args = ap.parse_args()

    sweep = load_sweep(args.sweep)
    graph = expand(sweep)
    store_dir = Path(args.store) if args.store else Path(tempfile.mkdtemp(prefix="bench_sweep_")) / "store"
    t0 = time.perf_counter()
    ray = init_ray(num_cpus=args.num_cpus)
    ray_start = time.perf_counter() - t0
    try:
        store = ResultStore(store_dir, writable=True)
        store.create()
        first = execute(graph, store, ray, sweep.to_dict(), args.sweep, stream=io.StringIO())
        total = ray_start + first.wall_s
        t1 = time.perf_counter()
        resumed_store = ResultStore(store_dir, writable=True)
        again = execute(graph, resumed_store, ray, sweep.to_dict(), args.sweep, stream=io.StringIO())
        resumed = time.perf_counter() - t1
    finally:
        t2 = time.perf_counter()
        shutdown_ray()
        ray_stop = time.perf_counter() - t2

    overhead = ray_start + first.overhead_s
    by_kind: dict[str, float] = {}
    for job in graph.jobs:
        by_kind[job.kind] = by_kind.get(job.kind, 0.0) + first.job_s.get(job.id, 0.0)
    print(f"sweep {sweep.name}: {len(graph.jobs)} jobs on {args.num_cpus} CPUs, exit {first.exit_code}, "
          f"counts {first.counts()}")
    print(f"total wall            {total:8.1f} s  (Ray start-up {ray_start:.1f} s + sweep {first.wall_s:.1f} s; "
          f"Ray shutdown {ray_stop:.1f} s not counted)")
    print(f"jobs running          {first.busy_s:8.1f} s  (job time summed over parallel jobs "
          f"{sum(first.job_s.values()):.1f} s: " + ", ".join(f"{k} {v:.1f}" for k, v in by_kind.items()) + ")")
    print(f"outside jobs          {overhead:8.1f} s  (Ray start-up {ray_start:.1f} s, scheduling gaps and "
          f"final flush {first.overhead_s:.1f} s)")
    print(f"store writes          {store.writer.write_s:8.2f} s  ({len(graph.jobs)} records, mostly during running jobs)")
    print(f"resumed run           {resumed:8.2f} s  (nothing to run: {again.counts()})")
    print(f"overhead share        {overhead / total:8.1%}  (target < 10%)")
    if first.exit_code != 0:
        return 1
    write_results("bench_sweep", {"total_s": total, "outside_jobs_s": overhead, "ray_start_s": ray_start,
                                  "gaps_and_flush_s": first.overhead_s, "store_write_s": store.writer.write_s,
                                  "resumed_s": resumed}, path=args.results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
