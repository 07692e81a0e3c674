"""bench/bench_cli_latency.py runs end to end on a small synthetic store, so it cannot rot. It checks the
layout of what it prints, never the times."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_cli_latency_bench_times_every_interactive_command(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "bench" / "bench_cli_latency.py"), "--store",
                           str(tmp_path / "store"), "--epochs", "1", "--repeats", "1", "--results",
                           str(tmp_path / "cli.json")],
                          cwd=str(ROOT), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    jobs = len(list((tmp_path / "store" / "jobs").iterdir()))   # trainings, evaluations, diagnoses, references
    assert jobs > 24 and lines[1].startswith(f"{jobs} jobs in the store")
    rows = {ln[:48].strip(): ln[48:].split() for ln in lines[3:8]}
    assert list(rows) == ["python -c pass (baseline)", "orchestrator --help", "orchestrator status",
                          "orchestrator query --metric online_success", "orchestrator compare --metric online_success"]
    assert all(float(cpu) > 0 and float(wall) > 0 for cpu, wall in rows.values())
    figures = json.loads((tmp_path / "cli.json").read_text())["figures"]   # the page's names
    assert figures["store_jobs"] == jobs
    for name, (cpu, _) in zip(("python_pass", "help", "status", "query", "compare"), rows.values()):
        assert f"{figures[f'{name}_cpu_s']:.2f}" == cpu
