"""Every stage on the contact-rich Cube task: collection, training, online evaluation, diagnostics.

Cube is the task where random candidates rarely touch the cube, so real costs tie; the diagnostics
must count those pairs (undefined or low-support) instead of ranking simulator noise.
"""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.data.collect import CollectConfig, chunk_indices, collect_range, write_dataset
from dalewm.data.dataset import open_dataset
from dalewm.diagnostics.config import DiagnosticsConfig
from dalewm.planning.cem import CEMConfig
from dalewm.train import TrainConfig, fit
from dalewm.model.objective import VARIANTS


@pytest.fixture(scope="module")
def cube_dataset(tmp_path_factory):
    # 30 episodes: 3 held-out trajectories, 2 of them longer than 24 steps: one per diagnostic pair or
    # evaluation episode (units never share a trajectory)
    cfg = CollectConfig(task="cube", policy="expert", episodes=30, resolution=32, seed=0, max_steps=30)
    out = tmp_path_factory.mktemp("cube") / "data"
    write_dataset(cfg, out, ((i, collect_range(cfg, i)) for i in chunk_indices(cfg.episodes, 6)))
    return open_dataset(out)


def test_cube_trains_evaluates_and_is_diagnosed(ray_session, cube_dataset, tmp_path):
    from workers.diagnostics import run_diagnostics
    from workers.evaluation import evaluate

    ds = cube_dataset
    assert ds.raw_action_dim == 5 and ds.task_state.shape[1] == 3
    result = fit(TrainConfig(dataset=str(ds.path), out=str(tmp_path / "ckpt"), objective=VARIANTS["dalewm"], preset="tiny",
                             epochs=1, seed=0, max_steps_per_epoch=3, max_val_steps=1, threads=1, progress=False))
    assert np.isfinite(result.losses["loss_total"]).all() and "loss_goal" in result.losses
    spec = {"kind": "checkpoint", "path": str(result.checkpoints[1])}

    ev = evaluate(spec, str(ds.path), eval_seeds=(0,), episodes=2, workers=1,
                  solver=CEMConfig(samples=16, iterations=2, elites=4))
    dims, success = ev.arrays["success"]
    assert dims == ("eval_seed", "episode") and success.shape == (1, 2)
    assert 0.0 <= ev.metrics["online_success"].value <= 100.0

    diag = run_diagnostics(spec, ds, ["plan_real", "cost_range_ratio"],
                           DiagnosticsConfig(plan_real_pairs=2, candidates=16, pairs_per_call=2), workers=1)
    plan_real = diag["plan_real"]
    distinct = plan_real.arrays["real_distinct"][1]
    assert distinct.shape == (2,) and np.all((distinct >= 1) & (distinct <= 16))
    summary = plan_real.attrs["summary"]
    # Every pair is either defined (counted in n), or undefined and counted as such.
    assert plan_real.metrics["plan_real_spearman"].n + summary["undefined"] == 2
    assert summary["low_support"] == int(np.sum(distinct < 3))
    assert diag["cost_range_ratio"].metrics["cost_range_ratio"].value >= 1.0
