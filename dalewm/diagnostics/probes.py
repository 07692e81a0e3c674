"""Information probes (paper section 3.1 and appendix A): affine ridge probes on frozen latents.

Five probes, each an affine ridge regression (``dalewm.diagnostics.ridge``: l2 1e-4 on the
coefficients, intercept unpenalised) scored by R^2 (mean over outputs) on a fixed held-out split:
  state           z_t            -> s_t  (task state, raw units)
  inverse_action  [z_t, z_t+5]   -> a_t  (z-scored 5-action block)
  goal_action     [z_t, z_g]     -> a_t  (goal = frame t + 15, the clip-final frame)
  reward          [z_t, a_t]     -> r_t  (legacy reward proxy, goal = frame t + 15)
  value           z_t            -> V_t  (legacy value proxy over the clip frames t, t+5, t+10, t+15)
Samples are held-out transitions (``dalewm.diagnostics.transitions``). The probe split is by
*episode*: a seeded 20% of the contributing held-out episodes (at least one, at least one left to fit)
are the probe's test set. Neighbouring transitions of one episode are near-duplicates, so splitting
transitions at random would score memorisation; an episode split cannot leak.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dalewm.diagnostics.ridge import RIDGE_L2, fit_ridge, r2_per_output
from dalewm.diagnostics.transitions import Transitions
from dalewm.errors import InputError
from dalewm.results import StageResult

PROBES = ("state", "inverse_action", "goal_action", "reward", "value")
METRIC = {name: f"probe_r2_{name}" for name in PROBES}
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


def probe_inputs(tr: Transitions, z: np.ndarray, z_next: np.ndarray, z_goal: np.ndarray) -> dict:
    """Probe name -> (inputs (M, F), targets (M, K))."""
    if tr.reward is None or tr.value is None:
        raise ValueError("probe transitions need a goal frame (build them with goal_offset)")
    return {
        "state": (z, tr.task_state),
        "inverse_action": (np.concatenate([z, z_next], 1), tr.block),
        "goal_action": (np.concatenate([z, z_goal], 1), tr.block),
        "reward": (np.concatenate([z, tr.block], 1), tr.reward[:, None]),
        "value": (z, tr.value[:, None]),
    }


def run_probes(tr: Transitions, z: np.ndarray, z_next: np.ndarray, z_goal: np.ndarray, *, seed: int,
               test_fraction: float = TEST_FRACTION, l2: float = RIDGE_L2) -> ProbeScores:
    """Fit the five probes on the training episodes and score them on the test episodes."""
    test_eps = probe_split(tr.episode, seed, test_fraction)
    test = np.isin(tr.episode, test_eps)
    r2, per_output = {}, {}
    for name, (x, y) in probe_inputs(tr, z, z_next, z_goal).items():
        model = fit_ridge(x[~test], y[~test], l2)
        per_output[name] = r2_per_output(y[test], model.predict(x[test]))
        r2[name] = float(per_output[name].mean())
    return ProbeScores(r2, per_output, int((~test).sum()), int(test.sum()), test_eps)


def probes_result(scores: ProbeScores, tr: Transitions) -> StageResult:
    out = StageResult("probes")
    out.add_array("r2", ("probe",), np.asarray([scores.r2[name] for name in PROBES]))
    for name in PROBES:
        out.add_array(f"r2_per_output_{name}", (f"{name}_output",), scores.r2_per_output[name])
        out.add_metric(METRIC[name], scores.r2[name], scores.test_count)
    out.add_array("test_episodes", ("test_episode",), scores.test_episodes)
    out.attrs.update(probes=list(PROBES), train_count=scores.train_count, test_count=scores.test_count,
                     transitions=len(tr), episodes=int(len(np.unique(tr.episode))),
                     r2_definition="mean over outputs of 1 - SSE/SST (test-set mean), sklearn uniform_average",
                     split="by episode")
    return out
