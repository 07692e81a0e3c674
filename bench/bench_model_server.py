"""Model-server batching: 2 simulation workers x 25 lock-step episodes against one ModelServer.

The same 50 TwoRoom evaluation episodes run three times through ``workers.evaluation.evaluate``:
batched (the server merges the requests in flight, up to 64) with one request per model call (the
CPU default) and with one model call per batch (the accelerator default), and one request at a time
(``max_batch=1``; same workers, same chunks). Printed per run: plans served, plans/s over the
server's serving window (first request to last result: without actor start-up), mean batch size and
histogram, request latency; then the plans/s ratios. With one request per model call plans are
bit-identical whatever the batch, so that run and the one-at-a-time run must give identical episode
results, which is checked.

The model is a LeWM of ``--preset`` with random weights (planning work does not depend on them;
they are perturbed away from the zero-initialised AdaLN gates so that costs differ) or
the oracle (``--model oracle``). CEM defaults to 300 samples x 3 iterations (``--iterations``) to
keep the run to minutes on 2 cores: batching is about how requests reach the model, not about
how long each plan iterates. A TwoRoom dataset is collected into a temporary directory first.

Run: ``python bench/bench_model_server.py [--preset tiny|small] [--model oracle]``; it writes
``bench/results/bench_model_server.json``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_file import add_results_argument, write_results  # noqa: E402


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="small", choices=["tiny", "small", "paper"])
    p.add_argument("--model", default="learned", choices=["learned", "oracle"])
    p.add_argument("--episodes", type=int, default=50, help="episodes (default 50 = 2 workers x 25)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--samples", type=int, default=300)
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--dataset-episodes", type=int, default=60)
    add_results_argument(p)
    return p.parse_args(argv)


def collect(out: str, episodes: int, resolution: int) -> str:
    from dalewm.data.collect import CollectConfig, chunk_indices, collect_range, write_dataset

    cfg = CollectConfig(task="tworoom", policy="expert", episodes=episodes, resolution=resolution, seed=0, max_steps=80)
    write_dataset(cfg, out, ((idx, collect_range(cfg, idx)) for idx in chunk_indices(episodes, episodes)))
    return out


def model_spec(args, ds) -> dict:
    if args.model == "oracle":
        return {"kind": "oracle", "task": "tworoom", "dataset": str(ds.path)}
    from dalewm.data.dataset import split_episodes
    from dalewm.model.config import PRESETS
    from dalewm.model.objective import VARIANTS
    from dalewm.model.latent_world_model import LatentWorldModel
    from dalewm.model.world_model import LeWorldModel

    import torch

    module = LeWorldModel(PRESETS[args.preset], ds.raw_action_dim, VARIANTS["lewm"])
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():  # untrained AdaLN-zero gates ignore actions: perturb so that costs differ
        for p in module.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=gen))
    split = split_episodes(ds.num_episodes, seed=0)
    return {"kind": "instance", "model": LatentWorldModel(module), "task": "tworoom",
            "norm": ds.norm_stats(split.train)}


def run(args, spec, path, label: str, max_batch: int, requests_per_call):
    import ray

    from dalewm.planning.cem import CEMConfig
    from workers.evaluation import evaluate
    from workers.model_server import start_model_server

    cem = CEMConfig(samples=args.samples, iterations=args.iterations, elites=min(30, args.samples))
    server = start_model_server({"model": spec}, max_batch=max_batch, max_wait_ms=50.0,
                                requests_per_call=requests_per_call)
    try:
        report = {}
        result = evaluate(spec, path, [0], args.episodes, args.workers, cem, server=server,
                          chunk_episodes=-(-args.episodes // args.workers), report=report)
    finally:
        ray.kill(server, no_restart=True)
    s = report["server"]
    rate = s["plans_served"] / s["serving_s"]
    print(f"{label:>34}: {s['plans_served']} plans in {s['serving_s']:6.1f} s served ({rate:6.2f} plans/s, "
          f"{report['wall_s']:.1f} s with worker start), mean batch {s['mean_batch_size']:5.1f} "
          f"{s['batch_size_histogram']}, latency p50 {s['latency_p50_s']:.2f} s, compute {s['compute_s']:.1f} s",
          flush=True)
    return result, rate, s["mean_batch_size"]


def main(args) -> int:
    from dalewm.data.dataset import open_dataset
    from workers.runtime import init_ray, shutdown_ray

    resolution = 32 if args.model == "oracle" else {"tiny": 32, "small": 64, "paper": 224}[args.preset]
    with tempfile.TemporaryDirectory() as tmp:
        ds = open_dataset(collect(os.path.join(tmp, "tworoom"), args.dataset_episodes, resolution))
        spec = model_spec(args, ds)
        init_ray(num_cpus=args.workers)
        try:
            name = "oracle" if args.model == "oracle" else f"random-weight {args.preset} LeWM"
            print(f"{args.episodes} TwoRoom episodes on {args.workers} simulation workers, model {name}, "
                  f"CEM {args.samples} x {args.iterations}, {os.cpu_count()} CPU cores")
            batched, rate_b, batch_b = run(args, spec, ds.path, "batched, 1 request per model call", 64, 1)
            fused, rate_f, batch_f = run(args, spec, ds.path, "batched, 1 model call per batch", 64, None)
            single, rate_s, batch_s = run(args, spec, ds.path, "one request at a time", 1, 1)
        finally:
            shutdown_ray()
    same = all(np.array_equal(batched.arrays[k][1], single.arrays[k][1]) for k in batched.arrays)
    close = all(np.array_equal(batched.arrays[k][1], fused.arrays[k][1]) for k in batched.arrays)
    print(f"plans/s against one request at a time: batched {rate_b / rate_s:.2f}x, batched in one call "
          f"{rate_f / rate_s:.2f}x; episode results identical to one at a time: {same} (one-call layout: {close})")
    write_results("bench_model_server", {
        "plans_per_s_batched": rate_b, "plans_per_s_one_call": rate_f, "plans_per_s_single": rate_s,
        "mean_batch_batched": batch_b, "mean_batch_one_call": batch_f, "mean_batch_single": batch_s,
    }, path=args.results)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main(parse_args()))
