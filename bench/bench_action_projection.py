"""How many candidate coordinates the model would score beyond the action box, before and after projection.

Collects a small expert dataset per task (its training split gives the model's action statistics),
then measures, in z-scored action-block space, the fraction of candidate coordinates whose raw action
lies outside the task's action box (so the simulator clips it), and the largest |z| the model sees:

* ``random``: the N(0, I) population of plan_real and of CEM iteration 0 (30 pairs x 64 x 5 blocks);
* ``cem it 0 / mid / elite``: the populations of the oracle's CEM (300 x 30, top 30) on held-out pairs.

``before`` is the unprojected CEM of earlier versions (candidates scored as drawn), ``after`` the
projected one (``dalewm.planning.projection``), where the fraction is 0 by construction; the
baseline of the ratio column is ``before``.

Run: ``python bench/bench_action_projection.py`` (``--tasks tworoom pusht --episodes 100 --pairs 5``).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import dalewm  # noqa: E402,F401  - chooses the matmul path (dalewm/numerics.py) before torch loads
import torch  # noqa: E402

from dalewm.data.collect import CollectConfig, chunk_indices, collect_range, write_dataset  # noqa: E402
from dalewm.data.dataset import open_dataset, split_episodes  # noqa: E402
from dalewm.diagnostics.candidates import random_candidates  # noqa: E402
from dalewm.diagnostics.pairs import load_pairs  # noqa: E402
from dalewm.planning.cem import CEMConfig, cem  # noqa: E402
from dalewm.planning.model_cost import goal_cost  # noqa: E402
from dalewm.planning.oracle import OracleWorldModel  # noqa: E402
from dalewm.planning.projection import clipped_fraction, project_blocks, projector  # noqa: E402


def dataset(task: str, episodes: int, root: Path):
    cfg = CollectConfig(task=task, policy="expert", episodes=episodes, resolution=32, seed=0)
    out = root / task
    write_dataset(cfg, out, ((idx, collect_range(cfg, idx)) for idx in chunk_indices(episodes, episodes)))
    return open_dataset(out)


def line(name: str, before: np.ndarray, after: np.ndarray, normalizer) -> str:
    b, a = clipped_fraction(before, normalizer), clipped_fraction(after, normalizer)
    return (f"  {name:<14} clipped {100 * b:6.2f}% -> {100 * a:5.2f}%   max |z| {np.abs(before).max():5.2f} -> "
            f"{np.abs(after).max():5.2f}")


def measure(task: str, episodes: int, pairs: int, root: Path) -> None:
    ds = dataset(task, episodes, root)
    split = split_episodes(ds.num_episodes, seed=0)
    oracle = OracleWorldModel.for_dataset(ds)
    normalizer = oracle.normalizer
    z_box = [(normalizer.low - normalizer.mean) / normalizer.std, (normalizer.high - normalizer.mean) / normalizer.std]
    print(f"{task}: {ds.num_episodes} expert episodes; raw action mean {np.round(normalizer.mean, 3)}, "
          f"std {np.round(normalizer.std, 3)}: the box is z in [{np.round(z_box[0], 2)}, {np.round(z_box[1], 2)}]")
    rand = random_candidates(0, 30, 64, 5, normalizer.block_dim)
    print(line("random", rand, project_blocks(rand, normalizer), normalizer))

    held = load_pairs(ds, split.val, pairs, 0, "cem_stage")
    cfg = CEMConfig()
    with torch.inference_mode():
        ctx, goal = oracle.context(held.start), oracle.encode(held.goal)
        runs = {}
        for label, project in (("before", None), ("after", projector([normalizer] * len(held)))):
            out = cem(goal_cost(oracle, ctx, goal), list(range(len(held))), oracle.block_dim, cfg,
                      snapshot_iters=(0, cfg.iterations // 2), project=project)
            runs[label] = {"cem it 0": out.snapshots[0][0].numpy(),
                           f"cem it {cfg.iterations // 2}": out.snapshots[cfg.iterations // 2][0].numpy(),
                           "cem elite": out.elites.numpy()}
    for stage in runs["before"]:
        print(line(stage, runs["before"][stage], runs["after"][stage], normalizer))
    oracle.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["tworoom", "pusht"])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--pairs", type=int, default=5, help="held-out pairs planned by the oracle's CEM")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for task in args.tasks:
            measure(task, args.episodes, args.pairs, Path(tmp))


if __name__ == "__main__":
    main()
