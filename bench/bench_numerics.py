"""Training and planning on MKL's default matmul path against its fast path (dalewm/numerics.py), in one run.

The path is chosen before torch loads, so one process cannot time both: this script runs itself once
per path and repeat (``DALEWM_FAST_MATMUL=0`` for the default, ``=1`` for the vendor-check override),
alternating default / fast so that both see the same machine, and keeps the best run of each. Every
child runs on one thread and measures, per CPU second of its own process:

- the path's float32 sgemm rate (2048^3): the peak that the shares below are read against, always the
  fast path's peak, so a share says how much of what the core can do a workload reaches;
- training: clips per CPU-second of the plain training step of ``bench_train.py`` (same model, batches,
  optimiser, schedule and clipping as ``dalewm.train.fit``) on a collected TwoRoom dataset, with the
  step's FLOPs counted by ``torch.utils.flop_counter.FlopCounterMode`` (forward and backward);
- planning: candidates per CPU-second of one CEM request (``plan_requests``, 300 samples, 1 iteration)
  per planner preset, with FLOPs per candidate counted on the rollout;
- the probe's own measurement (``numerics.probe_child``: a 1024^3 sgemm's rate and its error against
  float64), what ``orchestrator numerics --probe`` decides the path by.

Run: ``python bench/bench_numerics.py``; it writes ``bench/results/bench_numerics_<isa>.json`` (``avx512`` or
``avx2``: one file per kind of machine, since which path pays depends on the vector extension), a ``--profile``
run ``bench/results/bench_numerics_profile_<isa>.json``:

    python bench/bench_numerics.py                                 # small training, small + paper CEM
    python bench/bench_numerics.py --train-preset tiny --plan-presets tiny --steps 3 --repeats 1
    python bench/bench_numerics.py --json out.json
    python bench/bench_numerics.py --profile --repeats 1           # and where a training step's time goes

Where the override is unavailable (an Intel CPU, no C compiler at install) both runs take the default
path and the table says so.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
from results_file import add_results_argument, cpu_isa, write_results  # noqa: E402

PATHS = {"default": "0", "fast": "1"}


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train-preset", default="small")
    p.add_argument("--plan-presets", nargs="+", default=["small", "paper"])
    p.add_argument("--steps", type=int, default=12, help="training steps per measurement (after 2 warm-up steps)")
    p.add_argument("--samples", type=int, default=300, help="CEM samples per request")
    p.add_argument("--repeats", type=int, default=2, help="runs per path, alternating")
    p.add_argument("--episodes", type=int, default=24, help="episodes of the collected training dataset")
    p.add_argument("--json", default=None, help="write the figures to this file")
    p.add_argument("--profile", action="store_true",
                   help="also profile 3 training steps per path (torch.profiler self CPU time by op family)")
    add_results_argument(p)
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)   # dataset path: run one measurement
    return p.parse_args(argv)


def child(args) -> dict:
    """One path's figures (this process's path, whatever it is)."""
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "bench"))
    import dalewm  # noqa: F401  - chooses the path before torch loads
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from bench_planner import build_model, flops_per_candidate, make_requests, matmul_rate, time_plan
    from bench_train import plain_rates
    from dalewm import numerics
    from dalewm.data.clips import ClipDataset
    from dalewm.data.dataset import open_dataset, split_episodes
    from dalewm.model.seeding import stream_seed
    from dalewm.model.sigreg import SIGReg
    from dalewm.model.world_model import LeWorldModel
    from dalewm.planning.cem import CEMConfig
    from dalewm.planning.planner import plan_requests
    from dalewm.train import TrainConfig
    from dalewm.model.objective import VARIANTS
    from dalewm.training.data import train_loader

    torch.set_num_threads(1)
    peak = matmul_rate(torch.device("cpu"))[1]
    out = {"path": numerics.path(), "peak_gflops": peak / 1e9, "threads": torch.get_num_threads(),
           "probe": numerics.probe_child()}

    # training: the step's FLOPs once, then its clips per CPU-second
    cfg = TrainConfig(dataset=args.child, out="unused", preset=args.train_preset, objective=VARIANTS["dalewm"])
    mcfg, weights = cfg.world_model_config(), cfg.objective
    ds = open_dataset(args.child)
    split = split_episodes(ds.num_episodes, seed=0)
    clips = ClipDataset(ds, split.train, ds.norm_stats(split.train))
    model = LeWorldModel(mcfg, ds.raw_action_dim, weights, seed=0).train()
    batch = next(iter(train_loader(clips, mcfg.batch_size, stream_seed(0, "data"))))
    with FlopCounterMode(display=False) as counter:
        model.losses(batch, SIGReg(seed=0))["loss_total"].backward()
    step_flops = counter.get_total_flops()
    _, clips_per_cpu_s = plain_rates(Path(args.child), args.train_preset, "dalewm", args.steps)
    steps_per_cpu_s = clips_per_cpu_s / mcfg.batch_size
    if args.profile:
        out["profile"] = profile_step(model, batch)
        b, t = batch["pixels"].shape[:2]
        tokens = (mcfg.resolution // mcfg.patch_size) ** 2 + 1
        out["attention_ms"] = attention_backends(b * t, mcfg.vit_heads, tokens, mcfg.vit_width // mcfg.vit_heads)
    out["train"] = {"preset": args.train_preset, "batch": mcfg.batch_size, "gflop_per_step": step_flops / 1e9,
                    "clips_per_cpu_s": clips_per_cpu_s, "gflops": steps_per_cpu_s * step_flops / 1e9}

    # planning: one CEM request per preset
    solver = CEMConfig(samples=args.samples, iterations=1, elites=min(30, args.samples))
    out["plan"] = {}
    for preset in args.plan_presets:
        m = build_model(preset, torch.device("cpu"))
        fpc = flops_per_candidate(m, solver.horizon)
        plan_requests(m, make_requests(1, m.resolution, CEMConfig(samples=32, iterations=1, elites=4)))
        best = min(time_plan(m, make_requests(1, m.resolution, solver), 1)[1] for _ in range(2))
        cps = args.samples / best
        out["plan"][preset] = {"gflop_per_candidate": fpc / 1e9, "candidates_per_cpu_s": cps,
                               "gflops": cps * fpc / 1e9}
        del m
    return out


# op families of a training step, by substring of the profiler's op name (first match wins)
FAMILIES = [("attention (SDPA fwd + bwd)", ("attention",)), ("matmul", ("aten::mm", "aten::addmm", "aten::bmm")),
            ("GELU", ("gelu",)), ("LayerNorm", ("layer_norm",)), ("SIGReg cos/sin", ("aten::cos", "aten::sin")),
            ("patch conv", ("convolution",)), ("copies, reshapes", ("copy_", "clone", "contiguous", "cat"))]


def profile_step(model, batch) -> dict[str, float]:
    """Share of 3 training steps' self CPU time (forward + backward) per op family."""
    import torch
    from torch.profiler import ProfilerActivity, profile

    from dalewm.model.sigreg import SIGReg

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(3):
            model.zero_grad(set_to_none=True)
            model.losses(batch, SIGReg(seed=0))["loss_total"].backward()
    shares = {name: 0.0 for name, _ in FAMILIES} | {"other": 0.0}
    events = [e for e in prof.key_averages() if e.self_cpu_time_total > 0]
    total = sum(e.self_cpu_time_total for e in events)
    for e in events:
        family = next((name for name, keys in FAMILIES if any(k in e.key for k in keys)), "other")
        shares[family] += e.self_cpu_time_total / total
    return shares


