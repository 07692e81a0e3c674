"""The model, the simulator and the stored candidates see the same actions, on every task.

A candidate is projected onto the action box before the model scores it; the projected float32
candidate is a fixed point of decode / clip / encode, so the raw actions the simulator executes
re-encode to it bit for bit, and its latent cost is the latent cost of the executed actions.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dalewm.data.normalization import ActionNormalizer, NormStats
from dalewm.diagnostics.access import LocalModel
from dalewm.envs import TASK_NAMES, make
from dalewm.observations import Observations
from dalewm.planning.actions import task_normalizer
from dalewm.planning.cem import CEMConfig
from dalewm.planning.planner import plan_requests
from dalewm.planning.projection import clipped_fraction, project_blocks, projector
from dalewm.planning.requests import PlanRequest

CFG = CEMConfig(samples=32, iterations=3, elites=4, horizon=2, receding_horizon=2)


def executed(normalizer: ActionNormalizer, blocks: np.ndarray) -> np.ndarray:
    """The raw actions a simulation worker executes for ``blocks``, re-encoded to float32 blocks."""
    return normalizer.to_blocks(normalizer.to_raw(blocks.astype(np.float64))).astype(np.float32)


def uniform_norm(task, seed: int = 0) -> NormStats:
    """Action statistics of a uniform random policy in the task's box (z beyond ~1.7 leaves the box)."""
    actions = np.random.default_rng(seed).uniform(task.action_low, task.action_high, (4000, task.action_dim))
    return NormStats.fit(actions, np.zeros((4000, 1)))


@pytest.fixture(scope="module", params=TASK_NAMES)
def task(request):
    t = make(request.param, resolution=32)
    yield t
    t.close()


def test_projection_is_a_fixed_point_bit_for_bit(task):
    rng = np.random.default_rng(1)
    a = task.action_dim
    # offset, narrow statistics stress float64 cancellation (|z| tiny against |mean| / std)
    norms = [task_normalizer(task, uniform_norm(task)),
             ActionNormalizer(rng.uniform(-0.9, 0.9, a), rng.uniform(1e-3, 2.0, a), task.action_low, task.action_high)]
    z = (rng.standard_normal((64, 3, 5 * a)) * 3).astype(np.float32)
    z[:8] *= np.float32(1e-9)                           # tiny values: cancellation against the mean
    for normalizer in norms:
        assert clipped_fraction(z, normalizer) > 0.05  # the raw draws do leave the box
        p = project_blocks(z, normalizer)
        assert p.dtype == np.float32
        assert clipped_fraction(p, normalizer) == 0.0
        np.testing.assert_array_equal(project_blocks(p, normalizer), p)
        np.testing.assert_array_equal(executed(normalizer, p), p)
        # coordinates inside the box keep their value; the others land on the box
        raw, raw_p = z.astype(np.float64) * np.tile(normalizer.std, 5) + np.tile(normalizer.mean, 5), \
            normalizer.to_raw(p.astype(np.float64)).reshape(p.shape)
        inside = (raw > np.tile(normalizer.low, 5)) & (raw < np.tile(normalizer.high, 5))
        np.testing.assert_allclose(raw_p[inside], raw[inside], rtol=1e-6, atol=1e-12)
        # ... within one float32 step of z' of the box's face (rounded inward: execution clips nothing)
        low, high, std = (np.broadcast_to(np.tile(v, 5), p.shape)[~inside] for v in
                          (normalizer.low, normalizer.high, normalizer.std))
        step = np.spacing(np.abs(p[~inside])).astype(np.float64) * std
        gap = np.minimum(np.abs(raw_p[~inside] - low), np.abs(raw_p[~inside] - high))
        assert np.all(gap <= step)
    # the batched torch projector (one normalizer per request) gives the same bits
    proj = projector(norms)
    batch = torch.from_numpy(np.stack([z, z]))
    out = proj(batch).numpy()
    for r, normalizer in enumerate(norms):
        np.testing.assert_array_equal(out[r], project_blocks(z, normalizer))


def tiny_model(raw_dim: int, seed: int = 0):
    """The tiny LeWM with perturbed weights (so that its costs depend on the actions) for raw_dim actions."""
    from dalewm.model.config import PRESETS
    from dalewm.model.objective import VARIANTS
    from dalewm.model.latent_world_model import LatentWorldModel
    from dalewm.model.world_model import LeWorldModel

    module = LeWorldModel(PRESETS["tiny"], raw_dim, VARIANTS["lewm"], seed=seed)
    gen = torch.Generator().manual_seed(seed + 100)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=gen))
    return LatentWorldModel(module)


def test_the_model_scores_exactly_the_executed_actions(task):
    """For every candidate the CEM scored: latent cost(candidate) == latent cost(executed, re-encoded)."""
    model = tiny_model(task.action_dim)
    normalizer = task_normalizer(task, uniform_norm(task))
    start_state = task.reset(0)
    goal_state = task.reset(1)
    obs = [Observations(task.render_state(s)[None], s[None].copy()) for s in (start_state, goal_state)]
    req = PlanRequest(obs[0], obs[1], seed=3, solver=CFG, snapshot_iters=(0, 1, 2), normalizer=normalizer)
    res = plan_requests(model, [req], requests_per_call=1)[0]
    local = LocalModel(model, requests_per_call=1)
    span = np.concatenate([normalizer.low, normalizer.high])
    on_box = 0.0
    for it, (cands, costs) in res.snapshots.items():
        again = executed(normalizer, cands)
        np.testing.assert_array_equal(again, cands)             # the simulator runs what was stored
        rescored = local.latent_costs(obs[0], obs[1], again[None]).result()[0]
        np.testing.assert_array_equal(rescored, costs)          # and the model scored exactly that
        raw = normalizer.to_raw(cands.astype(np.float64))
        on_box = max(on_box, float((np.abs(raw[..., None] - span) < 1e-6).any(-1).mean()))
    assert on_box > 0, "some candidates must have been projected for this test to mean anything"
    np.testing.assert_array_equal(res.elites, res.snapshots[2][0][np.argsort(res.snapshots[2][1], kind="stable")[:4]])
    # the plan is inside the box as it stands: decoding it needs no clipping
    np.testing.assert_array_equal(executed(normalizer, res.plan[None])[0], res.plan)
    unclipped = res.plan.astype(np.float64).reshape(-1, task.action_dim) * normalizer.std + normalizer.mean
    assert np.all(unclipped >= normalizer.low) and np.all(unclipped <= normalizer.high)


def test_a_request_needs_its_action_decoder():
    obs = Observations(np.zeros((1, 8, 8, 3), np.uint8), np.zeros((1, 2)))
    with pytest.raises(TypeError):
        PlanRequest(obs, obs, seed=0, solver=CFG)                  # the decoder is a required keyword
    with pytest.raises(ValueError, match="ActionNormalizer"):
        PlanRequest(obs, obs, seed=0, solver=CFG, normalizer=None)
    with pytest.raises(ValueError, match="different block sizes"):
        projector([ActionNormalizer(np.zeros(2), np.ones(2), -np.ones(2), np.ones(2)),
                   ActionNormalizer(np.zeros(5), np.ones(5), -np.ones(5), np.ones(5))])
