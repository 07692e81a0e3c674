"""bench/gpu_check.sh runs on a CPU at tiny sizes and writes every figure the GPU run reports (issue 15).

One subprocess run of the whole check (collect, train, model server against one-at-a-time planning,
``orchestrator evaluate`` and ``diagnose``), so that the script cannot rot between GPU runs. It asserts
on the JSON's layout and sanity only, never on wall time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_gpu_check_tiny_on_cpu(tmp_path):
    out = tmp_path / "gpu_check.json"
    env = dict(os.environ, PYTHON=sys.executable)
    proc = subprocess.run(
        ["bash", str(ROOT / "bench" / "gpu_check.sh"), "--device", "cpu", "--tiny", "--out", str(out),
         "--work", str(tmp_path / "work")],
        cwd=str(ROOT), env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, \
        f"exit {proc.returncode}\nstdout:\n{proc.stdout[-3000:]}\nstderr:\n{proc.stderr[-6000:]}"
    assert f"JSON written to {out}" in proc.stdout
    d = json.loads(out.read_text())

    assert d["ok"] is True and d["failed"] == []
    assert d["tiny"] is True and d["device_type"] == "cpu"
    assert d["device"] and d["torch"] and d["total_s"] > 0

    train = d["train"]
    assert "error" not in train and "flops_error" not in train, train.get("error") or train.get("flops_error")
    assert train["settings"]["preset"] == "tiny" and train["settings"]["precision"] == "32"
    assert train["clips_per_second"] > 0 and train["steady_clips_per_second"] > 0
    assert train["flops_per_step"] > 0 and train["achieved_tflops"] > 0
    assert train["mfu"] is None and train["peak_bf16_tflops"] is None  # no MFU on a CPU
    assert train["compute_only"]["clips_per_second"] > 0 and train["compute_only"]["mfu"] is None
    assert Path(train["checkpoint"]).is_file() and train["wall_s"] > 0

    server = d["server"]
    assert "error" not in server, server.get("error")
    assert server["ms_per_plan"] > 0 and server["sequential"]["ms_per_plan"] > 0 and server["speedup"] > 0
    assert server["mean_batch_size"] >= 1
    assert server["concurrent"]["device"] == "cpu"
    # on a CPU one request per model call: the server's plans equal one-at-a-time planning bit for bit
    assert server["plans_identical"] is True

    e2e = d["end_to_end"]
    assert "error" not in e2e, e2e.get("error")
    for name in ("evaluate", "diagnose"):
        job = e2e[name]
        assert job["exit_code"] == 0, job
        assert job["wall_s"] > 0 and job["device_option"] is None
    assert e2e["evaluate"]["output"]["n"] == d["sizes"]["e2e_episodes"]
    assert "plan_real" in e2e["diagnose"]["output"]
