"""Kill the orchestrator (SIGKILL, a real subprocess) in the middle of a sweep, run it again, and get
the same store as an uninterrupted run: same jobs, same numbers (determinism on CPU)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[2]

SWEEP = {
    "name": "resume", "task": "tworoom", "preset": "tiny",
    "dataset": {"episodes": 40, "max_steps": 50},  # 4 held-out trajectories: one per episode or pair
    "variants": {"lewm": {}, "dalewm": {}},
    "train": {"seeds": [0], "epochs": 1, "max_steps_per_epoch": 6, "max_val_steps": 1},
    "evaluate": {"episodes": 2, "seeds": [0], "budget": 30,
                 "cem": {"samples": 16, "iterations": 2, "elites": 4}},
    "diagnostics": {"run": ["plan_real"], "plan_real_pairs": 3, "candidates": 8},
    "resources": {"sim_workers": 1, "gpus_per_train": 0, "model_server_gpus": 0},
}


def _start(sweep_file: Path, store: Path) -> subprocess.Popen:
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "sweep", str(sweep_file), "--store", str(store),
                             "--num-cpus", "2"], cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True, text=True)


def _finish(proc: subprocess.Popen, timeout: float = 600) -> tuple[int, str]:
    try:
        out, _ = proc.communicate(timeout=timeout)
    finally:
        _kill_group(proc)
    return proc.returncode, out


def _kill_group(proc: subprocess.Popen) -> None:
    """SIGKILL the orchestrator's process group: the driver and the Ray processes it started."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def _done_jobs(store: Path) -> dict[str, str]:
    jobs = store / "jobs"
    if not jobs.is_dir():
        return {}
    from orchestrator.store import ResultStore

    return {k: v["kind"] for k, v in ResultStore(store).records().items() if v["state"] == "done"}


def _numbers(store: Path) -> dict:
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


def test_sigkill_then_resume_gives_the_uninterrupted_results(tmp_path):
    sweep_file = tmp_path / "resume.yaml"
    sweep_file.write_text(yaml.safe_dump(SWEEP))
    full, resumed = tmp_path / "full", tmp_path / "resumed"

    rc, out = _finish(_start(sweep_file, full))
    assert rc == 0, out

    proc = _start(sweep_file, resumed)
    deadline = time.monotonic() + 400
    try:
        while "train" not in _done_jobs(resumed).values():
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, "no training job finished in time"
            time.sleep(0.5)
    finally:
        _kill_group(proc)
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    before = _done_jobs(resumed)
    assert "aggregate" not in before.values()  # killed in the middle

    rc, out = _finish(_start(sweep_file, resumed))
    assert rc == 0, out
    assert "reused" in out  # finished jobs were skipped, not re-run

    a, b = _numbers(full), _numbers(resumed)
    assert sorted(a) == sorted(b)
    for key in a:
        assert a[key][0] == b[key][0] or all(np.isclose(a[key][0][m], b[key][0][m], equal_nan=True, rtol=0, atol=0)
                                              for m in a[key][0]), key
        for name in a[key][1]:
            np.testing.assert_array_equal(a[key][1][name], b[key][1][name], err_msg=f"{key} {name}")
