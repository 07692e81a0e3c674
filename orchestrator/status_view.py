"""The live view of a running sweep on stderr, the heartbeat in STORE/status.json, and the summary.

On a terminal one status line is redrawn in place; otherwise (a log file, CI) a line is printed when a
job starts or ends and a progress line at most every ``log_every_s`` seconds.
"""

from __future__ import annotations

import os
import sys
import threading
import time

from orchestrator.store import now


class StatusView:
    def __init__(self, sweep_name: str, store=None, stream=None, interval_s: float = 0.5,
                 log_every_s: float = 15.0):
        self.sweep_name = sweep_name
        self.store = store
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.interval_s, self.log_every_s = interval_s, log_every_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._scheduler = None
        self._seen_running: set[str] = set()
        self._last_log = 0.0
        self._lock = threading.Lock()
        self.started = now()

    # -- lifecycle -----------------------------------------------------------------------------------
    def start(self, scheduler) -> None:
        self._scheduler = scheduler
        self._thread = threading.Thread(target=self._loop, name="status-view", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._tick(final=True)
        if self.tty:
            self._write("\n")

    def _loop(self) -> None:
        while not self._stop.wait(self.interval_s):
            self._tick()

    def _write(self, text: str) -> None:
        with self._lock:
            self.stream.write(text)
            self.stream.flush()

    # -- rendering -----------------------------------------------------------------------------------
    @staticmethod
    def counts_text(counts: dict, total: int) -> str:
        finished = counts.get("done", 0) + counts.get("skipped", 0)
        parts = [f"{finished}/{total} done"]
        if counts.get("skipped"):
            parts.append(f"{counts['skipped']} reused")
        for key in ("running", "waiting", "pending", "failed", "blocked"):
            if counts.get(key):
                parts.append(f"{counts[key]} {key}")
        return ", ".join(parts)

    def line(self, snap: dict) -> str:
        head = f"[{self.sweep_name}] {self.counts_text(snap['counts'], snap['total'])}"
        jobs = [f"{r['label']}: {r['progress'] or r['kind']} ({r['elapsed_s']:.0f}s)" for r in snap["running"].values()]
        jobs += [f"{r['label']}: waiting for {r['waiting_for']}" for r in snap.get("waiting", {}).values()][:3]
        return head + (" | " + " | ".join(jobs) if jobs else "")

    def _tick(self, final: bool = False) -> None:
        if self._scheduler is None:
            return
        snap = self._scheduler.snapshot()
        if self.store is not None:
            self.store.write_status({"pid": os.getpid(), "sweep": self.sweep_name, "started": self.started,
                                     "heartbeat": now(), "heartbeat_unix": time.time(), "final": final, **snap},
                                    final=final)
        if final:
            return
        if self.tty:
            text = self.line(snap)
            width = max(20, _columns() - 1)
            self._write("\r" + text[:width].ljust(width))
            return
        new = set(snap["running"]) - self._seen_running
        self._seen_running = set(snap["running"])
        for job_id in sorted(new):
            r = snap["running"][job_id]
            self._write(f"[{self.sweep_name}] start {r['kind']:<9} {r['label']}\n")
        if (snap["running"] or snap.get("waiting")) and time.monotonic() - self._last_log >= self.log_every_s:
            self._last_log = time.monotonic()
            self._write(self.line(snap) + "\n")

    def job_finished(self, job, state: str, seconds: float, error: str | None) -> None:
        first = f": {error.splitlines()[0]}" if error else ""
        text = f"[{self.sweep_name}] {state:<6} {job.kind:<9} {job.label} ({seconds:.1f}s){first}\n"
        self._write(("\r" + " " * max(20, _columns() - 1) + "\r" if self.tty else "") + text)


def _columns() -> int:
    try:
        return os.get_terminal_size(sys.stderr.fileno()).columns
    except OSError:
        return 120


def summary_text(graph, summary) -> str:
    """The end-of-sweep summary: counts, wall time, time inside jobs, and every failure."""
    by = graph.by_id()
    counts = summary.counts()
    inside = sum(summary.job_s.values())
    lines = [f"sweep {graph.sweep.name}: {StatusView.counts_text(counts, len(summary.states))}; "
             f"wall {summary.wall_s:.1f}s, jobs running {summary.busy_s:.1f}s "
             f"({inside:.1f}s summed over parallel jobs), outside jobs {summary.overhead_s:.1f}s"]
    for kind in ("collect", "train", "evaluate", "diagnose", "aggregate"):
        ids = [j.id for j in graph.jobs if j.kind == kind]
        if not ids:
            continue
        per = {}
        for i in ids:
            per[summary.states[i]] = per.get(summary.states[i], 0) + 1
        secs = sum(summary.job_s.get(i, 0.0) for i in ids)
        lines.append(f"  {kind:<9} {len(ids):>4} jobs: " + ", ".join(f"{n} {s}" for s, n in sorted(per.items()))
                     + (f" ({secs:.1f}s)" if secs else ""))
    for job_id, err in summary.errors.items():
        lines.append(f"  FAILED {by[job_id].label} [{job_id}]: {err.splitlines()[0]}")
    blocked = [j for j, s in summary.states.items() if s == "blocked"]
    if blocked:
        lines.append(f"  {len(blocked)} job(s) not run because a job they need failed; re-run the sweep to retry")
    return "\n".join(lines)
