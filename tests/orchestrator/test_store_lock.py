"""One writer per result store: a second ``orchestrator sweep`` is refused naming the first (or waits for
it with ``--wait``), a dead writer's lock is taken over and its leftovers removed, a sweep name keeps one
definition unless ``--replace``, and readers never take the lock.

Orchestrators run for real, in this process and in processes of their own, with Ray and the science
replaced by fake jobs (``tests.orchestrator.fake_orchestrator``): what is tested is who writes the store.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from dalewm.errors import InputError
from orchestrator.cli import main
from orchestrator.job_graph import expand
from orchestrator.store import ResultStore
from orchestrator.sweep import load_sweep
from tests.orchestrator.fake_orchestrator import SWEEP, install

REPO = Path(__file__).resolve().parents[2]
HOLDER = ".writer.json"   # the holder record: pid, host, started, heartbeat_unix, token


@pytest.fixture
def fake_log(monkeypatch, tmp_path) -> Path:
    """Fake science and Ray for orchestrators run in this process; the file their jobs are logged to."""
    install(monkeypatch.setattr)
    log = tmp_path / "jobs.log"
    monkeypatch.setenv("FAKE_LOG", str(log))
    monkeypatch.delenv("FAKE_GATE", raising=False)
    return log


def _sweep_file(tmp_path: Path, name: str = "sweep.yaml", **changes) -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump({**SWEEP, **changes}))
    return path


def _job_ids(sweep_file: Path) -> set[str]:
    return {j.id for j in expand(load_sweep(sweep_file)).jobs}


def _ran(log: Path) -> list[tuple[int, str]]:
    """(pid, job id) of every job run so far."""
    if not log.exists():
        return []
    return [(int(pid), job) for pid, job in (line.split() for line in log.read_text().splitlines())]


def _runs(store: Path) -> list[dict]:
    (sweep,) = ResultStore(store).sweeps()
    return sweep["runs"]


def _start(tmp_path: Path, argv: list[str], log: Path, gate: Path) -> subprocess.Popen:
    """An orchestrator in a process of its own whose collect job waits for ``gate``."""
    env = {**os.environ, "FAKE_LOG": str(log), "FAKE_GATE": str(gate), "PYTHONUNBUFFERED": "1"}
    out = open(tmp_path / f"orchestrator-{len(list(tmp_path.glob('orchestrator-*')))}.out", "w")
    return subprocess.Popen([sys.executable, "-m", "tests.orchestrator.fake_orchestrator", *argv], cwd=REPO, env=env,
                            stdout=out, stderr=subprocess.STDOUT, start_new_session=True)


def _wait_until_running(proc: subprocess.Popen, log: Path, timeout: float = 300) -> None:
    """Until ``proc`` has started its first job (so it holds the store)."""
    deadline = time.monotonic() + timeout
    while not any(pid == proc.pid for pid, _ in _ran(log)):
        assert proc.poll() is None, f"the orchestrator exited with {proc.returncode}"
        assert time.monotonic() < deadline, "the orchestrator started no job in time"
        time.sleep(0.1)


def _kill(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=60)


def _plant_holder(store: Path, host: str, age_s: float, pid: int = 4_000_000) -> None:
    """A holder record as a writer writes it (in one step), here with no process holding the file lock."""
    store.mkdir(parents=True, exist_ok=True)
    (store / "planted.tmp").write_text(json.dumps({"pid": pid, "host": host, "started": "2020-01-01T00:00:00Z",
                                                   "heartbeat_unix": time.time() - age_s, "token": "planted"}))
    os.replace(store / "planted.tmp", store / HOLDER)


def _eventually(condition, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.05)
    return condition()


def test_a_second_writer_is_refused_naming_the_holder_and_wait_runs_after_it(tmp_path, capsys, fake_log):
    sweep, store, gate = _sweep_file(tmp_path), tmp_path / "store", tmp_path / "gate"
    argv = ["sweep", str(sweep), "--store", str(store)]
    first = _start(tmp_path, argv, fake_log, gate)
    try:
        _wait_until_running(first, fake_log)
        partial = list((store / "datasets").glob(".collect-*.partial-*"))
        assert len(partial) == 1  # the first writer's dataset in progress

        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"pid {first.pid}" in err[0] and socket.gethostname() in err[0], err
        assert "since" in err[0] and "--wait" in err[0], err
        assert partial[0].is_dir()  # a refused writer removes nothing

        threading.Timer(2.0, gate.touch).start()
        t0 = time.monotonic()
        assert main([*argv, "--wait"]) == 0
        assert time.monotonic() - t0 >= 2.0
        assert first.wait(timeout=60) == 0  # it ran only once the first one had finished
        assert f"pid {first.pid}" in capsys.readouterr().err  # it said whom it was waiting for
    finally:
        gate.touch()
        _kill(first)
    ran = _ran(fake_log)
    assert sorted(job for _, job in ran) == sorted(_job_ids(sweep)) and {pid for pid, _ in ran} == {first.pid}
    runs = _runs(store)
    assert [r["pid"] for r in runs] == [first.pid, os.getpid()] and [r["exit_code"] for r in runs] == [0, 0]


def test_a_killed_writers_store_is_taken_over_and_its_leftovers_removed(tmp_path, capsys, fake_log):
    sweep, store, gate = _sweep_file(tmp_path), tmp_path / "store", tmp_path / "gate"
    argv = ["sweep", str(sweep), "--store", str(store)]
    first = _start(tmp_path, argv, fake_log, gate)
    try:
        _wait_until_running(first, fake_log)
        staging = store / ".staging" / "collect-0123456789abcdef-deadbeef"
        staging.mkdir(parents=True)  # a record the killed writer was assembling
        (staging / "zarr.json").write_text("{}")
    finally:
        _kill(first)
    partial = list((store / "datasets").glob(".collect-*.partial-*"))
    assert len(partial) == 1

    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "took over" in err and f"pid {first.pid}" in err, err
    assert not partial[0].exists() and not any((store / ".staging").iterdir())
    assert {job for pid, job in _ran(fake_log) if pid == os.getpid()} == _job_ids(sweep)
    assert [r.get("exit_code") for r in _runs(store)] == [None, 0]


def _snapshot(store: Path) -> dict:
    s = ResultStore(store)
    return {job_id: (rec, {stage: {k: v.tolist() for k, (_, v) in s.stage(job_id, stage).arrays.items()}
                           for stage in rec["stages"]})
            for job_id, rec in s.records().items()}


def test_resuming_a_finished_store_removes_dead_leftovers_and_changes_no_result(tmp_path, capsys, fake_log):
    sweep, store = _sweep_file(tmp_path), tmp_path / "store"
    argv = ["sweep", str(sweep), "--store", str(store)]
    assert main(argv) == 0
    before, ran = _snapshot(store), _ran(fake_log)
    collect = next(j for j in _job_ids(sweep) if j.startswith("collect-"))
    dataset = store / "datasets" / collect
    dataset.mkdir(parents=True)
    (dataset / "zarr.json").write_text("{}")  # a finished dataset stays
    leftovers = [store / ".staging" / f"{collect}-deadbeef", store / ".staging" / f"{collect}-old-cafebabe",
                 store / "datasets" / f".{collect}.partial-0badf00d", store / "datasets" / f".{collect}.old-12345678"]
    for path in leftovers:
        path.mkdir(parents=True)
        (path / "zarr.json").write_text("{}")
    (store / ".status-4000000.json").write_text("{}")
    capsys.readouterr()

    assert main(argv) == 0
    assert not any(p.exists() for p in leftovers) and not list(store.glob(".status-*.json"))
    assert (dataset / "zarr.json").is_file()
    assert "removed 5 leftovers" in capsys.readouterr().err
    assert _snapshot(store) == before and _ran(fake_log) == ran  # nothing re-run, nothing changed
    assert [r["exit_code"] for r in _runs(store)] == [0, 0]


def test_a_stale_lock_is_taken_over_and_a_live_one_on_another_host_refused(tmp_path, capsys, fake_log):
    sweep, store = _sweep_file(tmp_path), tmp_path / "store"
    argv = ["sweep", str(sweep), "--store", str(store)]
    _plant_holder(store, "elsewhere", age_s=3600)  # no heartbeat for an hour: dead
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "took over" in err and "pid 4000000 on elsewhere" in err, err
    assert not (store / HOLDER).exists()  # released at the end

    _plant_holder(store, "elsewhere", age_s=1)  # beating on a host whose file locks this one cannot see
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pid 4000000 on elsewhere" in err[0], err
    assert len(_runs(store)) == 1


def test_a_holder_whose_pid_is_gone_from_this_host_is_dead_at_once(tmp_path, capsys, fake_log):
    probe = subprocess.Popen([sys.executable, "-c", "pass"])
    probe.wait()
    _plant_holder(tmp_path / "store", socket.gethostname(), age_s=0, pid=probe.pid)  # a fresh heartbeat
    assert main(["sweep", str(_sweep_file(tmp_path)), "--store", str(tmp_path / "store")]) == 0
    assert f"took over the store from a dead writer (pid {probe.pid} " in capsys.readouterr().err


def test_a_name_reused_for_another_definition_is_refused_unless_replace(tmp_path, capsys, fake_log):
    first, other = _sweep_file(tmp_path, "a.yaml"), _sweep_file(tmp_path, "b.yaml", dataset={"episodes": 40})
    store = tmp_path / "store"
    id_first, id_other = (expand(load_sweep(p)).sweep_id() for p in (first, other))
    assert main(["sweep", str(first), "--store", str(store)]) == 0
    ran, sweeps = _ran(fake_log), sorted(p.name for p in (store / "sweeps").iterdir())
    capsys.readouterr()

    assert main(["sweep", str(other), "--store", str(store)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'onewriter'" in err[0] and id_first in err[0] and id_other in err[0], err
    assert "--replace" in err[0]
    assert _ran(fake_log) == ran and sorted(p.name for p in (store / "sweeps").iterdir()) == sweeps

    assert main(["sweep", str(other), "--store", str(store), "--replace"]) == 0
    assert [s["sweep_id"] for s in ResultStore(store).sweeps()] == [id_other]
    n = len(_ran(fake_log))
    assert main(["sweep", str(other), "--store", str(store)]) == 0  # resuming the current definition
    assert len(_ran(fake_log)) == n
    assert main(["sweep", str(first), "--store", str(store)]) == 2  # the first is no longer the current one
    assert id_other in capsys.readouterr().err


def test_the_heartbeat_beats_release_frees_the_store_and_a_lost_lock_is_noticed(tmp_path):
    from orchestrator.store_lock import StoreLock

    root = tmp_path / "s"
    lock = StoreLock(root, heartbeat_s=0.05)
    lock.acquire()
    try:
        beat = json.loads((root / HOLDER).read_text())
        assert beat["pid"] == os.getpid() and beat["host"] == socket.gethostname()
        assert _eventually(lambda: json.loads((root / HOLDER).read_text())["heartbeat_unix"] > beat["heartbeat_unix"])
        with pytest.raises(InputError, match=f"pid {os.getpid()} on {socket.gethostname()}"):
            StoreLock(root).acquire()  # a second lock, even in this process, is a second writer
        assert lock.lost is None
        # someone on a host this file lock does not reach took the store over, and beats as a holder does
        # (one of its records may land just before our own beat rewrites the file; its next one is seen)
        assert _eventually(lambda: (_plant_holder(root, "elsewhere", age_s=0), lock.lost is not None)[1], timeout=60)
        assert "pid 4000000 on elsewhere" in lock.lost
    finally:
        lock.release()
    (root / HOLDER).unlink()
    again = StoreLock(root)
    again.acquire()
    again.release()
    assert not (root / HOLDER).exists()


def test_a_scheduler_whose_writer_lost_the_store_admits_no_more_jobs(tmp_path):
    from orchestrator.scheduler import Demand, Outcome, Scheduler

    graph = expand(load_sweep(_sweep_file(tmp_path)))
    store = ResultStore(tmp_path / "s", writable=True)
    store.create()
    ran = []

    def run(job, ctx):
        ran.append(job.id)
        return Outcome()

    lost = lambda: "lost the store" if ran else None  # noqa: E731 - lost once the first job has run
    summary = Scheduler(graph, store, {k: run for k in ("collect", "train", "evaluate", "diagnose", "aggregate")},
                        lambda job: Demand(1, 0), Demand(1, 0), halt=lost).run()
    assert len(ran) == 1 and summary.halted == "lost the store" and summary.exit_code == 1
    assert list(store.records()) == ran


def test_readers_never_take_the_lock(tmp_path, capsys):
    from orchestrator.store_lock import StoreLock
    from tests.orchestrator.synthetic import fill

    store, _ = fill(tmp_path / "s")
    lock = StoreLock(store.root)
    lock.acquire()
    try:
        holder = json.loads((store.root / HOLDER).read_text())["token"]
        for argv in (["status"], ["query", "--metric", "online_success"], ["compare", "--baseline", "lewm"],
                     ["report", "--out", str(tmp_path / "report")]):
            assert main([*argv, "--store", str(store.root)]) == 0, capsys.readouterr().err
        assert json.loads((store.root / HOLDER).read_text())["token"] == holder and lock.lost is None
    finally:
        lock.release()


def test_a_directory_of_sweep_files_runs_in_one_command_and_shared_jobs_run_once(tmp_path, capsys, fake_log):
    """``orchestrator sweep DIR`` runs DIR's files in name order under one lock: a job that two files name
    (the same dataset, the same training) runs once, and each sweep gets its own entry and summary."""
    folder = tmp_path / "set"
    folder.mkdir()
    first, second = folder / "1-first.yaml", folder / "2-second.yaml"
    first.write_text(yaml.safe_dump({**SWEEP, "name": "first"}))
    second.write_text(yaml.safe_dump({**SWEEP, "name": "second", "variants": {"lewm": {}, "no_sigreg": {}}}))
    store = tmp_path / "store"
    assert main(["sweep", str(folder), "--store", str(store), "--dry-run"]) == 0
    tables = capsys.readouterr()
    assert tables.out.count(" jobs, ") == 2 and "cost estimate of these" in tables.err
    assert main(["sweep", str(folder), "--store", str(store)]) == 0
    out = capsys.readouterr().out
    assert out.count(f"store: {store}") == 2
    ran = [job for _, job in _ran(fake_log)]
    assert len(ran) == len(set(ran)) == len(_job_ids(first) | _job_ids(second))
    assert sorted(s["name"] for s in ResultStore(store).sweeps()) == ["first", "second"]
    (folder / "3-again.yaml").write_text((folder / "1-first.yaml").read_text())   # a second file named "first"
    assert main(["sweep", str(folder), "--store", str(store)]) == 2
    assert "two sweep files are named 'first'" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["sweep", str(empty), "--store", str(store)]) == 2
