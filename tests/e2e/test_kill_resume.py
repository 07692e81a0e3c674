"""Kill the orchestrator (SIGKILL, a real subprocess) in the middle of a sweep, run it again, and get
the same store as an uninterrupted run: same jobs, same numbers (determinism on CPU)."""

from __future__ import annotations

import signal
import time

import yaml

from tests.e2e.sweep_runs import assert_same_numbers, done_jobs, finish, kill_group, start_sweep

SWEEP = {
    "name": "resume", "task": "tworoom", "preset": "tiny",
    "dataset": {"episodes": 40, "max_steps": 50},  # 4 held-out trajectories: one per episode or pair
    "variants": {"lewm": {}, "dalewm": {}},
    "train": {"seeds": [0], "epochs": 1, "max_steps_per_epoch": 6, "max_val_steps": 1},
    "evaluate": {"episodes": 2, "seeds": [0], "budget": 30,
                 "solver": {"samples": 16, "iterations": 2, "elites": 4}},
    "diagnostics": {"run": ["plan_real"], "plan_real_pairs": 3, "candidates": 8},
    "resources": {"sim_workers": 1, "gpus_per_train": 0, "model_server_gpus": 0},
}


def test_sigkill_then_resume_gives_the_uninterrupted_results(tmp_path):
    sweep_file = tmp_path / "resume.yaml"
    sweep_file.write_text(yaml.safe_dump(SWEEP))
    full, resumed = tmp_path / "full", tmp_path / "resumed"

    rc, out = finish(start_sweep(sweep_file, full))
    assert rc == 0, out

    proc = start_sweep(sweep_file, resumed)
    deadline = time.monotonic() + 400
    try:
        while "train" not in done_jobs(resumed).values():
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, "no training job finished in time"
            time.sleep(0.5)
    finally:
        kill_group(proc)
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    before = done_jobs(resumed)
    assert "aggregate" not in before.values()  # killed in the middle

    rc, out = finish(start_sweep(sweep_file, resumed))
    assert rc == 0, out
    assert "reused" in out  # finished jobs were skipped, not re-run

    assert_same_numbers(full, resumed)
