"""Runs a sweep's job graph: skips finished jobs, admits ready jobs while their resources fit, records
every outcome through the store (the only writer), and blocks the dependants of a failed job.

Jobs run in threads of the orchestrator process; the work itself happens in Ray tasks and actors that
the job functions start. Admission control counts each running job's CPU and GPU demand against the
cluster, so a training job that asks for a whole GPU waits for an evaluation's model server to finish
instead of hanging behind it (SPEC 12: coexist where they fit, else run in phases). On a shared cluster
it also counts what others hold (``cluster()``: Ray's total and free resources, read every round): a job
that does not fit what is free waits, shown as waiting for what it needs, instead of being started and
sitting unplaced. A node that leaves shrinks the capacity the next round. Ready jobs start in ``order``
(the sweep passes the longest critical path first, ``orchestrator.job_priority``).

A job that fails because Ray lost the process or node it ran on (``is_lost_work``) is run again, up to
``retries`` times: jobs are deterministic and write their results only through the store, so the rerun
gives the numbers the lost run would have given.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field

from dalewm.results import StageResult
from orchestrator.job_graph import Job, JobGraph
from orchestrator.store import JobRecord, JobState, ResultStore, now, provenance

PENDING, RUNNING, DONE, FAILED, SKIPPED, BLOCKED, WAITING = (
    JobState.PENDING, JobState.RUNNING, JobState.DONE, JobState.FAILED, JobState.SKIPPED, JobState.BLOCKED,
    JobState.WAITING)


@dataclass
class Outcome:
    """What a job function returns: its results and the files it produced."""

    stages: list[StageResult] = field(default_factory=list)
    outputs: dict = field(default_factory=dict)
    device: str | None = None

    def numerics(self) -> str | None:
        """The matmul path its model work ran on (a stage's ``numerics`` attribute), None without model work."""
        return next((s.attrs["numerics"] for s in self.stages if s.attrs.get("numerics")), None)


@dataclass(frozen=True)
class Demand:
    cpus: float = 0.0
    gpus: float = 0.0

    def __add__(self, other: "Demand") -> "Demand":
        return Demand(self.cpus + other.cpus, self.gpus + other.gpus)

    def __sub__(self, other: "Demand") -> "Demand":
        return Demand(self.cpus - other.cpus, self.gpus - other.gpus)

    def text(self) -> str:
        parts = [f"{self.cpus:g} CPU"] + ([f"{self.gpus:g} GPU"] if self.gpus else [])
        return " + ".join(parts)


def is_lost_work(exc: BaseException) -> bool:
    """Whether ``exc`` says Ray lost the work (its worker process, actor, node or objects died), not that
    the job's own code failed: such a job is run again."""
    try:
        import ray.exceptions as rex
    except ImportError:  # pragma: no cover - ray is a dependency
        return False
    lost = (rex.RayActorError, rex.WorkerCrashedError, rex.NodeDiedError, rex.ObjectLostError, rex.OwnerDiedError,
            rex.LocalRayletDiedError, rex.TaskUnschedulableError, rex.ActorUnschedulableError)
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, lost):
            return True
        exc = getattr(exc, "cause", None) or exc.__cause__ or exc.__context__
    return False


class JobContext:
    """Handed to a job function: the store's paths, the graph, and a progress callback."""

    def __init__(self, job: Job, graph: JobGraph, store: ResultStore, outputs: dict[str, dict],
                 report: Callable[[str, str], None]):
        self.job, self.graph, self.store = job, graph, store
        self._outputs = outputs
        self._report = report

    def outputs_of(self, job_id: str) -> dict:
        """Outputs (dataset path, checkpoint paths) of a finished upstream job, as paths on this machine."""
        return self._outputs[job_id]

    def progress(self, text: str) -> None:
        self._report(self.job.id, text)


Runner = Callable[[Job, JobContext], Outcome]


@dataclass
class RunSummary:
    states: dict[str, str]            # job id -> done | failed | skipped (finished before) | blocked | pending
    errors: dict[str, str]
    wall_s: float
    job_s: dict[str, float]           # time inside each job function that ran
    intervals: list[tuple[float, float]] = field(default_factory=list)  # (start, end) of every job run
    halted: str | None = None         # why no more jobs were admitted (the store's lock was lost)
    retried: dict[str, int] = field(default_factory=dict)  # job id -> reruns after Ray lost its work

    @property
    def busy_s(self) -> float:
        """Wall time during which at least one job function was running (the union of the intervals)."""
        total, end = 0.0, float("-inf")
        for a, b in sorted(self.intervals):
            if b > end:
                total += b - max(a, end)
                end = b
        return total

    @property
    def overhead_s(self) -> float:
        """Wall time with no job running: start-up, scheduling gaps and store writes."""
        return max(0.0, self.wall_s - self.busy_s)

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for s in self.states.values():
            out[s] = out.get(s, 0) + 1
        return out

    @property
    def exit_code(self) -> int:
        return 1 if self.halted or any(s in (FAILED, BLOCKED) for s in self.states.values()) else 0


