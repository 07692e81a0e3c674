"""What a killed driver's embedded Ray runtime leaves running, recorded at start and reaped at the next.

Ray fate-shares the GCS and the raylet with the driver that started them (the kernel kills them with it),
but not the raylet's agents: ``ray::DashboardAgent`` and ``ray::RuntimeEnvAgent`` see the raylet go at
once, then spend up to 60 s (a fixed timeout of Ray's) reporting its death to the GCS that died with it,
about 200 MB together. No ``ray.init`` option ends them sooner, so the driver records what it started
(``record``: its pid and start time, its Ray session directory, the pids and start times of its Ray
processes) in a file, and whoever starts next on that file (``reap``) ends what is left of a dead
driver's runtime: processes of this user on this host, started after that driver, that are among the
recorded ones or hold a file of its session directory open (every Ray process keeps its logs there, and
a session directory belongs to one runtime). A live driver's runtime is never touched.
"""

from __future__ import annotations

import json
import os
import socket
from dataclasses import dataclass
from pathlib import Path

import psutil

from workers.runtime import embedded_session

TERMINATE_WAIT_S = 3.0


@dataclass(frozen=True)
class Reaped:
    """What ``reap`` ended: the dead driver, its session directory and the processes stopped."""

    driver_pid: int
    session_dir: str
    processes: list[tuple[int, str]]   # (pid, name)


def record(path: Path) -> bool:
    """Write what this process's embedded Ray runtime is into ``path`` (in one step); False, writing nothing,
    when this process started no embedded runtime (it joined a cluster)."""
    session = embedded_session()
    if session is None:
        return False
    me = psutil.Process()
    started = [{"pid": p.pid, "started": p.create_time()} for p in _alive(me.children(recursive=True))]
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps({"host": socket.gethostname(), "driver_pid": me.pid, "driver_started": me.create_time(),
                               "uid": os.getuid(), "session_dir": session, "processes": started}))
    os.replace(tmp, path)
    return True


def forget(path: Path) -> None:
    """Remove our record at a clean end (Ray's own shutdown stops its processes then)."""
    entry = _read(path)
    if entry is not None and entry.get("driver_pid") == os.getpid():
        path.unlink(missing_ok=True)


def reap(path: Path) -> Reaped | None:
    """End what is left of the runtime recorded in ``path`` if its driver is dead, and remove the record.
    None when there is nothing to do: no record, a record of another host (left as it is), or a live driver
    (never touched)."""
    entry = _read(path)
    if entry is None:
        return None
    if entry.get("host") != socket.gethostname() or entry.get("uid") != os.getuid():
        return None
    driver_pid, driver_started = int(entry["driver_pid"]), float(entry["driver_started"])
    if _same_process(driver_pid, driver_started):
        return None
    session = str(entry["session_dir"])
    recorded = {(int(p["pid"]), float(p["started"])) for p in entry.get("processes", [])}
    left = [p for p in _alive(psutil.process_iter()) if _belongs(p, session, recorded, driver_started)]
    stopped = [(p.pid, _name(p)) for p in left]
    for p in left:
        _signal(p, p.terminate)
    _, still = psutil.wait_procs(left, timeout=TERMINATE_WAIT_S)
    for p in still:
        _signal(p, p.kill)
    psutil.wait_procs(still, timeout=TERMINATE_WAIT_S)
    path.unlink(missing_ok=True)
    return Reaped(driver_pid, session, stopped)


def _read(path: Path) -> dict | None:
    try:
        entry = json.loads(path.read_text())
        return entry if isinstance(entry, dict) and "driver_pid" in entry and "session_dir" in entry else None
    except (OSError, ValueError):
        return None


def _same_process(pid: int, started: float) -> bool:
    """Whether ``pid`` is still the process that started at ``started`` (not a reused pid, not a zombie)."""
    try:
        p = psutil.Process(pid)
        return abs(p.create_time() - started) < 0.01 and p.status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


def _belongs(p: psutil.Process, session: str, recorded: set[tuple[int, float]], driver_started: float) -> bool:
    """Whether ``p`` is a process of the dead driver's runtime (never this process or one of its parents)."""
    try:
        if p.pid == os.getpid() or p.pid in {a.pid for a in psutil.Process().parents()}:
            return False
        if p.uids().real != os.getuid() or p.create_time() < driver_started:
            return False
        if any(pid == p.pid and abs(started - p.create_time()) < 0.01 for pid, started in recorded):
            return True
        prefix = session.rstrip("/") + "/"
        return any(f.path.startswith(prefix) for f in p.open_files())
    except psutil.Error:   # gone meanwhile, or not ours to look at
        return False


def _alive(processes) -> list[psutil.Process]:
    out = []
    for p in processes:
        try:
            if p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.Error:
            pass
    return out


def _name(p: psutil.Process) -> str:
    try:
        return (p.cmdline() or [p.name()])[0]
    except psutil.Error:
        return "?"


def _signal(p: psutil.Process, send) -> None:
    try:
        send()
    except psutil.Error:
        pass
