"""Reaping what a SIGKILLed orchestrator's embedded Ray leaves running: with real processes, and with a real
sweep killed as a fault run kills it (the driver's pid alone, not its process group)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import psutil
import yaml

from tests.e2e.sweep_runs import kill_group, start_sweep, wait_for

AGENTS = ("ray::DashboardAgent", "ray::RuntimeEnvAgent")


def _sleeper(log) -> psutil.Popen:
    """A process that holds ``log`` open, as every Ray process holds its logs in its session directory."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "w") as out:
        return psutil.Popen([sys.executable, "-c", "import time; time.sleep(120)"], stdout=out)


def _dead_process() -> tuple[int, float]:
    p = psutil.Popen([sys.executable, "-c", "pass"])
    started = p.create_time()
    p.wait()
    return p.pid, started


def _write_record(path, driver: tuple[int, float], session, processes=()) -> None:
    import socket

    path.write_text(json.dumps({"host": socket.gethostname(), "driver_pid": driver[0], "driver_started": driver[1],
                                "uid": os.getuid(), "session_dir": str(session),
                                "processes": [{"pid": p.pid, "started": p.create_time()} for p in processes]}))


def test_reap_ends_the_processes_of_a_dead_drivers_session_and_nothing_else(tmp_path):
    from workers.ray_leftovers import reap

    record = tmp_path / ".writer.ray.json"
    driver = _dead_process()
    leftover = _sleeper(tmp_path / "session_dead" / "logs" / "agent.log")       # holds a file of the dead session
    recorded = psutil.Popen([sys.executable, "-c", "import time; time.sleep(120)"])   # named in the record
    other = _sleeper(tmp_path / "session_other" / "logs" / "agent.log")         # another runtime's
    try:
        me = psutil.Process()
        _write_record(record, (me.pid, me.create_time()), tmp_path / "session_dead", [recorded])
        assert reap(record) is None and record.exists()          # a live driver's runtime is never touched
        assert leftover.is_running() and recorded.is_running()

        _write_record(record, driver, tmp_path / "session_dead", [recorded])
        reaped = reap(record)
        assert reaped is not None and reaped.driver_pid == driver[0]
        assert sorted(pid for pid, _ in reaped.processes) == sorted([leftover.pid, recorded.pid])
        assert not leftover.is_running() and not recorded.is_running()   # ended (and collected) by reap
        assert other.is_running() and other.status() != psutil.STATUS_ZOMBIE
        assert not record.exists() and reap(record) is None
    finally:
        for p in (leftover, recorded, other):
            if p.is_running():
                p.kill()
                p.wait()


SWEEP = {
    "name": "reap", "task": "tworoom", "preset": "tiny",
    "dataset": {"episodes": 40, "max_steps": 50},
    "variants": {"lewm": {}},
    "train": {"seeds": [0], "epochs": 1, "max_steps_per_epoch": 6, "max_val_steps": 1},
    "evaluate": {"episodes": 2, "seeds": [0], "budget": 30, "solver": {"samples": 16, "iterations": 2, "elites": 4}},
    "resources": {"sim_workers": 1, "gpus_per_train": 0, "model_server_gpus": 0},
}


def _session_processes(session: str) -> list[psutil.Process]:
    """The live processes that hold a file of ``session`` (Ray's session directory) open."""
    out = []
    for p in psutil.process_iter():
        try:
            if p.status() != psutil.STATUS_ZOMBIE and any(f.path.startswith(session + "/") for f in p.open_files()):
                out.append(p)
        except psutil.Error:
            pass
    return out


def _titles(processes: list[psutil.Process]) -> set[str]:
    titles = set()
    for p in processes:
        try:
            titles.add((p.cmdline() or [""])[0])
        except psutil.Error:
            pass
    return titles


def _recorded_session(store, other_than: str | None = None) -> str | None:
    try:
        session = json.loads((store / ".writer.ray.json").read_text())["session_dir"]
    except (OSError, ValueError, KeyError):
        return None
    return session if session != other_than else None


def test_the_next_start_reaps_what_a_sigkilled_sweeps_ray_left(tmp_path):
    sweep_file, store = tmp_path / "reap.yaml", tmp_path / "store"
    sweep_file.write_text(yaml.safe_dump(SWEEP))

    first = start_sweep(sweep_file, store)
    try:
        session = wait_for(lambda: _recorded_session(store), first, 180, "the embedded runtime's record")
        wait_for(lambda: set(AGENTS) <= _titles(_session_processes(session)), first, 120, "Ray's agents")
        os.kill(first.pid, signal.SIGKILL)        # the driver alone: its GCS and raylet die with it
        first.wait(timeout=60)
    finally:
        if first.poll() is None:
            kill_group(first)
    time.sleep(2.0)
    left = _session_processes(session)
    assert set(AGENTS) <= _titles(left), "Ray's agents are expected to outlive a killed driver for a minute"

    second = start_sweep(sweep_file, store)
    try:
        wait_for(lambda: _recorded_session(store, other_than=session), second, 180, "the next run's own runtime")
        assert not [p for p in left if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
        assert not _session_processes(session)
    finally:
        kill_group(second)
        out, _ = second.communicate(timeout=60)
        kill_group(first)   # whatever of the first run's group is left, should the reaping have failed
    assert f"left by the Ray runtime of a dead run (pid {first.pid})" in out, out