def attention_backends(batch: int, heads: int, tokens: int, width: int) -> dict[str, float]:
    """CPU ms of one attention forward + backward at the encoder's shape: SDPA (what the model calls)
    against the same attention written as matmul + softmax (one warm-up call, then the best of 5)."""
    import time

    import torch
    import torch.nn.functional as F

    g = torch.Generator().manual_seed(0)
    q, k, v = (torch.randn(batch, heads, tokens, width, generator=g, requires_grad=True) for _ in range(3))

    def explicit(q, k, v):
        return torch.softmax(q @ k.transpose(-2, -1) / width ** 0.5, dim=-1) @ v

    out = {}
    for name, fn in (("sdpa", F.scaled_dot_product_attention), ("matmul + softmax", explicit)):
        fn(q, k, v).sum().backward()
        best = float("inf")
        for _ in range(5):
            t = time.thread_time()
            fn(q, k, v).sum().backward()
            best = min(best, time.thread_time() - t)
        out[name] = best * 1e3
    return out


def collect_dataset(root: Path, resolution: int, episodes: int) -> Path:
    sys.path.insert(0, str(ROOT / "bench"))
    sys.path.insert(0, str(ROOT))
    from bench_train import collect

    return collect("tworoom", resolution, episodes, root)


def main(args) -> int:
    sys.path.insert(0, str(ROOT))
    from dalewm.model.config import PRESETS

    runs: dict[str, list[dict]] = {name: [] for name in PATHS}
    with tempfile.TemporaryDirectory() as tmp:
        dataset = collect_dataset(Path(tmp), PRESETS[args.train_preset].resolution, args.episodes)
        argv = [sys.executable, str(Path(__file__).resolve()), "--child", str(dataset),
                "--train-preset", args.train_preset, "--steps", str(args.steps), "--samples", str(args.samples),
                "--plan-presets", *args.plan_presets]
        if args.profile:
            argv.append("--profile")
        for r in range(args.repeats):
            for name, flag in PATHS.items():
                env = dict(os.environ, DALEWM_FAST_MATMUL=flag, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
                proc = subprocess.run(argv, env=env, capture_output=True, text=True)
                if proc.returncode != 0:
                    sys.stderr.write(proc.stderr[-4000:])
                    return 1
                runs[name].append(json.loads(proc.stdout.strip().splitlines()[-1]))
                print(f"run {r + 1}/{args.repeats} {name}: {runs[name][-1]['path']}", flush=True)
    best = {name: _best(rs) for name, rs in runs.items()}
    d, f = best["default"], best["fast"]
    peak = f["peak_gflops"]
    rows = [("sgemm 2048^3 GFLOP/s", d["peak_gflops"], f["peak_gflops"], f["peak_gflops"] / peak),
            (f"train {d['train']['preset']} clips/CPU-s", d["train"]["clips_per_cpu_s"], f["train"]["clips_per_cpu_s"],
             f["train"]["gflops"] / peak)]
    rows += [(f"CEM {p} candidates/CPU-s", d["plan"][p]["candidates_per_cpu_s"], f["plan"][p]["candidates_per_cpu_s"],
              f["plan"][p]["gflops"] / peak) for p in args.plan_presets]
    print(f"\npaths: default = {d['path']}, fast = {f['path']}; one thread, best of {args.repeats} alternating runs; "
          f"training step {f['train']['gflop_per_step']:.1f} GFLOP ({d['train']['preset']}, batch "
          f"{d['train']['batch']})")
    print(f"{'figure':32s} {'default':>10s} {'fast':>10s} {'fast/default':>12s} {'of fast peak':>12s}")
    for label, a, b, share in rows:
        print(f"{label:32s} {a:10.1f} {b:10.1f} {b / a:12.2f} {share:12.0%}")
    print("of fast peak: the workload's executed FLOP per CPU-second over the fast path's sgemm rate")
    if args.profile:
        print(f"\ntraining step, share of self CPU time (3 steps, forward + backward, {d['train']['preset']}):")
        print(f"{'op family':32s} {'default':>10s} {'fast':>10s}")
        for family in runs["default"][0]["profile"]:
            print(f"{family:32s} {runs['default'][0]['profile'][family]:10.1%} {runs['fast'][0]['profile'][family]:10.1%}")
        print("one encoder attention, forward + backward, CPU ms: " + "; ".join(
            f"{name} {runs['default'][0]['attention_ms'][name]:.1f} / {runs['fast'][0]['attention_ms'][name]:.1f}"
            for name in runs["default"][0]["attention_ms"]) + " (default / fast)")
    if args.json:
        Path(args.json).write_text(json.dumps({"runs": runs, "best": best}, indent=1))
    if args.profile:
        write_results(f"bench_numerics_profile_{cpu_isa()}", profile_figures(runs), path=args.results)
    else:
        write_results(f"bench_numerics_{cpu_isa()}", table_figures(runs, best), path=args.results)
    return 0


def _key(label: str) -> str:
    """A figure name from a row's label: ``"SIGReg cos/sin"`` -> ``sigreg_cos_sin``."""
    return re.sub(r"[^a-z0-9]+", "_", label.lower()).strip("_")


def table_figures(runs: dict[str, list[dict]], best: dict[str, dict]) -> dict[str, float]:
    """The table's figures: each path's best run, the range of the sgemm rate (its high end the best) and of
    its per-run fast / default ratio over the repeats, each workload's share of the fast peak, and the probe's
    sgemm of each path."""
    d, f = best["default"], best["fast"]
    peak, train = f["peak_gflops"], d["train"]["preset"]
    out = {f"train_{train}_gflop_per_step": f["train"]["gflop_per_step"]}
    for name, r in best.items():
        rates = [run["peak_gflops"] for run in runs[name]]
        out[f"sgemm_gflops_{name}_low"], out[f"sgemm_gflops_{name}_high"] = min(rates), max(rates)
        out[f"train_{train}_clips_per_cpu_s_{name}"] = r["train"]["clips_per_cpu_s"]
        out.update({f"cem_{p}_candidates_per_cpu_s_{name}": plan["candidates_per_cpu_s"]
                    for p, plan in r["plan"].items()})
        out[f"probe_sgemm_gflops_{name}"], out[f"probe_error_{name}"] = r["probe"]["gflops"], r["probe"]["error"]
    ratios = [fr["peak_gflops"] / dr["peak_gflops"] for dr, fr in zip(runs["default"], runs["fast"])]
    out["sgemm_fast_over_default_low"], out["sgemm_fast_over_default_high"] = min(ratios), max(ratios)
    out[f"train_{train}_of_fast_peak"] = f["train"]["gflops"] / peak
    out.update({f"cem_{p}_of_fast_peak": plan["gflops"] / peak for p, plan in f["plan"].items()})
    return out


def profile_figures(runs: dict[str, list[dict]]) -> dict[str, float]:
    """``--profile``'s figures, per path: the first run's share of a training step per op family (what the
    table prints), and the range of each attention's CPU ms over the repeats."""
    out = {}
    for name, rs in runs.items():
        out.update({f"share_{_key(family)}_{name}": share for family, share in rs[0]["profile"].items()})
        for backend in rs[0]["attention_ms"]:
            ms = [r["attention_ms"][backend] for r in rs]
            out[f"attention_ms_{_key(backend)}_{name}_low"] = min(ms)
            out[f"attention_ms_{_key(backend)}_{name}_high"] = max(ms)
    return out


def _best(rs: list[dict]) -> dict:
    """The best (fastest) of each figure over the repeats of one path."""
    out = dict(rs[0])
    out["peak_gflops"] = max(r["peak_gflops"] for r in rs)
    out["probe"] = max((r["probe"] for r in rs), key=lambda t: t["gflops"])
    out["train"] = max((r["train"] for r in rs), key=lambda t: t["clips_per_cpu_s"])
    out["plan"] = {p: max((r["plan"][p] for r in rs), key=lambda t: t["candidates_per_cpu_s"]) for p in rs[0]["plan"]}
    return out


if __name__ == "__main__":
    a = parse_args()
    if a.child:
        print(json.dumps(child(a)))
        raise SystemExit(0)
    raise SystemExit(main(a))
