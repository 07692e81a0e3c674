"""Whether a sweep keeps its trainings fed: a training's rate beside another training, and beside a model's
evaluation, on 2 cores, as a share of one training's rate alone, all run by the orchestrator in one Ray
session.

Three sweeps share one store (and so one dataset and the lone training): ``feeding-lone`` trains one seed
alone; ``feeding-pair`` trains two further seeds at once (``train_cpus: 1`` each, nothing else running);
``feeding-eval`` evaluates the lone seed's checkpoint (CEM 300 x 30, ``sim_workers: 1``) while a fourth
seed trains beside it, as in a sweep whose first checkpoints are evaluated while later seeds train.
Each training's second epoch is read from its stored record: clips per wall second, and CPU seconds per
wall second (``cpu share``: about 1.0 when a one-thread training has its core, well under when it waits
for it). A share of the lone rate under 1 with a cpu share near 1 is contention (two trainings slowing
each other through caches and memory); with a cpu share well under 1 it is starvation.

Run: ``.venv/bin/python bench/bench_sweep_feeding.py``; it writes ``bench/results/bench_sweep_feeding.json``.

    .venv/bin/python bench/bench_sweep_feeding.py                  # small preset, 2 x 40 steps
    .venv/bin/python bench/bench_sweep_feeding.py --steps 10 --preset tiny --json out.json
"""

from __future__ import annotations

import argparse
import io
import json
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from dalewm.model.config import PRESETS  # noqa: E402
from orchestrator.commands.sweep import execute  # noqa: E402
from orchestrator.job_graph import expand  # noqa: E402
from orchestrator.store import ResultStore  # noqa: E402
from orchestrator.sweep import parse_sweep  # noqa: E402
from results_file import add_results_argument, write_results  # noqa: E402
from workers.runtime import init_ray, shutdown_ray  # noqa: E402


def sweep_file(name: str, seeds: list[int], args, evaluate: bool = False) -> dict:
    return {"name": name, "task": args.task, "preset": args.preset,
            "dataset": {"episodes": args.episodes, "seed": 0}, "variants": {"lewm": {}},
            "train": {"seeds": seeds, "epochs": 2, "checkpoints": "last",
                      "max_steps_per_epoch": args.steps, "max_val_steps": 0},
            "evaluate": {"episodes": args.eval_episodes, "seeds": [0], "references": []} if evaluate else None,
            "diagnostics": {"run": []},
            "resources": {"sim_workers": 1, "collect_workers": 2, "train_cpus": 1}}


def trainings(store: ResultStore, graph, ran: set[str]) -> list[dict]:
    """Each training job this run trained (not reused): its last epoch's clips per wall second and CPU
    seconds per wall second."""
    rows = []
    for job in graph.jobs:
        if job.kind != "train" or job.id not in ran:
            continue
        stage = store.stage(job.id, "train")
        attrs = stage.attrs
        rate, cpu = float(attrs["epoch_clips_per_second"][-1]), float(attrs["epoch_cpu_seconds"][-1])
        wall = int(stage.arrays["steps"][1][-1]) * PRESETS[attrs["preset"]].batch_size / rate
        rows.append({"job": job.id, "seed": attrs["seed"], "clips_per_second": rate, "cpu_share": cpu / wall,
                     "numerics": attrs.get("numerics")})
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="tworoom")
    ap.add_argument("--preset", default="small")
    ap.add_argument("--steps", type=int, default=40, help="training steps per epoch (2 epochs; the second is read)")
    ap.add_argument("--episodes", type=int, default=60, help="dataset episodes")
    ap.add_argument("--eval-episodes", type=int, default=4,
                    help="episodes of the evaluation beside a training (enough to outlast it)")
    ap.add_argument("--store", default=None, help="store directory (default: a fresh temporary one)")
    ap.add_argument("--json", default=None, help="write the figures to this file too")
    add_results_argument(ap)
    args = ap.parse_args()

    store_dir = Path(args.store) if args.store else Path(tempfile.mkdtemp(prefix="bench_feeding_")) / "store"
    ray = init_ray(num_cpus=2)
    results = {}
    try:
        store = ResultStore(store_dir, writable=True)
        store.create()
        for name, seeds, evaluate in (("feeding-lone", [100], False), ("feeding-pair", [101, 102], False),
                                      ("feeding-eval", [100, 103], True)):
            definition = sweep_file(name, seeds, args, evaluate)
            graph = expand(parse_sweep(definition, name))
            before = set(store.records())
            run = execute(graph, store, ray, definition, name, stream=io.StringIO())
            if run.exit_code != 0:
                print(f"{name}: exit {run.exit_code} {run.counts()}", file=sys.stderr)
                return 1
            results[name] = trainings(store, graph, set(store.records()) - before)
    finally:
        shutdown_ray()

    (lone,) = results["feeding-lone"]
    pair, (beside_eval,) = results["feeding-pair"], results["feeding-eval"]
    print(f"{args.preset} preset, {args.task}, 2 epochs x {args.steps} steps, one thread per training, "
          f"2 CPUs; matmul path {lone['numerics']}; second epoch:")
    share = lambda r: f"  cpu share {r['cpu_share']:.2f}"  # noqa: E731
    print(f"  alone            seed {lone['seed']}: {lone['clips_per_second']:7.1f} clips/s{share(lone)}")
    for r in pair:
        r["of_lone"] = r["clips_per_second"] / lone["clips_per_second"]
        print(f"  beside another   seed {r['seed']}: {r['clips_per_second']:7.1f} clips/s{share(r)}  "
              f"{r['of_lone']:.0%} of alone (target >= 80%)")
    r = beside_eval
    r["of_lone"] = r["clips_per_second"] / lone["clips_per_second"]
    print(f"  beside an eval   seed {r['seed']}: {r['clips_per_second']:7.1f} clips/s{share(r)}  "
          f"{r['of_lone']:.0%} of alone")
    if args.json:
        Path(args.json).write_text(json.dumps({"preset": args.preset, "task": args.task, "steps": args.steps,
                                               "lone": lone, "pair": pair, "beside_eval": beside_eval}, indent=1))
    write_results("bench_sweep_feeding", figures(lone, pair, beside_eval), path=args.results)
    return 0


def figures(lone: dict, pair: list[dict], beside_eval: dict) -> dict[str, float]:
    """Each training's clips/s and cpu share (the pair's in the order printed) and, beside other work, its
    share of the lone rate."""
    out = {"lone_clips_per_s": lone["clips_per_second"], "lone_cpu_share": lone["cpu_share"]}
    for i, r in enumerate(pair, 1):
        out |= {f"pair_clips_per_s_{i}": r["clips_per_second"], f"pair_cpu_share_{i}": r["cpu_share"],
                f"pair_of_lone_{i}": r["of_lone"]}
    return out | {"beside_eval_clips_per_s": beside_eval["clips_per_second"],
                  "beside_eval_cpu_share": beside_eval["cpu_share"], "beside_eval_of_lone": beside_eval["of_lone"]}


if __name__ == "__main__":
    raise SystemExit(main())
