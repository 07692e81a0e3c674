"""``orchestrator collect``: a dataset of SPEC section 4 from an expert or random policy."""

from __future__ import annotations

import sys
import time

from dalewm.errors import InputError


def register(sub) -> None:
    p = sub.add_parser("collect", help="collect a dataset into a Zarr group")
    p.add_argument("--task", required=True)
    p.add_argument("--episodes", type=int, required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--policy", default="expert", help="expert | random")
    p.add_argument("--resolution", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--max-steps", type=int, default=None, help="episode step limit (default: the policy's)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing non-empty --out")
    p.set_defaults(run=run)


def validate(args):
    from dalewm.data.collect import CollectConfig
    from dalewm.data.experts import make_policy
    from dalewm.envs import TASK_NAMES

    if args.task not in TASK_NAMES:
        raise InputError("--task", args.task, f"unknown task; known: {', '.join(TASK_NAMES)}")
    for name in ("episodes", "workers"):
        if getattr(args, name) < 1:
            raise InputError(f"--{name}", str(getattr(args, name)), "must be at least 1")
    if args.resolution < 8:
        raise InputError("--resolution", str(args.resolution), "must be at least 8")
    if args.max_steps is not None and args.max_steps < 1:
        raise InputError("--max-steps", str(args.max_steps), "must be at least 1")
    try:
        make_policy(args.task, args.policy, args.seed)
    except ValueError as exc:
        raise InputError("--policy", args.policy, str(exc)) from exc
    return CollectConfig(task=args.task, policy=args.policy, episodes=args.episodes,
                         resolution=args.resolution, seed=args.seed, max_steps=args.max_steps)


def run(args) -> int:
    from tqdm import tqdm

    from dalewm.data.dataset import DatasetWriter, dataset_summary, open_dataset
    from workers.collector import collect_dataset
    from workers.runtime import init_ray

    cfg = validate(args)
    DatasetWriter(args.out, overwrite=args.overwrite).abort()  # refuse a bad --out before starting Ray
    init_ray(num_cpus=args.workers)
    t0 = time.perf_counter()
    with tqdm(total=cfg.episodes, desc=f"collect {cfg.task}", unit="ep", file=sys.stderr) as bar:
        out = collect_dataset(cfg, args.out, workers=args.workers, overwrite=args.overwrite,
                              progress=lambda done: bar.update(done - bar.n))
    ds = open_dataset(out)
    dt = time.perf_counter() - t0
    print(f"{dataset_summary(ds)}; wrote {out} in {dt:.1f}s "
          f"({int(ds.attrs['num_steps']) / dt:.0f} steps/s)")
    return 0
