"""``orchestrator collect``: a dataset of SPEC section 4 from an expert or random policy."""

from __future__ import annotations

import sys
import time

from dalewm.errors import InputError


def register(sub) -> None:
    from dalewm.data.collect import CollectConfig
    from orchestrator.commands.config_flags import add_config_flags

    p = sub.add_parser("collect", help="collect a dataset into a Zarr group",
                       description="Dataset flags are the fields of dalewm.data.collect.CollectConfig.")
    add_config_flags(p, CollectConfig, required=("task", "episodes"))
    p.add_argument("--out", required=True, help="the dataset directory to write")
    p.add_argument("--workers", type=int, default=1, help="collection processes (default: 1)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing non-empty --out")
    p.set_defaults(run=run)


def validate(args):
    from dalewm.data.collect import CollectConfig
    from orchestrator.commands.config_flags import config_from_flags

    if args.workers < 1:
        raise InputError("--workers", str(args.workers), "must be at least 1")
    return config_from_flags(args, CollectConfig)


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
