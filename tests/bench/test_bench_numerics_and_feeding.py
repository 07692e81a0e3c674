"""bench/bench_numerics.py and bench/bench_sweep_feeding.py run end to end at tiny sizes, so they cannot rot
(issue 24). They assert on the figures' layout and their consistency, never on wall time."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dalewm import numerics

ROOT = Path(__file__).resolve().parents[2]


def _run(argv: list[str], timeout: int) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, *argv], cwd=str(ROOT), capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"exit {proc.returncode}\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
    return proc


def test_the_numerics_bench_times_both_paths_and_profiles_a_training_step(tmp_path):
    out = tmp_path / "numerics.json"
    proc = _run([str(ROOT / "bench" / "bench_numerics.py"), "--train-preset", "tiny", "--plan-presets", "tiny",
                 "--steps", "2", "--samples", "32", "--repeats", "1", "--episodes", "8", "--profile",
                 "--json", str(out)], 600)
    best = json.loads(out.read_text())["best"]
    assert best["default"]["path"] == numerics.DEFAULT
    can_load = numerics.library() is not None and numerics.cpu_vendor() != "GenuineIntel"
    assert best["fast"]["path"] == (numerics.OVERRIDE if can_load else numerics.DEFAULT)
    for run in best.values():
        assert run["threads"] == 1 and run["peak_gflops"] > 0
        assert run["train"]["gflop_per_step"] > 0 and run["train"]["clips_per_cpu_s"] > 0
        # executed GFLOP/s is the step's FLOPs times steps per CPU-second
        steps = run["train"]["clips_per_cpu_s"] / run["train"]["batch"]
        assert run["train"]["gflops"] == pytest.approx(steps * run["train"]["gflop_per_step"], rel=1e-9)
        assert run["plan"]["tiny"]["candidates_per_cpu_s"] > 0 and run["plan"]["tiny"]["gflop_per_candidate"] > 0
        shares = run["profile"]
        assert sum(shares.values()) == pytest.approx(1.0, abs=1e-6) and shares["matmul"] > 0
    assert "train tiny clips/CPU-s" in proc.stdout and "CEM tiny candidates/CPU-s" in proc.stdout


def test_the_feeding_bench_reads_each_training_rate_from_the_store(tmp_path):
    out = tmp_path / "feeding.json"
    proc = _run([str(ROOT / "bench" / "bench_sweep_feeding.py"), "--preset", "tiny", "--steps", "2",
                 "--episodes", "16", "--eval-episodes", "1", "--store", str(tmp_path / "store"),
                 "--json", str(out)], 600)
    d = json.loads(out.read_text())
    lone, pair, beside = d["lone"], d["pair"], d["beside_eval"]
    assert lone["seed"] == 100 and sorted(r["seed"] for r in pair) == [101, 102] and beside["seed"] == 103
    for r in (lone, *pair, beside):
        assert r["clips_per_second"] > 0 and 0 < r["cpu_share"] < 4 and r["numerics"] == numerics.path()
    for r in (*pair, beside):
        assert r["of_lone"] == pytest.approx(r["clips_per_second"] / lone["clips_per_second"], rel=1e-9)
    assert proc.stdout.count("of alone") == 3
