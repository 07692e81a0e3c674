"""Goal-head start vs cold start with one DA-LeWM checkpoint, in one process: online success on the same
evaluation episodes, and CEM iterations to reach the cold start's final cost on the episodes' first plans.

    python tools/goal_start.py --checkpoint C --dataset D [--episodes 20] [--eval-seed 0]

Episodes and plan seeds are those of ``orchestrator evaluate`` (``dalewm.planning.mpc``); on a CPU a
learned model plans one request per model call, so these plans are the ones the model server makes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    from dalewm.data.dataset import open_dataset, split_episodes
    from dalewm.envs import make
    from dalewm.model.checkpoint import load_checkpoint
    from dalewm.observations import Observations
    from dalewm.planning.actions import task_normalizer
    from dalewm.planning.cem import CEMConfig
    from dalewm.planning.mpc import evaluation_episodes, plan_seed, run_episodes
    from dalewm.planning.planner import LocalPlanner, plan_requests
    from dalewm.planning.references import make_controller, run_controller_episodes
    from dalewm.planning.requests import PlanRequest

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--eval-seed", type=int, default=0)
    ap.add_argument("--split-seed", type=int, default=0)
    args = ap.parse_args()

    ckpt = load_checkpoint(args.checkpoint)
    ds = open_dataset(args.dataset)
    model = ckpt.world_model("cpu")
    task = make(ds.task, resolution=ds.resolution)
    normalizer = task_normalizer(task, ckpt.norm)
    specs = evaluation_episodes(ds, split_episodes(ds.num_episodes, seed=args.split_seed), args.eval_seed,
                                args.episodes)
    cold, goal = CEMConfig(), CEMConfig(goal_start=True)
    out = {"checkpoint": {"variant": ckpt.variant, "preset": ckpt.preset, "epoch": ckpt.epoch,
                          "steps": ckpt.global_step, "loss_goal": ckpt.losses.get("loss_goal")},
           "episodes": len(specs), "eval_seed": args.eval_seed}

    # first plans: the same (start, goal, seed) for both arms, every round's population kept
    rounds = tuple(range(cold.iterations))
    reqs = []
    for e in specs:
        task.set_state(e.start_state)
        start = Observations(task.render()[None], np.asarray(e.start_state)[None])
        target = Observations(task.render_state(e.goal_state)[None], np.asarray(e.goal_state)[None])
        reqs.append(PlanRequest(start, target, seed=plan_seed(e.eval_seed, e.episode, 0), solver=cold,
                                normalizer=normalizer, snapshot_iters=rounds))
    best = {}
    for name, cfg in (("cold", cold), ("goal", goal)):
        t0 = time.process_time()
        res = plan_requests(model, [PlanRequest(r.start, r.goal, r.seed, cfg, r.snapshot_iters, normalizer=normalizer)
                                    for r in reqs])
        out[f"first_plans_cpu_s_{name}"] = time.process_time() - t0
        best[name] = np.minimum.accumulate(np.array([[r.snapshots[k][1].min() for k in rounds] for r in res]), axis=1)
        if name == "goal":  # where the head's own candidate ranks in round 0 (0 = cheapest)
            ranks = [int((r.snapshots[0][1] < r.snapshots[0][1][-1]).sum()) for r in res]
            out["goal_candidate_round0_rank_median"] = float(np.median(ranks))
            out["goal_candidate_round0_is_elite"] = int(sum(k < cfg.elites for k in ranks))
    final = best["cold"][:, -1]
    reach = [int(np.argmax(row <= f)) + 1 if (row <= f).any() else None for row, f in zip(best["goal"], final)]
    cold_reach = [int(np.argmax(row <= f)) + 1 for row, f in zip(best["cold"], final)]
    done = [k for k in reach if k is not None]
    out.update({"iterations_to_cold_final_goal_median": float(np.median(done)) if done else None,
                "iterations_to_cold_final_goal_mean": float(np.mean(done)) if done else None,
                "goal_reaches_cold_final": f"{len(done)}/{len(reach)}",
                "iterations_to_cold_final_cold_median": float(np.median(cold_reach)),
                "round0_best_cost_median": {k: float(np.median(v[:, 0])) for k, v in best.items()},
                "final_best_cost_median": {k: float(np.median(v[:, -1])) for k, v in best.items()},
                "goal_final_below_cold_final": int((best["goal"][:, -1] < final).sum())})

    for name, cfg in (("cold", cold), ("goal", goal)):
        t0 = time.process_time()
        results = run_episodes(task, specs, normalizer, cfg, LocalPlanner(model))
        out[f"online_success_{name}"] = f"{sum(r.success for r in results)}/{len(results)}"
        out[f"online_cpu_s_{name}"] = time.process_time() - t0
        out[f"solved_{name}"] = [r.episode for r in results if r.success]
    greedy = run_controller_episodes(task, specs, make_controller("greedy"))
    out["online_success_greedy"] = f"{sum(r.success for r in greedy)}/{len(greedy)}"
    task.close()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