def _headline(exc: BaseException) -> str:
    """One line for the live view: the original error of a Ray task, not Ray's wrapper banner."""
    cause = getattr(exc, "cause", None)  # ray.exceptions.RayTaskError keeps the task's own exception
    if isinstance(cause, BaseException):
        exc = cause
    lines = str(exc).strip().splitlines()
    return f"{exc.__class__.__name__}: {lines[0] if lines else ''}".rstrip(": ")


class Scheduler:
    def __init__(self, graph: JobGraph, store: ResultStore, runners: dict[str, Runner],
                 demands: Callable[[Job], Demand], capacity: Demand, *, max_threads: int = 8,
                 reusable: Callable[[Job, dict], bool] | None = None,
                 reads_store: Callable[[Job], bool] | None = None, view=None,
                 halt: Callable[[], str | None] | None = None,
                 cluster: Callable[[], tuple[Demand, Demand]] | None = None, retries: int = 2,
                 order: Sequence[str] | None = None):
        self.graph, self.store, self.runners = graph, store, runners
        # the order ready jobs start in (orchestrator.job_priority.start_order); default the graph's
        by_id = graph.by_id()
        self.order = [by_id[i] for i in order] if order is not None else list(graph.jobs)
        if len(self.order) != len(by_id) or {j.id for j in self.order} != set(by_id):
            raise ValueError("order must name every job of the graph once")
        self.cluster = cluster  # () -> (total, free) resources of the cluster now; None: ``capacity`` is all ours
        self.retries = retries
        self.halt = halt or (lambda: None)  # a reason once this process may no longer write the store
        self.reads_store = reads_store or (lambda job: False)
        self.demands, self.capacity = demands, capacity
        self.max_threads = max_threads
        self.reusable = reusable or (lambda job, record: True)
        self.view = view
        self.lock = threading.Lock()
        self.states: dict[str, str] = {}
        self.progress: dict[str, str] = {}
        self.started: dict[str, float] = {}
        self.errors: dict[str, str] = {}
        self.outputs: dict[str, dict] = {}
        self.job_s: dict[str, float] = {}
        self.intervals: list[tuple[float, float]] = []
        self.waiting: dict[str, str] = {}   # job id -> what it waits for
        self.retried: dict[str, int] = {}

    # -- bookkeeping ---------------------------------------------------------------------------------
    def _report(self, job_id: str, text: str) -> None:
        with self.lock:
            self.progress[job_id] = text

    def snapshot(self) -> dict:
        """The live state, for the status view and ``STORE/status.json``."""
        with self.lock:
            by = self.graph.by_id()
            running = {j: {"label": by[j].label, "kind": by[j].kind, "progress": self.progress.get(j, ""),
                           "elapsed_s": round(time.monotonic() - self.started[j], 1)}
                       for j, s in self.states.items() if s == RUNNING}
            waiting = {j: {"label": by[j].label, "kind": by[j].kind, "waiting_for": why}
                       for j, why in self.waiting.items() if self.states[j] == PENDING}
            counts: dict[str, int] = {}
            for s in self.states.values():
                counts[s] = counts.get(s, 0) + 1
            if waiting:
                counts[WAITING] = len(waiting)
                counts[PENDING] = counts.get(PENDING, 0) - len(waiting)
            return {"counts": counts, "running": running, "waiting": waiting, "total": len(self.states)}

    def _room(self, in_use: Demand) -> tuple[Demand, Demand]:
        """(capacity, held by others) now: the cluster's total and what is used beyond this sweep's jobs."""
        if self.cluster is None:
            return self.capacity, Demand()
        total, free = self.cluster()
        others = total - free - in_use
        return total, Demand(max(0.0, others.cpus), max(0.0, others.gpus))

    @staticmethod
    def _fits(demand: Demand, in_use: Demand, capacity: Demand, others: Demand) -> bool:
        """Whether ``demand`` fits beside this sweep's running jobs and what others hold. A job that needs
        more than the whole cluster still runs once nothing else does (it would otherwise never run)."""
        def ok(need: float, used: float, cap: float, taken: float) -> bool:
            return need == 0 or used + need <= cap - taken + 1e-9 or (used == 0 and taken == 0)
        return (ok(demand.cpus, in_use.cpus, capacity.cpus, others.cpus)
                and ok(demand.gpus, in_use.gpus, capacity.gpus, others.gpus))

    def _waiting_for(self, demand: Demand, in_use: Demand, capacity: Demand, others: Demand) -> str:
        free = capacity - others - in_use
        return (f"{demand.text()} (free now: {max(0.0, free.cpus):g} of {capacity.cpus:g} CPU"
                + (f", {max(0.0, free.gpus):g} of {capacity.gpus:g} GPU" if capacity.gpus or demand.gpus else "")
                + (f"; others hold {others.text()})" if others.cpus or others.gpus else ")"))

    # -- running -------------------------------------------------------------------------------------
    def run(self) -> RunSummary:
        t0 = time.monotonic()
        records = self.store.records()
        for job in self.graph.jobs:
            rec = records.get(job.id)
            if rec is not None:
                rec = rec | {"outputs": self.store.local_paths(rec.get("outputs") or {})}
            if rec is not None and rec.get("state") == DONE and self.reusable(job, rec):
                self.states[job.id] = SKIPPED
                self.outputs[job.id] = rec["outputs"]
            else:
                self.states[job.id] = PENDING
        if self.view is not None:
            self.view.start(self)
        futures: dict[Future, Job] = {}
        in_use = Demand()
        halted = None
        self.store.writer.start()
        try:
            with ThreadPoolExecutor(max_workers=self.max_threads, thread_name_prefix="job") as pool:
                while True:
                    self._block_failed_dependants()
                    halted = halted or self.halt()  # then running jobs finish and are recorded, no more start
                    ready = [] if halted else [j for j in self.order
                                               if self.states[j.id] == PENDING and self._deps_done(j)]
                    capacity, others = self._room(in_use) if ready else (self.capacity, Demand())
                    waiting = {}
                    for job in ready:
                        d = self.demands(job)
                        if len(futures) >= self.max_threads:
                            continue
                        if not self._fits(d, in_use, capacity, others):
                            waiting[job.id] = self._waiting_for(d, in_use, capacity, others)
                            continue
                        if self.reads_store(job) and self.store.writer.pending():
                            self.store.writer.flush()  # the job reads other jobs' records
                        in_use = Demand(in_use.cpus + d.cpus, in_use.gpus + d.gpus)
                        with self.lock:
                            self.states[job.id] = RUNNING
                            self.started[job.id] = time.monotonic()
                        futures[pool.submit(self._execute, job)] = job
                    with self.lock:
                        self.waiting = waiting
                    if not futures:
                        if not waiting:
                            break
                        time.sleep(1.0)  # the cluster is busy with others' work: ask again
                        continue
                    done, _ = wait(list(futures), timeout=1.0, return_when=FIRST_COMPLETED)
                    for fut in done:
                        job = futures.pop(fut)
                        d = self.demands(job)
                        in_use = Demand(in_use.cpus - d.cpus, in_use.gpus - d.gpus)
                        self._finish(job, fut.result())
        finally:
            try:
                self.store.writer.stop()  # every record written before the sweep returns
            finally:
                if self.view is not None:
                    self.view.stop()
        return RunSummary(dict(self.states), dict(self.errors), time.monotonic() - t0, dict(self.job_s),
                          [(max(a, t0) - t0, b - t0) for a, b in self.intervals], halted, dict(self.retried))

    def _deps_done(self, job: Job) -> bool:
        return all(self.states[d] in (DONE, SKIPPED) for d in job.deps)

    def _block_failed_dependants(self) -> None:
        changed = True
        while changed:
            changed = False
            for job in self.graph.jobs:
                if self.states[job.id] == PENDING and any(self.states[d] in (FAILED, BLOCKED) for d in job.deps):
                    self.states[job.id] = BLOCKED
                    changed = True

    def _execute(self, job: Job) -> tuple[Outcome | None, str | None, str, float]:
        started = now()
        t = time.monotonic()
        ctx = JobContext(job, self.graph, self.store, self.outputs, self._report)
        while True:
            try:
                outcome = self.runners[job.kind](job, ctx)
                error = None
            except Exception as exc:  # noqa: BLE001 - any failure of a job is recorded, the sweep goes on
                if is_lost_work(exc) and self.retried.get(job.id, 0) < self.retries:
                    with self.lock:
                        self.retried[job.id] = self.retried.get(job.id, 0) + 1
                    self._report(job.id, f"Ray lost its work ({_headline(exc)}); running it again")
                    continue
                text = "".join(traceback.format_exception(exc)[-12:])
                outcome, error = None, f"{_headline(exc)}\n{text}"
            break
        with self.lock:
            self.intervals.append((t, time.monotonic()))
        return outcome, error, started, time.monotonic() - t

    def _finish(self, job: Job, result: tuple[Outcome | None, str | None, str, float]) -> None:
        outcome, error, started, dt = result
        self.job_s[job.id] = dt
        state = DONE if error is None else FAILED
        record = JobRecord(
            id=job.id, kind=str(job.kind), label=job.label, config=job.config.to_dict(), deps=list(job.deps), state=state,
            started=started, finished=now(), duration_s=round(dt, 3), error=error,
            provenance=provenance(outcome.device if outcome else None, outcome.numerics() if outcome else None),
            outputs=self.store.stored_paths(outcome.outputs) if outcome else {},
        )
        view = self.view
        self.store.writer.add(record, outcome.stages if outcome else [],
                              None if view is None else lambda: view.job_finished(job, state, dt, error))
        with self.lock:
            self.states[job.id] = state
            self.progress.pop(job.id, None)
            if error is not None:
                self.errors[job.id] = error
            else:
                self.outputs[job.id] = outcome.outputs
