"""``orchestrator sweep SWEEP.yaml``: run a sweep on Ray into a result store (resuming a previous run).

The sweep writes the store only while it holds the store's lock (``orchestrator.store_lock``): a second
writer is refused naming the first, or waits with ``--wait``. Once it holds the lock it removes what dead
writers left and refuses to let its name hide another definition's results unless ``--replace``.
"""

from __future__ import annotations

import sys

from dalewm.errors import InputError

DEFAULT_STORE = "runs/store"


def register(sub) -> None:
    p = sub.add_parser("sweep", help="run a sweep file on Ray into the result store")
    p.add_argument("sweep_file", metavar="SWEEP.yaml", nargs="?",
                   help="a sweep file, or a directory whose *.yaml files run in name order (e.g. sweeps/paper)")
    p.add_argument("--schema", action="store_true",
                   help="print the JSON Schema of sweep files (for editors) and stop")
    p.add_argument("--store", default=DEFAULT_STORE, help=f"result store directory (default {DEFAULT_STORE})")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--local", action="store_true", help="embedded Ray on this machine (the default)")
    where.add_argument("--address", default=None, help="join the Ray cluster at ADDR")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the embedded Ray (default: all cores)")
    p.add_argument("--preset", default=None, help="run at another model preset (e.g. small on CPUs)")
    p.add_argument("--dry-run", action="store_true", help="print the job table and its cost estimate and stop")
    p.add_argument("--wait", action="store_true",
                   help="if another orchestrator is writing the store, wait for it to finish instead of exiting 2")
    p.add_argument("--replace", action="store_true",
                   help="let this definition take over a sweep name that names another definition in the store")
    p.set_defaults(run=run)


def job_table(graph, store_dir: str) -> str:
    """One line per job: kind, id, state in the store (done / failed / to run), label."""
    from pathlib import Path

    from orchestrator.store import ResultStore

    records = {}
    from dalewm.object_storage import is_remote

    if is_remote(store_dir) or (Path(store_dir) / "zarr.json").exists():
        try:
            records = ResultStore(store_dir).records()
        except InputError:
            if not is_remote(store_dir):
                raise   # a remote store not made yet: every job is to run
    lines = [f"{'kind':<9}  {'job id':<26}  {'state':<7}  label"]
    for job in graph.jobs:
        rec = records.get(job.id)
        state = rec["state"] if rec else "to run"
        lines.append(f"{job.kind:<9}  {job.id:<26}  {state:<7}  {job.label}")
    to_run = sum(1 for j in graph.jobs if (records.get(j.id) or {}).get("state") != "done")
    lines.append(f"{len(graph.jobs)} jobs, {to_run} to run")
    return "\n".join(lines)


def check_name(graph, store, replace: bool, where: str) -> None:
    """Refuse a sweep name that already names another definition in ``store``: readers show the newest
    definition per name, so running this one would hide the other's results."""
    current = store.current_sweep_id(graph.sweep.name)
    if current is not None and current != graph.sweep_id() and not replace:
        raise InputError(where, "name", f"{graph.sweep.name!r} already names sweep {current} in {store.location}, "
                                        f"not this definition ({graph.sweep_id()}); pass --replace to make this "
                                        f"one the current {graph.sweep.name!r}, or rename it")


def _claim(lock, runs, store, args) -> None:
    """Become the store's one writer (or wait, or exit 2 naming the writer), then check every sweep's name
    (a remote store's working copy is brought up to date first: another writer may have finished meanwhile)."""
    lock.acquire()
    store.refresh()
    store.records()   # a damaged job record is bad input: one line and exit 2 before Ray starts
    for path, _, graph in runs:
        check_name(graph, store, args.replace, str(path))


def _reap_dead_runtime(store) -> None:
    """End what the embedded Ray runtime of a killed earlier writer of ``store`` left running (its agents
    outlive it by a minute or two), and say so."""
    from orchestrator.store_lock import RAY_FILE
    from workers import ray_leftovers

    reaped = ray_leftovers.reap(store.root / RAY_FILE)
    if reaped is not None and reaped.processes:
        names = ", ".join(sorted({name for _, name in reaped.processes}))
        sys.stderr.write(f"orchestrator: stopped {len(reaped.processes)} processes left by the Ray runtime of a "
                         f"dead run (pid {reaped.driver_pid}): {names}\n")


