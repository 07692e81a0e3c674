"""Validation on real tasks: the oracle is perfectly aligned, a model with random latents is not.

The oracle's rollout is the simulator and its latent cost the square of the real cost it plans on
(PushT: the pose cost, measured as ``real_cost=pose``; elsewhere the paper's): against that real cost
every defined Plan-Real and CEM-stage Spearman must be +1 and the margin check must give kappa = 1,
eta = 0, p = 1. A model whose latents are noise must average Plan-Real ~ 0.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from dalewm.data.dataset import split_episodes
from dalewm.diagnostics.config import DiagnosticsConfig
from dalewm.diagnostics.runner import Subject, run_local, run_local_spec
from dalewm.envs import make
from dalewm.planning.solver_configs import CEMConfig

SMALL = DiagnosticsConfig(plan_real_pairs=6, candidates=32, cem_pairs=4,
                          solver=CEMConfig(samples=48, iterations=6, elites=8),
                          stage_candidates=16)
ORACLE_REAL_COST = {"tworoom": "paper", "pusht": "pose"}   # the real cost each oracle plans on


def oracle_spec(ds) -> dict:
    return {"kind": "oracle", "task": ds.task, "dataset": str(ds.path)}


@pytest.mark.parametrize("fixture", ["tiny_tworoom", "tiny_pusht"])
def test_oracle_is_perfectly_aligned(fixture, request):
    ds = request.getfixturevalue(fixture)
    res = run_local_spec(["plan_real", "cem_stage", "margin", "cost_range_ratio"], oracle_spec(ds), ds, SMALL)
    rc = ORACLE_REAL_COST[ds.task]
    suffix = "" if rc == "paper" else f".{rc}"
    costs = ("paper", "pose", "block") if ds.task == "pusht" else ("paper",)
    named = [f"{d}{'' if c == 'paper' else '.' + c}" for d in ("plan_real", "cem_stage") for c in costs]
    assert list(res) == named + ["cost_range_ratio"] + [n.replace("cem_stage", "margin") for n in named[len(costs):]]
    if ds.task == "pusht":
        check_agent_only_ceiling(res)
    else:  # no reference cost: no reference metric
        assert not [m for r in res.values() for m in r.metrics if m.endswith("_only")]
    for name, result in res.items():
        assert result.stage == name
        assert result.attrs.get("real_cost") == (None if name == "cost_range_ratio" else name.partition(".")[2] or "paper")

    plan_real = res["plan_real" + suffix]
    rho = plan_real.arrays["spearman"][1]
    defined = np.isfinite(rho)
    assert defined.sum() >= 5
    np.testing.assert_allclose(rho[defined], 1.0, atol=1e-12)
    assert plan_real.metrics["plan_real_spearman"].value == pytest.approx(1.0)
    assert plan_real.metrics["plan_real_spearman"].n == defined.sum()
    # The oracle's latent cost is exactly the squared real cost it plans on, candidate by candidate.
    lat, real = plan_real.arrays["latent_cost"][1], plan_real.arrays["real_cost"][1]
    np.testing.assert_allclose(lat, real ** 2, rtol=1e-9)
    # every real cost ranks the same candidates: one latent cost, one population
    for c in costs:
        other = res["plan_real" + ("" if c == "paper" else "." + c)]
        np.testing.assert_array_equal(other.arrays["latent_cost"][1], lat)
        np.testing.assert_array_equal(other.arrays["pairs"][1], plan_real.arrays["pairs"][1])
    if ds.task == "pusht":  # the paper's 7-D cost is not the one the oracle plans on
        assert not np.allclose(res["plan_real"].arrays["real_cost"][1], real)

    stages = res["cem_stage" + suffix].arrays["spearman"][1]
    assert stages.shape == (4, 3)
    np.testing.assert_allclose(stages[np.isfinite(stages)], 1.0, atol=1e-12)
    for stage in ("random", "mid", "elite"):
        assert res["cem_stage" + suffix].metrics[f"cem_stage_spearman_{stage}"].value == pytest.approx(1.0)

    m = res["margin" + suffix]
    np.testing.assert_allclose(m.arrays["kappa"][1], 1.0, rtol=1e-9)
    np.testing.assert_allclose(m.arrays["eta"][1], 0.0, atol=1e-6 * real.max())
    np.testing.assert_array_equal(m.arrays["p"][1], 1.0)
    assert m.arrays["holds"][1].all()
    assert m.metrics["margin_p"].value == 1.0 and m.metrics["margin_tau_a"].value == pytest.approx(1.0)
    assert res["cost_range_ratio"].metrics["cost_range_ratio"].value > 1.0


def check_agent_only_ceiling(res) -> None:
    """PushT: the pose cost is its agent term plus its block term, so the agent-only cost of every candidate
    is pose minus block; the stored agent-only Spearman is that cost ranked against each real cost."""
    from scipy.stats import spearmanr

    for diagnostic, metric, key in (("plan_real", "plan_real_spearman", "real_cost"),
                                    ("cem_stage", "cem_stage_spearman_mid", "real_cost_mid")):
        pose, block = res[f"{diagnostic}.pose"].arrays[key][1], res[f"{diagnostic}.block"].arrays[key][1]
        agent = pose - block
        assert (agent >= -1e-9).all()
        for cost in ("paper", "pose", "block"):
            stage = res[diagnostic + ("" if cost == "paper" else f".{cost}")]
            real = stage.arrays[key][1]
            array = "agent_only_spearman" + ("" if diagnostic == "plan_real" else "_mid")
            with warnings.catch_warnings():  # a pair whose costs are constant: undefined, NaN in both
                warnings.simplefilter("ignore")
                want = [spearmanr(a, r).statistic for a, r in zip(agent, real)]
            np.testing.assert_allclose(stage.arrays[array][1], want, atol=1e-9)
            m = stage.metrics[metric + "_agent_only"]
            assert m.value == pytest.approx(np.nanmean(want)) and m.per_unit.array == array


class RandomLatentModel:
    """A deliberate fake: latents are noise, unrelated to frames or actions."""

    latent_dim = 8
    device = torch.device("cpu")

    def __init__(self, block_dim: int, seed: int = 0):
        self.block_dim = block_dim
        self.gen = torch.Generator().manual_seed(seed)

    def encode(self, obs):
        return torch.randn(len(obs), self.latent_dim, generator=self.gen)

    def context(self, obs):
        return self.encode(obs)

    def rollout(self, context, actions):
        r, s, h, _ = actions.shape
        return torch.randn(r, s, h, self.latent_dim, generator=self.gen)


def _subject(ds, name):
    split = split_episodes(ds.num_episodes, 0)
    task = make(ds.task, resolution=ds.resolution)
    return task, Subject(ds, split.val, ds.norm_stats(split.train), task.action_low, task.action_high, name)


def test_random_latents_give_plan_real_near_zero(tiny_tworoom):
    task, subject = _subject(tiny_tworoom, "random")
    cfg = DiagnosticsConfig(plan_real_pairs=30, candidates=64)
    res = run_local(["plan_real"], RandomLatentModel(10), task, subject, cfg)["plan_real"]
    rho = res.arrays["spearman"][1]
    assert np.isfinite(rho).all()
    # Under independence a 64-candidate Spearman has std ~ 1/sqrt(63) = 0.126; the mean of 30 ~ 0.023.
    assert abs(res.metrics["plan_real_spearman"].value) < 0.12
    assert 0.06 < res.attrs["summary"]["std"] < 0.25
    assert 5 < res.attrs["summary"]["positive"] < 25


def test_candidates_and_pairs_do_not_depend_on_the_model(tiny_tworoom):
    task, subject = _subject(tiny_tworoom, "random")
    cfg = DiagnosticsConfig(plan_real_pairs=5, candidates=16)
    a = run_local(["plan_real"], RandomLatentModel(10, seed=1), task, subject, cfg)["plan_real"]
    b = run_local(["plan_real"], RandomLatentModel(10, seed=2), task, subject, cfg)["plan_real"]
    oracle = run_local_spec(["plan_real"], oracle_spec(tiny_tworoom), tiny_tworoom, cfg)["plan_real"]
    np.testing.assert_array_equal(a.arrays["pairs"][1], b.arrays["pairs"][1])
    np.testing.assert_array_equal(a.arrays["pairs"][1], oracle.arrays["pairs"][1])
    # Same candidates from the same starts: identical real costs, whatever the model.
    np.testing.assert_array_equal(a.arrays["real_cost"][1], b.arrays["real_cost"][1])
    np.testing.assert_array_equal(a.arrays["real_cost"][1], oracle.arrays["real_cost"][1])
    assert not np.array_equal(a.arrays["latent_cost"][1], b.arrays["latent_cost"][1])


def test_the_noisy_oracle_loses_alignment_with_sigma_and_keeps_its_encoder(tiny_tworoom):
    """sigma = 0 is the oracle; a prediction error lowers every rank diagnostic (the elite stage first, whose
    candidates differ least in reality) and leaves the probes, which read the exact encoder, unchanged."""
    ds = tiny_tworoom
    which = ["plan_real", "cem_stage", "probes"]
    res = {s: run_local_spec(which, {**oracle_spec(ds), "sigma": s}, ds, SMALL) for s in (0.0, 8.0)}
    exact = run_local_spec(which, oracle_spec(ds), ds, SMALL)
    for name in ("plan_real", "cem_stage"):
        np.testing.assert_array_equal(res[0.0][name].arrays["spearman"][1], exact[name].arrays["spearman"][1])
    assert res[0.0]["plan_real"].attrs["model"] == "noisy_oracle(sigma=0)"
    assert res[8.0]["plan_real"].metrics["plan_real_spearman"].value < 0.99
    assert res[8.0]["cem_stage"].metrics["cem_stage_spearman_elite"].value < 0.9
    for m, v in res[0.0]["probes"].metrics.items():
        assert res[8.0]["probes"].metrics[m].value == v.value, m
