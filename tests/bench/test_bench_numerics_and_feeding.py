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
sys.path.insert(0, str(ROOT / "bench"))

import bench_numerics  # noqa: E402

PATHS = ("default", "fast")


def _run(argv: list[str], timeout: int) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, *argv], cwd=str(ROOT), capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"exit {proc.returncode}\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
    return proc


def test_the_numerics_bench_times_both_paths_and_profiles_a_training_step(tmp_path):
    out = tmp_path / "numerics.json"
    proc = _run([str(ROOT / "bench" / "bench_numerics.py"), "--train-preset", "tiny", "--plan-presets", "tiny",
                 "--steps", "2", "--samples", "32", "--repeats", "1", "--episodes", "8", "--profile",
                 "--json", str(out), "--results", str(tmp_path / "profile.json")], 600)
    data = json.loads(out.read_text())
    runs, best = data["runs"], data["best"]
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
    # a --profile run writes the profile's figures (the page's names, at these presets); the table's come
    # from the same runs
    profile = json.loads((tmp_path / "profile.json").read_text())
    assert profile["benchmark"] == f"bench_numerics_profile_{bench_numerics.cpu_isa()}"
    for path in PATHS:
        for family in ("matmul", "attention_sdpa_fwd_bwd", "gelu", "sigreg_cos_sin", "copies_reshapes", "patch_conv",
                       "layernorm", "other"):
            assert profile["figures"][f"share_{family}_{path}"] >= 0
        for backend in ("sdpa", "matmul_softmax"):
            low, high = (profile["figures"][f"attention_ms_{backend}_{path}_{end}"] for end in ("low", "high"))
            assert 0 < low <= high
    table = bench_numerics.table_figures(runs, best)
    for path in PATHS:
        assert table[f"sgemm_gflops_{path}_low"] <= table[f"sgemm_gflops_{path}_high"] == best[path]["peak_gflops"]
        assert table[f"train_tiny_clips_per_cpu_s_{path}"] > 0 and table[f"cem_tiny_candidates_per_cpu_s_{path}"] > 0
        assert table[f"probe_sgemm_gflops_{path}"] > 0 and 0 < table[f"probe_error_{path}"] < 1e-5
    assert table["train_tiny_gflop_per_step"] > 0 and table["sgemm_fast_over_default_low"] > 0
    assert 0 < table["train_tiny_of_fast_peak"] and 0 < table["cem_tiny_of_fast_peak"]


def test_the_feeding_bench_reads_each_training_rate_from_the_store(tmp_path):
    out = tmp_path / "feeding.json"
    proc = _run([str(ROOT / "bench" / "bench_sweep_feeding.py"), "--preset", "tiny", "--steps", "2",
                 "--episodes", "16", "--eval-episodes", "1", "--store", str(tmp_path / "store"),
                 "--json", str(out), "--results", str(tmp_path / "feeding_results.json")], 600)
    d = json.loads(out.read_text())
    lone, pair, beside = d["lone"], d["pair"], d["beside_eval"]
    assert lone["seed"] == 100 and sorted(r["seed"] for r in pair) == [101, 102] and beside["seed"] == 103
    for r in (lone, *pair, beside):
        assert r["clips_per_second"] > 0 and 0 < r["cpu_share"] < 4 and r["numerics"] == numerics.path()
    for r in (*pair, beside):
        assert r["of_lone"] == pytest.approx(r["clips_per_second"] / lone["clips_per_second"], rel=1e-9)
    assert proc.stdout.count("of alone") == 3
    figures = json.loads((tmp_path / "feeding_results.json").read_text())["figures"]
    assert figures["lone_clips_per_s"] == lone["clips_per_second"]
    for key in ("pair_clips_per_s_1", "pair_clips_per_s_2", "pair_cpu_share_1", "pair_cpu_share_2",
                "pair_of_lone_1", "pair_of_lone_2", "lone_cpu_share", "beside_eval_clips_per_s",
                "beside_eval_cpu_share"):
        assert figures[key] > 0
    assert figures["beside_eval_of_lone"] == pytest.approx(beside["of_lone"], rel=1e-9)
