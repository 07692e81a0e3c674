"""The suite runner: names, metric names, determinism, and refusing a model that does not fit the data."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dalewm.data.dataset import split_episodes
from dalewm.diagnostics.config import DIAGNOSTICS, DiagnosticsConfig
from dalewm.diagnostics.runner import check_which, run_local_spec, subject_for
from dalewm.envs import make
from dalewm.errors import InputError
from dalewm.planning.model_spec import ModelInfo
from dalewm.planning.solver_configs import CEMConfig

SMALL = DiagnosticsConfig(plan_real_pairs=4, candidates=16, cem_pairs=3,
                          solver=CEMConfig(samples=32, iterations=4, elites=6),
                          stage_candidates=12)

SPEC_METRICS = {
    "plan_real": {"plan_real_spearman"},
    "cem_stage": {"cem_stage_spearman_random", "cem_stage_spearman_mid", "cem_stage_spearman_elite"},
    # the paper's five, the state probe per group of outputs (TwoRoom: the agent), and the perfect
    # single-frame encoder's ceiling of each
    "probes": {f"probe{c}_r2_{p}" for c in ("", "_ceiling") for p in ("state", "inverse_action", "goal_action",
                                                                       "reward", "value", "state_agent")},
    "cost_range_ratio": {"cost_range_ratio"},
    "disp_action_spearman": {"disp_action_spearman"},
    "elite_geometry": {"elite_rho_mean", "elite_rho_cv", "elite_log_spread", "elite_pearson_log"},
    "margin": {"margin_p", "margin_kappa", "margin_tau_a"},
}


def untrained_checkpoint(ds, path, variant="lewm"):
    """A real checkpoint file of an untrained tiny model for ``ds`` (no training needed)."""
    from dalewm.model.checkpoint import save_checkpoint
    from dalewm.model.config import model_config
    from dalewm.model.objective import Objective
    from dalewm.model.world_model import LeWorldModel

    split = split_episodes(ds.num_episodes, 0)
    model = LeWorldModel(model_config("tiny"), ds.raw_action_dim, Objective.of(variant), seed=0)
    return save_checkpoint(path, model, preset="tiny", norm=ds.norm_stats(split.train),
                           dataset=ds.identity(), task=ds.task, epoch=1, global_step=0, train={"seed": 0},
                           split=split.to_dict())


def test_check_which():
    assert check_which(["margin", "plan_real", "margin"]) == ("plan_real", "margin")
    assert check_which(list(DIAGNOSTICS)) == DIAGNOSTICS
    with pytest.raises(ValueError, match="bogus"):
        check_which(["plan_real", "bogus"])
    with pytest.raises(ValueError):
        check_which([""])


def test_every_diagnostic_reports_its_spec_metrics_and_repeats_exactly(tiny_tworoom):
    spec = {"kind": "oracle", "task": "tworoom", "dataset": str(tiny_tworoom.path)}
    a = run_local_spec(DIAGNOSTICS, spec, tiny_tworoom, SMALL)
    b = run_local_spec(DIAGNOSTICS, spec, tiny_tworoom, SMALL)
    assert tuple(a) == DIAGNOSTICS
    for name, res in a.items():
        assert res.stage == name
        assert set(res.metrics) == SPEC_METRICS[name]
        assert res.attrs["task"] == "tworoom" and res.attrs["config"]["seed"] == 0
        for key, (dims, values) in res.arrays.items():
            other_dims, other = b[name].arrays[key]
            assert dims == other_dims and len(dims) == values.ndim
            np.testing.assert_array_equal(values, other)
        if "pairs" in res.arrays:
            assert res.arrays["pairs"][0] == ("pair", "pair_field")
    assert a["probes"].metrics["probe_r2_state"].value == pytest.approx(1.0)  # the oracle latent IS the state
    other_seed = run_local_spec(["plan_real"], spec, tiny_tworoom, SMALL.model_copy(update={"seed": 1}))
    assert not np.array_equal(other_seed["plan_real"].arrays["pairs"][1], a["plan_real"].arrays["pairs"][1])


def test_a_learned_checkpoint_runs_every_diagnostic(tiny_tworoom, tmp_path):
    path = untrained_checkpoint(tiny_tworoom, tmp_path / "epoch_001.ckpt")
    res = run_local_spec(DIAGNOSTICS, {"kind": "checkpoint", "path": str(path)}, tiny_tworoom, SMALL)
    assert res["plan_real"].attrs["model"] == "lewm"
    assert res["plan_real"].arrays["latent_cost"][1].shape == (4, 16)
    assert np.isfinite(res["plan_real"].arrays["latent_cost"][1]).all()
    assert res["elite_geometry"].arrays["rho_mean"][1].shape == (3,)
    assert res["cem_stage"].arrays["latent_cost_elite"][1].shape == (3, 6)
    # The CEM's elite costs are sorted cheapest first.
    assert np.all(np.diff(res["cem_stage"].arrays["latent_cost_elite"][1], axis=1) >= 0)


def _info(ds, **changes):
    split = split_episodes(ds.num_episodes, 0)
    base = ModelInfo(kind="checkpoint", name="lewm", task=ds.task, resolution=ds.resolution,
                     norm=ds.norm_stats(split.train), latent_dim=8, block_dim=5 * ds.raw_action_dim,
                     split=split.to_dict(), dataset_fingerprint=str(ds.attrs["fingerprint"]))
    return dataclasses.replace(base, **changes)


@pytest.mark.parametrize("changes, field", [
    ({"task": "pusht"}, "task"),
    ({"resolution": 64}, "resolution"),
    ({"dataset_fingerprint": "0123456789abcdef"}, "fingerprint"),
    ({"block_dim": 25}, "action"),
    ({"split": {"val": [0, 999]}}, "split"),
])
def test_a_model_that_does_not_fit_the_dataset_is_refused(tiny_tworoom, changes, field):
    task = make("tworoom", resolution=tiny_tworoom.resolution)
    subject = subject_for(tiny_tworoom, _info(tiny_tworoom), task)
    np.testing.assert_array_equal(subject.val_episodes, split_episodes(tiny_tworoom.num_episodes, 0).val)
    with pytest.raises(InputError) as err:
        subject_for(tiny_tworoom, _info(tiny_tworoom, **changes), task)
    assert err.value.field == field
