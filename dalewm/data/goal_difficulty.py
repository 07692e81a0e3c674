"""Goal difficulty: how far the evaluation episodes' goals lie from their starts.

Why: the paper's protocol puts the goal 25 rows ahead (``GOAL_OFFSET`` steps) in a held-out
demonstration and gives the planner a 50-step budget. Whether that is solvable depends on how much
the demonstrator did in those steps: a fast expert that turns the T by most of a radian in 24 steps
sets goals a planner cannot reach in time. This reports, for the exact episodes ``orchestrator
evaluate`` plans (``select_start_goals`` on the held-out split, purpose ``evaluate``, per evaluation
seed), the distribution of what separates start from goal:

* PushT: block rotation (wrapped |angle difference|, with the fraction beyond the success
  tolerance pi/9), block translation (CoG distance), agent distance (straight line) and agent travel
  (path length along the demonstration, start to goal row);
* TwoRoom: agent distance and agent travel.

``python -m dalewm.data.goal_difficulty --dataset D`` prints it (``--format json`` for a record).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np

from dalewm.data.dataset import Dataset, open_dataset, split_episodes
from dalewm.data.episodes import GOAL_OFFSET, select_start_goals
from dalewm.envs.base import wrap_angle
from dalewm.envs.pusht import SUCCESS_ANGLE


def _agent(states: np.ndarray) -> np.ndarray:
    return states[..., :2]


def _pusht(starts: np.ndarray, goals: np.ndarray, paths: np.ndarray) -> dict[str, np.ndarray]:
    rot = np.abs(wrap_angle(goals[:, 4] - starts[:, 4]))
    return {"block_rotation": rot,
            "block_translation": np.linalg.norm(goals[:, 2:4] - starts[:, 2:4], axis=1),
            "agent_distance": np.linalg.norm(_agent(goals) - _agent(starts), axis=1),
            "agent_travel": paths}


def _tworoom(starts: np.ndarray, goals: np.ndarray, paths: np.ndarray) -> dict[str, np.ndarray]:
    return {"agent_distance": np.linalg.norm(_agent(goals) - _agent(starts), axis=1), "agent_travel": paths}


QUANTITIES = {"pusht": _pusht, "tworoom": _tworoom}
"""Task -> (start states, goal states, agent path lengths) -> named per-episode quantities."""
UNITS = {"block_rotation": "rad", "block_translation": "px", "agent_distance": "px", "agent_travel": "px"}


def episode_quantities(ds: Dataset, eval_seeds: Sequence[int], episodes: int, split_seed: int = 0,
                       offset: int = GOAL_OFFSET) -> dict[str, np.ndarray]:
    """Per evaluation episode (seeds in order, then episodes), each quantity of the dataset's task."""
    if ds.task not in QUANTITIES:
        raise ValueError(f"goal difficulty is defined for {', '.join(QUANTITIES)}, not {ds.task}")
    split = split_episodes(ds.num_episodes, seed=split_seed)
    pairs = [p for seed in eval_seeds for p in select_start_goals(ds, split.val, episodes, int(seed), "evaluate",
                                                                   offset)]
    starts = np.stack([ds.state[ds.row(p.episode, p.start)] for p in pairs])
    goals = np.stack([ds.state[ds.row(p.episode, p.goal)] for p in pairs])
    paths = np.array([np.linalg.norm(np.diff(_agent(ds.state[ds.row(p.episode, p.start):ds.row(p.episode, p.goal) + 1]),
                                             axis=0), axis=1).sum() for p in pairs])
    return QUANTITIES[ds.task](starts, goals, paths)


def summarize(values: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Median and quartiles of every quantity; for block rotation also the fraction beyond pi/9."""
    out = {}
    for name, v in values.items():
        q1, med, q3 = np.percentile(v, [25, 50, 75])
        row = {"median": float(med), "q1": float(q1), "q3": float(q3), "max": float(v.max()), "n": int(v.size)}
        if name == "block_rotation":
            row["beyond_pi_9"] = float(np.mean(v > SUCCESS_ANGLE))
        out[name] = row
    return out


def goal_difficulty(ds: Dataset, eval_seeds: Sequence[int] = (0, 1, 2), episodes: int = 20, split_seed: int = 0,
                    offset: int = GOAL_OFFSET) -> dict[str, dict[str, float]]:
    """The summary of ``episode_quantities`` (see the module docstring)."""
    return summarize(episode_quantities(ds, eval_seeds, episodes, split_seed, offset))


def format_table(summary: dict[str, dict[str, float]]) -> str:
    lines = [f"{'quantity':<18} {'unit':<4} {'median':>8} {'q1':>8} {'q3':>8} {'max':>8}  beyond pi/9"]
    for name, r in summary.items():
        extra = f"  {r['beyond_pi_9']:.0%} of {r['n']}" if "beyond_pi_9" in r else ""
        lines.append(f"{name:<18} {UNITS[name]:<4} {r['median']:>8.2f} {r['q1']:>8.2f} {r['q3']:>8.2f} "
                     f"{r['max']:>8.2f}{extra}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dalewm.data.goal_difficulty", description=__doc__.split("\n")[0])
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes per seed (default 20)")
    parser.add_argument("--eval-seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--split-seed", type=int, default=0)
    parser.add_argument("--format", choices=["table", "json"], default="table")
    a = parser.parse_args(argv)
    try:
        ds = open_dataset(a.dataset)
        summary = goal_difficulty(ds, a.eval_seeds, a.episodes, a.split_seed)
    except (ValueError, OSError) as exc:  # InputError is a ValueError
        sys.stderr.write(f"goal_difficulty: error: --dataset: {a.dataset}: {exc}\n")
        return 2
    if a.format == "json":
        print(json.dumps({"dataset": str(ds.path), "task": ds.task, "episodes_per_seed": a.episodes,
                          "eval_seeds": a.eval_seeds, "goal_offset": GOAL_OFFSET, "quantities": summary}))
    else:
        print(f"goal difficulty of {ds.task} evaluation episodes ({a.episodes} per seed, seeds "
              f"{' '.join(map(str, a.eval_seeds))}; goal {GOAL_OFFSET} steps after the start)")
        print(format_table(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