def sweep_files(path: str) -> list:
    """The sweep files ``path`` names: itself, or a directory's ``*.yaml`` in name order (one command
    runs a set such as ``sweeps/paper/``)."""
    from pathlib import Path

    p = Path(path)
    if not p.is_dir():
        return [p]
    files = sorted(p.glob("*.yaml"))
    if not files:
        raise InputError(str(p), "", "a directory without sweep files (*.yaml)")
    return files


def mixed_numerics(graph, records: dict, current: str) -> str | None:
    """A warning when finished jobs of ``graph`` ran their model work on another matmul path than
    ``current`` (dalewm.numerics): the two agree to float32 rounding, not bit for bit, so a resumed sweep
    would mix numbers that a rerun from scratch on one path would not give."""
    others: dict[str, int] = {}
    for job in graph.jobs:
        rec = records.get(job.id) or {}
        ran = (rec.get("provenance") or {}).get("numerics")
        if rec.get("state") == "done" and ran and ran != current:
            others[ran] = others.get(ran, 0) + 1
    if not others:
        return None
    before = ", ".join(f"{n} on {p!r}" for p, n in sorted(others.items()))
    return (f"orchestrator: sweep {graph.sweep.name!r} mixes matmul paths: finished jobs ran {before}, this run "
            f"uses {current!r} (the paths agree to float32 rounding, not bit for bit; DALEWM_FAST_MATMUL=0 or 1 "
            f"picks one, see dalewm/numerics.py)")


def execute(graph, store, ray, definition: dict, source: str, stream=None, halt=None):
    """Run ``graph`` on the initialised ``ray`` into ``store``; returns the scheduler's RunSummary.
    ``halt()`` returning a reason stops admitting jobs (the store's lock was lost)."""
    from orchestrator.cost_estimate import job_seconds
    from orchestrator.job_kinds import Resources, reads_store, reusable, runners
    from orchestrator.job_priority import start_order
    from orchestrator.scheduler import Demand, Scheduler
    from orchestrator.status_view import StatusView

    def cluster() -> tuple[Demand, Demand]:
        total, free = ray.cluster_resources(), ray.available_resources()
        return (Demand(float(total.get("CPU", 0)), float(total.get("GPU", 0))),
                Demand(float(free.get("CPU", 0)), float(free.get("GPU", 0))))

    capacity = cluster()[0]
    capacity = Demand(capacity.cpus or 1.0, capacity.gpus)
    resources = Resources(graph, capacity)
    key = store.write_sweep(graph, definition, source)
    scheduler = Scheduler(graph, store, runners(resources), resources.demand, capacity,
                          max_threads=max(2, int(capacity.cpus) + 2), reusable=reusable, reads_store=reads_store,
                          view=StatusView(graph.sweep.name, store, stream=stream), halt=halt, cluster=cluster,
                          retries=resources.retries, order=start_order(graph, job_seconds([graph])))
    summary = scheduler.run()
    store.finish_sweep_run(key, summary.exit_code, summary.counts())
    return summary


