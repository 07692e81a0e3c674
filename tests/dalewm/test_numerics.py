"""The matmul path (dalewm/numerics.py): the fast path agrees with the default one to float32 tolerance on a
training step and a CEM plan, each process names the path it runs, bad settings are refused, and the
probe's verdict is cached per machine.

The agreement test runs the same computation in two fresh processes (the path is chosen before torch
loads), ``DALEWM_FAST_MATMUL=0`` and ``=1``, and compares what they print.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dalewm import numerics
from dalewm.errors import InputError

ROOT = Path(__file__).resolve().parents[2]

CHILD = r"""
import json
import dalewm
import numpy as np
import torch
from dalewm import numerics
from dalewm.model.config import PRESETS
from dalewm.model.objective import VARIANTS
from dalewm.model.latent_world_model import LatentWorldModel
from dalewm.model.sigreg import SIGReg
from dalewm.model.world_model import LeWorldModel
from dalewm.observations import Observations
from dalewm.planning.actions import ActionNormalizer
from dalewm.planning.cem import CEMConfig
from dalewm.planning.planner import plan_requests
from dalewm.planning.requests import PlanRequest

torch.set_num_threads(1)
cfg = PRESETS["tiny"]
model = LeWorldModel(cfg, 2, VARIANTS["dalewm"], seed=0).train()
g = torch.Generator().manual_seed(1)
with torch.no_grad():   # weights away from their start, so that every term and head has a gradient
    for p in model.parameters():
        p.add_(0.3 * torch.randn(p.shape, generator=g))
r = cfg.resolution
batch = {"pixels": torch.randint(0, 256, (8, 4, r, r, 3), generator=g, dtype=torch.uint8),
         "actions": torch.randn(8, 3, 10, generator=g),   # blocks of 5 raw 2-D actions
         "reward": torch.randn(8, 4, generator=g), "value": torch.randn(8, 4, generator=g)}
torch.manual_seed(0)
losses = model.losses(batch, SIGReg(seed=0))
losses["loss_total"].backward()
grads = torch.cat([p.grad.reshape(-1) for p in model.parameters() if p.grad is not None])

planner = LatentWorldModel(model.eval())
rng = np.random.default_rng(0)
obs = lambda: Observations(rng.integers(0, 256, size=(1, r, r, 3), dtype=np.uint8), np.zeros((1, 2)))
norm = ActionNormalizer(np.zeros(2), np.ones(2), -np.ones(2), np.ones(2))
req = PlanRequest(obs(), obs(), seed=3, solver=CEMConfig(samples=64, iterations=2, elites=8),
                  snapshot_iters=(0,), normalizer=norm)
(res,) = plan_requests(planner, [req])
print(json.dumps({"path": numerics.path(), "losses": {k: float(v) for k, v in losses.items()},
                  "grads": grads.tolist(), "first_round_costs": res.snapshots[0][1].tolist(),
                  "plan": res.plan.tolist()}))
