"""Running the orchestrator as a real subprocess in the end-to-end tests, and comparing the stores it
writes: every stored metric and array equal, bit for bit."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
# a test cluster's GCS declares a killed node dead after ~10 s of missed health checks (Ray's default
# takes 30-60 s on a loaded 2-core machine)
FAST_NODE_DEATH = {"health_check_period_ms": 1000, "health_check_failure_threshold": 10}


def start_sweep(sweep_file: Path, store: Path, *extra: str) -> subprocess.Popen:
    """``orchestrator sweep`` in its own process group (embedded Ray on 2 CPUs unless ``extra`` says
    ``--address``), its stdout and stderr together."""
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
    where = list(extra) if "--address" in extra else ["--num-cpus", "2", *extra]
    return subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "sweep", str(sweep_file), "--store", str(store),
                             *where], cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True, text=True)


def finish(proc: subprocess.Popen, timeout: float = 600) -> tuple[int, str]:
    try:
        out, _ = proc.communicate(timeout=timeout)
    finally:
        kill_group(proc)
    return proc.returncode, out


def kill_group(proc: subprocess.Popen) -> None:
    """SIGKILL the orchestrator's process group: the driver and the Ray processes it started."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def done_jobs(store: Path) -> dict[str, str]:
    """job id -> kind of every finished job in ``store``."""
    if not (store / "jobs").is_dir():
        return {}
    from orchestrator.store import ResultStore

    return {k: v["kind"] for k, v in ResultStore(store).records().items() if v["state"] == "done"}


def live_status(store: Path) -> dict:
    """The running orchestrator's STORE/status.json (empty before the first heartbeat)."""
    try:
        return json.loads((store / "status.json").read_text())
    except (OSError, ValueError):
        return {}


def wait_for(predicate, proc: subprocess.Popen, timeout: float, what: str, every: float = 0.5):
    """Poll ``predicate()`` until it returns something truthy; fail if the orchestrator exits first."""
    deadline = time.monotonic() + timeout
    while True:
        found = predicate()
        if found:
            return found
        if proc.poll() is not None:
            raise AssertionError(f"the sweep exited ({proc.returncode}) before {what}:\n{proc.stdout.read()}")
        if time.monotonic() > deadline:
            raise AssertionError(f"not seen within {timeout:g} s: {what}")
        time.sleep(every)


def numbers(store: Path) -> dict:
    """(job id, stage) -> (metrics, arrays) of every finished job but the aggregate (whose report is text)."""
    from orchestrator.store import ResultStore

    s = ResultStore(store)
    out = {}
    for job_id, rec in s.records().items():
        assert rec["state"] == "done", (job_id, rec.get("error"))
        if rec["kind"] == "aggregate":
            continue
        for stage in rec["stages"]:
            result = s.stage(job_id, stage)
            out[(job_id, stage)] = ({k: v.value for k, v in result.metrics.items()},
                                    {k: v for k, (_, v) in result.arrays.items()})
    return out


def assert_same_numbers(a_store: Path, b_store: Path) -> int:
    """Both stores hold the same jobs with bit-identical metrics and arrays; returns the stages compared."""
    a, b = numbers(a_store), numbers(b_store)
    assert sorted(a) == sorted(b)
    for key in a:
        assert a[key][0].keys() == b[key][0].keys(), key
        for m in a[key][0]:
            assert np.array_equal(a[key][0][m], b[key][0][m], equal_nan=True), (key, m, a[key][0][m], b[key][0][m])
        assert a[key][1].keys() == b[key][1].keys(), key
        for name in a[key][1]:
            np.testing.assert_array_equal(a[key][1][name], b[key][1][name], err_msg=f"{key} {name}")
    return len(a)
