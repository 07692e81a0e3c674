"""The diagnostics through Ray (model server + simulation workers) give the in-process numbers."""

from __future__ import annotations

import numpy as np
import pytest
import ray

from dalewm.data.dataset import split_episodes
from dalewm.diagnostics.config import DIAGNOSTICS, DiagnosticsConfig
from dalewm.diagnostics.runner import run_local_spec
from dalewm.planning.solver_configs import CEMConfig
from workers.diagnostics import run_diagnostics, start_sim_workers
from workers.model_server import start_model_server

SMALL = DiagnosticsConfig(plan_real_pairs=4, candidates=16, cem_pairs=3,
                          solver=CEMConfig(samples=32, iterations=4, elites=6),
                          stage_candidates=12, pairs_per_call=2)


def _assert_same(remote: dict, local: dict, exact: bool) -> None:
    assert list(remote) == list(local)
    for name in local:
        assert remote[name].metrics.keys() == local[name].metrics.keys()
        for key, (dims, values) in local[name].arrays.items():
            got_dims, got = remote[name].arrays[key]
            assert got_dims == dims, (name, key)
            if exact or values.dtype.kind != "f":
                np.testing.assert_array_equal(got, values, err_msg=f"{name}.{key}")
            else:
                np.testing.assert_allclose(got, values, rtol=1e-4, atol=1e-5, err_msg=f"{name}.{key}")


def test_oracle_through_ray_is_bit_identical_to_in_process_for_any_worker_count(ray_session, tiny_tworoom):
    spec = {"kind": "oracle", "task": "tworoom", "dataset": str(tiny_tworoom.path)}
    local = run_local_spec(DIAGNOSTICS, spec, tiny_tworoom, SMALL)
    server = start_model_server({"model": spec})
    workers = start_sim_workers(2, tiny_tworoom.resolution)
    try:
        for k in (1, 2):
            seen = []
            remote = run_diagnostics(spec, tiny_tworoom, DIAGNOSTICS, SMALL, server=server, sim_workers=workers[:k],
                                     progress=lambda stage, done, total: seen.append((stage, done, total)))
            _assert_same(remote, local, exact=True)
            assert ("plan_real", 4, 4) in seen and ("cem_stage", 3, 3) in seen
            assert [d for s, d, _ in seen if s == "plan_real"] == [0, 2, 4]
        assert remote["plan_real"].metrics["plan_real_spearman"].value == pytest.approx(1.0)
    finally:
        for actor in [server, *workers]:
            ray.kill(actor)


def test_pusht_real_costs_through_ray_are_the_in_process_ones(ray_session, tiny_pusht):
    """Plan-Real, CEM-stage and margin against every PushT real cost, and the agent-only ceiling beside them,
    from simulation-worker rollouts."""
    spec = {"kind": "oracle", "task": "pusht", "dataset": str(tiny_pusht.path)}
    cfg = DiagnosticsConfig(plan_real_pairs=3, candidates=12, cem_pairs=2,
                            solver=CEMConfig(samples=24, iterations=3, elites=4),
                            stage_candidates=8)
    which = ["plan_real", "cem_stage", "margin"]
    local = run_local_spec(which, spec, tiny_pusht, cfg)
    remote = run_diagnostics(spec, tiny_pusht, which, cfg, workers=1)
    assert list(remote) == ["plan_real", "plan_real.pose", "plan_real.block", "cem_stage", "cem_stage.pose",
                            "cem_stage.block", "margin", "margin.pose", "margin.block"]
    _assert_same(remote, local, exact=True)
    for name, res in remote.items():
        assert res.attrs["real_cost"] == (name.partition(".")[2] or "paper")
        if not name.startswith("margin"):   # the simulation workers' world scores the reference cost too
            assert any(m.endswith("_agent_only") for m in res.metrics)
    # the two real costs rank one population: same latent costs, different real costs
    np.testing.assert_array_equal(remote["plan_real"].arrays["latent_cost"][1],
                                  remote["plan_real.pose"].arrays["latent_cost"][1])
    assert not np.array_equal(remote["plan_real"].arrays["real_cost"][1], remote["plan_real.pose"].arrays["real_cost"][1])
    assert remote["plan_real.pose"].metrics["plan_real_spearman"].value == pytest.approx(1.0)


def test_learned_checkpoint_through_ray_matches_in_process(ray_session, tiny_tworoom, tmp_path):
    from dalewm.model.checkpoint import save_checkpoint
    from dalewm.model.config import model_config
    from dalewm.model.objective import Objective
    from dalewm.model.world_model import LeWorldModel

    split = split_episodes(tiny_tworoom.num_episodes, 0)
    model = LeWorldModel(model_config("tiny"), tiny_tworoom.raw_action_dim, Objective.of("dalewm"), seed=0)
    path = save_checkpoint(tmp_path / "epoch_001.ckpt", model, preset="tiny",
                           norm=tiny_tworoom.norm_stats(split.train), dataset=tiny_tworoom.identity(), task="tworoom",
                           epoch=1, global_step=0, train={"seed": 0}, split=split.to_dict())
    spec = {"kind": "checkpoint", "path": str(path)}
    which = ["plan_real", "cem_stage", "margin", "probes"]
    local = run_local_spec(which, spec, tiny_tworoom, SMALL)
    remote = run_diagnostics(spec, str(tiny_tworoom.path), which, SMALL, workers=2)  # starts and stops its actors
    # Pairs, candidates and seeds are the same; floats agree to BLAS rounding across processes.
    _assert_same(remote, local, exact=False)


def test_a_restarted_simulation_worker_still_serves(ray_session, tiny_tworoom):
    spec = {"kind": "oracle", "task": "tworoom", "dataset": str(tiny_tworoom.path)}
    cfg = DiagnosticsConfig(plan_real_pairs=3, candidates=8)
    server = start_model_server({"model": spec})
    workers = start_sim_workers(1, tiny_tworoom.resolution)
    try:
        before = run_diagnostics(spec, tiny_tworoom, ["plan_real"], cfg, server=server, sim_workers=workers)
        ray.kill(workers[0], no_restart=False)          # dies; max_restarts brings it back
        after = run_diagnostics(spec, tiny_tworoom, ["plan_real"], cfg, server=server, sim_workers=workers)
        np.testing.assert_array_equal(after["plan_real"].arrays["real_cost"][1],
                                      before["plan_real"].arrays["real_cost"][1])
    finally:
        for actor in [server, *workers]:
            ray.kill(actor)
