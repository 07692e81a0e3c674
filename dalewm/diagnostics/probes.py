"""Information probes (paper section 3.1 and appendix A): affine ridge probes on frozen latents.

Five probes, each an affine ridge regression (``dalewm.diagnostics.ridge``: l2 1e-4 on the
coefficients, intercept unpenalised) scored by R^2 (mean over outputs) on a fixed held-out split:
  state           z_t            -> s_t  (task state as ``dalewm.diagnostics.probe_targets`` names it:
                                          angles as cos, sin; also scored per output and per group)
  inverse_action  [z_t, z_t+5]   -> a_t  (z-scored 5-action block)
  goal_action     [z_t, z_g]     -> a_t  (goal = frame t + 15, the clip-final frame)
  reward          [z_t, a_t]     -> r_t  (legacy reward proxy, goal = frame t + 15)
  value           z_t            -> V_t  (legacy value proxy over the clip frames t, t+5, t+10, t+15)
Samples are held-out transitions (``dalewm.diagnostics.transitions``). The probe split is by
*episode*: a seeded 20% of the contributing held-out episodes (at least one, at least one left to fit)
are the probe's test set. Neighbouring transitions of one episode are near-duplicates, so splitting
transitions at random would score memorisation; an episode split cannot leak.

Beside the model, the same five probes are fitted on a perfect single-frame encoder's latent (the
state outputs one frame determines: ``StateTargets.single_frame_features``) on the same split: the
ceiling each probe can reach from one frame (``probe_ceiling_r2_*``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dalewm.diagnostics.probe_targets import StateTargets
from dalewm.diagnostics.ridge import RIDGE_L2, fit_ridge, r2_per_output
from dalewm.diagnostics.transitions import Transitions
from dalewm.errors import InputError
from dalewm.results import StageResult

PROBES = ("state", "inverse_action", "goal_action", "reward", "value")
METRIC = {name: f"probe_r2_{name}" for name in PROBES}
CEILING_METRIC = {name: f"probe_ceiling_r2_{name}" for name in PROBES}
TEST_FRACTION = 0.2


@dataclass(frozen=True)
class ProbeScores:
    r2: dict[str, float]                 # probe name -> R^2 (mean over outputs) on the test split
    r2_per_output: dict[str, np.ndarray]  # probe name -> (K,) R^2 of each output
    train_count: int
    test_count: int
    test_episodes: np.ndarray


def probe_split(episodes: np.ndarray, seed: int, test_fraction: float = TEST_FRACTION) -> np.ndarray:
    """The test episodes: a seeded ``test_fraction`` of the distinct ``episodes`` (sorted)."""
    distinct = np.unique(np.asarray(episodes, dtype=np.int64))
    if len(distinct) < 2:
        raise InputError("probes", "held-out episodes",
                         f"the probe split needs at least 2 held-out episodes with transitions, got {len(distinct)}")
    if not 0.0 < test_fraction < 1.0:
        raise ValueError(f"test_fraction must be in (0, 1), got {test_fraction}")
    n_test = min(len(distinct) - 1, max(1, int(round(test_fraction * len(distinct)))))
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x960BE]))
    return np.sort(rng.choice(distinct, size=n_test, replace=False))


def probe_inputs(tr: Transitions, z: np.ndarray, z_next: np.ndarray, z_goal: np.ndarray,
                 targets: StateTargets) -> dict:
    """Probe name -> (inputs (M, F), targets (M, K))."""
    if tr.reward is None or tr.value is None:
        raise ValueError("probe transitions need a goal frame (build them with goal_offset)")
    return {
        "state": (z, targets(tr.task_state)),
        "inverse_action": (np.concatenate([z, z_next], 1), tr.block),
        "goal_action": (np.concatenate([z, z_goal], 1), tr.block),
        "reward": (np.concatenate([z, tr.block], 1), tr.reward[:, None]),
        "value": (z, tr.value[:, None]),
    }


def run_probes(tr: Transitions, z: np.ndarray, z_next: np.ndarray, z_goal: np.ndarray, *, seed: int,
               targets: StateTargets, test_fraction: float = TEST_FRACTION, l2: float = RIDGE_L2) -> ProbeScores:
    """Fit the five probes on the training episodes and score them on the test episodes."""
    test_eps = probe_split(tr.episode, seed, test_fraction)
    test = np.isin(tr.episode, test_eps)
    r2, per_output = {}, {}
    for name, (x, y) in probe_inputs(tr, z, z_next, z_goal, targets).items():
        model = fit_ridge(x[~test], y[~test], l2)
        per_output[name] = r2_per_output(y[test], model.predict(x[test]))
        r2[name] = float(per_output[name].mean())
    return ProbeScores(r2, per_output, int((~test).sum()), int(test.sum()), test_eps)


def perfect_encoder_scores(tr: Transitions, next_task_state: np.ndarray, goal_task_state: np.ndarray, *,
                           seed: int, targets: StateTargets, test_fraction: float = TEST_FRACTION,
                           l2: float = RIDGE_L2) -> ProbeScores:
    """The five probes fitted on a perfect single-frame encoder (frames t, t + 5 and the goal frame encoded as
    the state outputs one frame determines), on the model's split: each probe's ceiling from one frame."""
    feats = targets.single_frame_features
    return run_probes(tr, feats(tr.task_state), feats(next_task_state), feats(goal_task_state), seed=seed,
                      targets=targets, test_fraction=test_fraction, l2=l2)


def group_r2(per_output: np.ndarray, targets: StateTargets) -> dict[str, float]:
    """The state probe's R^2 averaged over each group of outputs (agent, block, ...)."""
    return {g: float(np.asarray(per_output)[targets.group_mask(g)].mean()) for g in targets.group_names()}


def probes_result(scores: ProbeScores, tr: Transitions, targets: StateTargets,
                  ceiling: ProbeScores | None = None) -> StageResult:
    """StageResult ``probes``: R^2 per probe, per output and per state group, and the ceiling's beside them."""
    out = StageResult("probes")
    out.add_array("r2", ("probe",), np.asarray([scores.r2[name] for name in PROBES]))
    for name in PROBES:
        out.add_array(f"r2_per_output_{name}", (f"{name}_output",), scores.r2_per_output[name])
        out.add_metric(METRIC[name], scores.r2[name], scores.test_count)
    for group, value in group_r2(scores.r2_per_output["state"], targets).items():
        out.add_metric(f"{METRIC['state']}_{group}", value, scores.test_count)
    if ceiling is not None:
        out.add_array("ceiling_r2", ("probe",), np.asarray([ceiling.r2[name] for name in PROBES]))
        out.add_array("ceiling_r2_per_output_state", ("state_output",), ceiling.r2_per_output["state"])
        for name in PROBES:
            out.add_metric(CEILING_METRIC[name], ceiling.r2[name], ceiling.test_count)
        for group, value in group_r2(ceiling.r2_per_output["state"], targets).items():
            out.add_metric(f"{CEILING_METRIC['state']}_{group}", value, ceiling.test_count)
    out.add_array("test_episodes", ("test_episode",), scores.test_episodes)
    out.attrs.update(probes=list(PROBES), train_count=scores.train_count, test_count=scores.test_count,
                     transitions=len(tr), episodes=int(len(np.unique(tr.episode))),
                     r2_definition="mean over outputs of 1 - SSE/SST (test-set mean), sklearn uniform_average",
                     split="by episode", state_outputs=list(targets.names), state_groups=list(targets.groups),
                     single_frame=[bool(v) for v in targets.single_frame],
                     ceiling="perfect single-frame encoder (the state outputs one frame determines)")
    return out
