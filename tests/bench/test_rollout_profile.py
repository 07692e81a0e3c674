"""bench/bench_rollout_profile.py runs end to end at tiny sizes, so that it cannot rot (issue 15).

One ``--quick`` subprocess run on the ``tiny`` preset with the ``aot_eager`` compile backend (dynamo
traces the rollout without building C++ kernels, which takes minutes with a cold cache). It asserts on
the JSON's layout and internal consistency only, never on wall time, and on the results file holding
every figure the page's section reads; a compile failure must be reported with its reason, which the
second test checks without a subprocess.
"""

from __future__ import annotations

import importlib.util
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[2]
BENCH = ROOT / "bench" / "bench_rollout_profile.py"
SECTION = ROOT / "bench" / "sections" / "40_rollout_profile.md.in"


def test_rollout_profile_quick_tiny(tmp_path):
    out, results = tmp_path / "profile.json", tmp_path / "results.json"
    proc = subprocess.run(
        [sys.executable, str(BENCH), "--quick", "--preset", "tiny", "--compile-backend", "aot_eager",
         "--json", str(out), "--results", str(results)],
        cwd=str(ROOT), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, \
        f"exit {proc.returncode}\nstdout:\n{proc.stdout[-3000:]}\nstderr:\n{proc.stderr[-6000:]}"
    d = json.loads(out.read_text())
    assert d["preset"] == "tiny" and d["threads"] == 1 and d["samples"] == 64
    summary = [ln for ln in proc.stdout.splitlines() if ln.startswith("summary: ")]
    assert summary == [d["summary"]]

    # the profile: every self time lands in one category and one phase, and the shares add up
    assert set(d["profiles"]) == {"eager", "window", "bf16"} | ({"compiled"} & set(d["timing"]))
    for name, prof in d["profiles"].items():
        total = prof["ms_per_rollout"]
        assert total > 0, name
        assert set(prof["categories_ms"]) <= set(d["categories"])
        assert math.isclose(sum(prof["categories_ms"].values()), total, rel_tol=1e-6)
        assert math.isclose(sum(prof["phases_ms"].values()), total, rel_tol=1e-6)
        assert prof["categories_ms"]["matmul"] > 0
        assert prof["categories_ms"]["attention kernel"] > 0, name
    eager_phases = d["profiles"]["eager"]["phases_ms"]
    assert {"steps 0-2: new token vs cached keys", "steps 3-4: window re-run", "output projector",
            "action encoder + modulations"} <= set(eager_phases)
    assert "whole window (reference)" in d["profiles"]["window"]["phases_ms"]
    assert "steps 3-4: window re-run" not in d["profiles"]["window"]["phases_ms"]
    for phase, cats in d["profiles"]["eager"]["phase_categories_ms"].items():
        assert math.isclose(sum(cats.values()), eager_phases[phase], rel_tol=1e-6)

    # throughput and agreement for every variant that ran; the compile either ran or says why not
    fpc = d["flops_per_candidate"]
    assert fpc["window"] > fpc["model"] > 0
    ran = set(d["timing"])
    assert {"eager", "window", "sdpa_math", "bf16"} <= ran and ran == set(d["agreement"]) == set(d["variants"])
    assert ("compiled" in ran) != ("compiled" in d["compile"]["failed"])
    if "compiled" in ran:
        assert d["compile"]["graphs"] == 1  # built once: every call of the run has the first call's inputs
    for reason in d["compile"]["failed"].values():
        assert reason and reason in proc.stdout
    for name, t in d["timing"].items():
        assert t["cand_per_s_cpu"] > 0 and t["cand_per_s_wall"] > 0 and t["x_eager"] > 0, name
        assert t["matmul_share_cpu"] > 0 and math.isfinite(t["max_abs_latent_diff"]), name
        assert len(t["x_eager_rounds"]) == len(t["cpu_s_rounds"]) == 2, name
    assert d["timing"]["eager"]["max_abs_latent_diff"] == 0.0
    for name, a in d["agreement"].items():
        assert a["requests"] == 1 and len(a["spearman"]) == 1
        assert 0 <= a["argmin_same"] <= 1 and 0 <= a["plan_identical"] <= 1
        assert 0 <= a["elites_same_order"] <= a["elites_same_set"] <= 1
    base = d["agreement"]["eager"]
    assert base["max_abs_cost_diff"] == 0.0 and base["spearman"] == [1.0] and base["plan_identical"] == 1
    # float32 variants compute the same costs up to rounding: the same ranking of the first population
    for name in ("window", "sdpa_math") + (("compiled",) if "compiled" in ran else ()):
        a = d["agreement"][name]
        assert a["max_cost_diff_over_spread"] < 1e-3 and a["spearman"][0] > 0.9999, (name, a)
    # the costs vary across candidates, so the agreement figures are not vacuous
    assert base["min_relative_cost_spread"] > 1e-4

    # the results file holds every figure of the page's section (the compiled ones where it compiled)
    figures = json.loads(results.read_text())["figures"]
    placeholders = " ".join(re.findall(r"\{\{(.+?)\}\}", SECTION.read_text()))
    page = set(re.findall(r"bench_rollout_profile\.(\w+)", placeholders))
    if "compiled" not in ran:
        page = {k for k in page if "compiled" not in k}
    assert page <= set(figures), sorted(page - set(figures))
    assert figures["share_matmul_eager"] == d["profiles"]["eager"]["categories_ms"]["matmul"] / \
        d["profiles"]["eager"]["ms_per_rollout"]
    assert figures["cand_per_s_window"] == d["timing"]["window"]["cand_per_s_cpu"]


def test_compile_failure_is_reported_not_raised():
    spec = importlib.util.spec_from_file_location("bench_rollout_profile", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    compiled, seconds, reason = mod.compile_rollout(lambda x: x + 1, "no_such_backend", (torch.zeros(2),))
    assert compiled is None and seconds is None
    assert "no_such_backend" in reason