def run(args) -> int:
    import json

    from orchestrator.job_graph import expand
    from orchestrator.store import ResultStore
    from orchestrator.sweep import load_sweep
    from orchestrator.sweep_schema import sweep_json_schema

    if args.schema:
        print(json.dumps(sweep_json_schema(), indent=2))
        return 0
    if args.sweep_file is None:
        raise InputError("SWEEP.yaml", "", "name a sweep file (or ask for --schema)")
    if args.num_cpus is not None and args.num_cpus < 1:
        raise InputError("--num-cpus", str(args.num_cpus), "must be at least 1")
    if args.address and args.num_cpus is not None:
        raise InputError("--num-cpus", str(args.num_cpus), "only applies to the embedded (--local) Ray")
    runs = [(path, sweep, expand(sweep)) for path in sweep_files(args.sweep_file)
            for sweep in [load_sweep(path, preset_override=args.preset)]]
    names = [graph.sweep.name for _, _, graph in runs]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise InputError(str(args.sweep_file), "name", f"two sweep files are named {dup!r}")
    if args.dry_run:
        from orchestrator.cost_estimate import estimate, render

        for _, _, graph in runs:
            print(job_table(graph, args.store))
        # a summary, like a run's: stdout stays the job tables; jobs that several files name count once
        sys.stderr.write(render(estimate([graph for _, _, graph in runs])) + "\n")
        from orchestrator.design_power import power_lines

        for _, sweep, _ in runs:
            sys.stderr.write("\n".join(power_lines(sweep)) + "\n")
        return 0
    store = ResultStore(args.store, writable=True)  # refuses a foreign / incompatible / unwritable store
    from orchestrator.store_lock import RAY_FILE, lock_for
    from workers import ray_leftovers
    from workers.runtime import describe_cluster, init_ray

    lock = lock_for(store, wait=args.wait)
    summaries = []
    try:
        if store.url is not None or store.root.is_dir():  # an existing store: refuse a second writer or a taken
            _claim(lock, runs, store, args)               # name before starting Ray
            _reap_dead_runtime(store)
        ray = init_ray(num_cpus=args.num_cpus, address=args.address)  # an unreachable --address: exit 2, nothing written
        sys.stderr.write(f"orchestrator: {describe_cluster(args.address)}\n")
        if not lock.held:  # a new store: its directory is made only once Ray answered
            _claim(lock, runs, store, args)
        store.create()
        ray_leftovers.record(store.root / RAY_FILE)   # an embedded runtime: what the next start reaps if we are killed
        removed = [str(p.relative_to(store.root)) for p in store.remove_leftovers()]
        if removed:
            more = f" and {len(removed) - 3} more" if len(removed) > 3 else ""
            sys.stderr.write(f"orchestrator: removed {len(removed)} leftovers of dead runs from {store.root}: "
                             f"{', '.join(sorted(removed)[:3])}{more}\n")
        from dalewm import numerics

        records = store.records()
        for _, _, graph in runs:
            warning = mixed_numerics(graph, records, numerics.path())
            if warning:
                sys.stderr.write(warning + "\n")
        for path, sweep, graph in runs:   # in file order: a later file reuses the jobs an earlier one ran
            summaries.append((graph, execute(graph, store, ray, sweep.to_dict(), str(path), halt=lambda: lock.lost)))
            if summaries[-1][1].halted:
                break
    finally:
        if lock.held:
            ray_leftovers.forget(store.root / RAY_FILE)
        lock.release()
    for graph, summary in summaries:
        _print_summary(graph, summary, store)
    return max(summary.exit_code for _, summary in summaries)


def _print_summary(graph, summary, store) -> None:
    from orchestrator.job_graph import JobKind
    from orchestrator.status_view import summary_text
    from orchestrator.store import JobState

    sys.stderr.write(summary_text(graph, summary) + "\n")
    if summary.halted:
        sys.stderr.write(f"orchestrator: stopped early: {summary.halted}\n")
    if summary.retried:
        by = graph.by_id()
        sys.stderr.write("orchestrator: run again after Ray lost their work: " + ", ".join(
            f"{by[j].label} ({n}x)" for j, n in sorted(summary.retried.items())) + "\n")
    agg = graph.of_kind(JobKind.AGGREGATE)
    if agg and summary.states.get(agg[0].id) in (JobState.DONE, JobState.SKIPPED):
        rec = store.record(agg[0].id) or {}
        report = (rec.get("outputs") or {}).get("report")
        if report:
            print(f"report: {store.local_paths(report)}")
    print(f"store: {store.location} ({summary.counts().get('done', 0)} jobs run, "
          f"{summary.counts().get('skipped', 0)} reused, {len(summary.errors)} failed)")