"""


def _run(flag: str) -> dict:
    env = dict(os.environ, DALEWM_FAST_MATMUL=flag, OMP_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-c", CHILD], cwd=str(ROOT), env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(numerics.library() is None or numerics.cpu_vendor() == "GenuineIntel"
                    or numerics.platform.machine() != "x86_64",
                    reason="the override cannot load here (not built, not x86, or an Intel CPU MKL serves well)")
def test_the_fast_path_agrees_with_the_default_on_a_training_step_and_a_cem_plan():
    default, fast = _run("0"), _run("1")
    assert default["path"] == numerics.DEFAULT and fast["path"] == numerics.OVERRIDE
    assert default["losses"].keys() == fast["losses"].keys() and len(default["losses"]) >= 3
    for name, value in default["losses"].items():
        assert fast["losses"][name] == pytest.approx(value, rel=1e-4, abs=1e-6), name
    g0, g1 = np.asarray(default["grads"]), np.asarray(fast["grads"])
    assert np.abs(g0).max() > 0
    assert np.abs(g1 - g0).max() <= 1e-4 * np.abs(g0).max()
    # the same sampled candidates cost the same to float32 rounding; so the plans agree too
    c0, c1 = np.asarray(default["first_round_costs"]), np.asarray(fast["first_round_costs"])
    assert c0.shape == (64,) and np.ptp(c0) > 0
    np.testing.assert_allclose(c1, c0, rtol=1e-4, atol=1e-6 * np.abs(c0).max())
    np.testing.assert_allclose(np.asarray(fast["plan"]), np.asarray(default["plan"]), atol=1e-4)


def test_this_process_names_its_path_and_why():
    d = numerics.describe()
    assert d["path"] in (numerics.DEFAULT, numerics.OVERRIDE) and d["reason"]
    if d["path"] == numerics.OVERRIDE:   # then MKL really is the one in use, loaded before torch
        assert "_mkl_vendor" in Path("/proc/self/maps").read_text()


def test_a_bad_setting_is_one_clear_error(monkeypatch):
    monkeypatch.setenv(numerics.ENV, "fastest")
    with pytest.raises(InputError, match="DALEWM_FAST_MATMUL: fastest: must be auto, 0 or 1"):
        numerics.check_setting()
    monkeypatch.setenv(numerics.ENV, "0")
    numerics.check_setting()


def test_the_cli_refuses_a_bad_setting_with_exit_2():
    env = dict(os.environ, DALEWM_FAST_MATMUL="fastest")
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "numerics"], cwd=str(ROOT), env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "orchestrator numerics: error: DALEWM_FAST_MATMUL: fastest: must be auto, 0 or 1"]


def test_the_probe_verdict_is_cached_per_machine(tmp_path, monkeypatch):
    lib = numerics.library()
    if lib is None:
        pytest.skip("the override was not built")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    calls = []

    def probe():
        calls.append(1)
        return numerics.Verdict(True, "probed", 80.0, 200.0, 3e-7, 4e-7)

    monkeypatch.setattr(numerics, "probe", probe)
    first = numerics.verdict_for(lib)
    again = numerics.verdict_for(lib)
    assert first == again and calls == [1]
    cached = json.loads((tmp_path / "dalewm" / "numerics.json").read_text())
    assert list(cached.values()) == [{"use": True, "reason": "probed", "default_gflops": 80.0,
                                      "override_gflops": 200.0, "default_error": 3e-7, "override_error": 4e-7}]
    numerics.verdict_for(lib, refresh=True)
    assert calls == [1, 1]


def test_the_probe_turns_the_override_down_where_it_disagrees_or_is_not_faster(monkeypatch):
    def fake_runs(figures):
        def run(argv, env, **kw):
            f = figures[env[numerics.ENV]]
            return subprocess.CompletedProcess(argv, 0, stdout=json.dumps(f) + "\n")
        return run

    base = {"path": numerics.DEFAULT, "gflops": 86.0, "error": 3e-7}
    cases = [({"path": numerics.OVERRIDE, "gflops": 200.0, "error": 4e-7}, True),
             ({"path": numerics.OVERRIDE, "gflops": 200.0, "error": 1e-4}, False),   # disagrees
             ({"path": numerics.OVERRIDE, "gflops": 90.0, "error": 3e-7}, False),    # not faster
             ({"path": numerics.DEFAULT, "gflops": 200.0, "error": 3e-7}, False)]    # did not load
    for fast, use in cases:
        monkeypatch.setattr(numerics.subprocess, "run", fake_runs({"0": base, "1": fast}))
        assert numerics.probe().use is use, fast


def test_two_cpus_that_share_a_bare_model_name_do_not_share_a_verdict(monkeypatch):
    lib = numerics.library()
    if lib is None:
        pytest.skip("the override was not built")
    zen3 = {"model name": "AMD EPYC", "cpu family": "25", "model": "1", "flags": "fpu avx avx2 fma"}
    zen4 = dict(zen3, model="17", flags="fpu avx avx2 fma avx512f avx512bw")
    monkeypatch.setattr(numerics, "_cpuinfo", lambda: zen3)
    key3 = numerics._cache_key(lib)
    monkeypatch.setattr(numerics, "_cpuinfo", lambda: zen4)
    assert numerics._cache_key(lib) != key3
