"""bench/bench_solvers.py runs end to end at tiny sizes on the shipped planners sweep, so it cannot rot
(issue 14). It asserts on the figures' layout and on what the sweep declares, never on wall time, and on
the results file holding every figure the page's section reads."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_every_solver_of_the_planners_sweep_is_timed_against_cem(tmp_path):
    from orchestrator.sweep import load_sweep

    out, results = tmp_path / "solvers.json", tmp_path / "results.json"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "bench_solvers.py"), "--preset", "tiny", "--iterations", "2",
         "--rounds", "1", "--requests", "1", "--threads", "1", "--json", str(out), "--results", str(results)],
        cwd=str(ROOT), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"exit {proc.returncode}\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
    d = json.loads(out.read_text())
    declared = load_sweep(ROOT / "sweeps" / "planners_tworoom.yaml").solvers
    rows = {r["solver"]: r for r in d["solvers"]}
    assert list(rows) == ["cem", "icem", "mppi", "gradient", "cem(goal_start)"] and len(declared) == len(rows)
    assert rows["cem"]["x_cem_wall"] == rows["cem"]["x_cem_cpu"] == 1.0
    for r in rows.values():
        assert r["s_per_plan"] > 0 and r["cpu_s_per_plan"] > 0
        assert abs(r["candidates_per_s"] * r["s_per_plan"] - r["candidates_per_plan"]) < 1e-6 * r["candidates_per_plan"]
    # two rounds per solver instead of the sweep's 30: CEM then scores 300 x 2 candidates per plan
    assert rows["cem"]["candidates_per_plan"] == 600 and rows["gradient"]["candidates_per_plan"] == 600
    assert proc.stdout.count("\n") == 3 + len(rows)  # header, column names, rows, where the figures went
    figures = json.loads(results.read_text())["figures"]
    section = (ROOT / "bench" / "sections" / "50_solvers.md.in").read_text()
    page = set(re.findall(r"bench_solvers\.(\w+)", " ".join(re.findall(r"\{\{(.+?)\}\}", section))))
    assert page <= set(figures), sorted(page - set(figures))
    assert figures["x_cem_cpu_gradient"] == rows["gradient"]["x_cem_cpu"]
