"""Training throughput (clips/s) of dalewm.train.fit per preset, against a plain-torch loop in this process.

The plain loop trains the same model (same seed), on the same batches (the same seeded loader), with
the same optimiser, schedule, gradient clipping and per-step loss read-back; the ratio of the two is
Lightning's overhead (ratio lightning / plain; 1.0 = none). Each measurement is the second of two epochs
of --steps steps (the first warms up), repeated --repeats times alternately; the best of each is
reported per wall-clock second and per CPU second of this process (the latter is less disturbed by
other load on a shared machine; use --threads 1 there, where spinning threads inflate both), and the
overhead ratio is the median over the alternating (Lightning, plain) pairs of their CPU-second rates.

    python bench/bench_train.py                      # collects small TwoRoom datasets into a temp dir
    python bench/bench_train.py --dataset DIR --presets small

Either writes ``bench/results/bench_train.json``: the best wall-clock rates (``{preset}_lightning_clips_per_s``,
``{preset}_plain_clips_per_s``) and both ratios.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MUJOCO_GL", "egl")

import dalewm  # noqa: E402,F401  - chooses the matmul path (dalewm/numerics.py) before torch loads
import torch  # noqa: E402

from dalewm.data.clips import ClipDataset  # noqa: E402
from dalewm.data.collect import CollectConfig, chunk_indices, collect_range, write_dataset  # noqa: E402
from dalewm.data.dataset import open_dataset, split_episodes  # noqa: E402
from dalewm.model.config import PRESETS  # noqa: E402
from dalewm.model.seeding import stream_seed  # noqa: E402
from dalewm.model.sigreg import SIGReg  # noqa: E402
from dalewm.model.parameters import parameter_counts
from dalewm.model.world_model import LeWorldModel  # noqa: E402
from dalewm.train import TrainConfig, fit  # noqa: E402
from dalewm.model.objective import VARIANTS  # noqa: E402
from dalewm.training.data import train_loader  # noqa: E402
from dalewm.training.schedule import warmup_cosine  # noqa: E402
from results_file import add_results_argument, write_results  # noqa: E402


def collect(task: str, resolution: int, episodes: int, root: Path) -> Path:
    cfg = CollectConfig(task=task, policy="expert", episodes=episodes, resolution=resolution, seed=0)
    out = root / f"{task}_{resolution}"
    write_dataset(cfg, out, ((idx, collect_range(cfg, idx)) for idx in chunk_indices(episodes, 8)))
    return out


def lightning_rates(dataset: Path, preset: str, variant: str, steps: int, out: Path) -> tuple[float, float]:
    """(clips per wall second, clips per CPU second) of fit's second epoch."""
    cfg = TrainConfig(dataset=str(dataset), out=str(out), preset=preset, objective=VARIANTS[variant], epochs=2,
                      max_steps_per_epoch=steps, max_val_steps=0, device="cpu", overwrite=True,
                      bn_recalibration_batches=0)
    result = fit(cfg)
    attrs = result.stage.attrs
    clips = steps * result.resolved["model"]["batch_size"]
    return float(attrs["epoch_clips_per_second"][-1]), clips / float(attrs["epoch_cpu_seconds"][-1])


def plain_rates(dataset: Path, preset: str, variant: str, steps: int) -> tuple[float, float]:
    """The same training step without Lightning: same model, batches, optimiser, schedule and clipping."""
    cfg = TrainConfig(dataset=str(dataset), out="unused", preset=preset, objective=VARIANTS[variant])
    mcfg, weights = cfg.world_model_config(), cfg.objective
    ds = open_dataset(dataset)
    split = split_episodes(ds.num_episodes, seed=0)
    clips = ClipDataset(ds, split.train, ds.norm_stats(split.train))
    model = LeWorldModel(mcfg, ds.raw_action_dim, weights, seed=0).train()
    sigreg = SIGReg(seed=stream_seed(0, "sigreg")) if weights.lambda_sig > 0 else None
    loader = train_loader(clips, mcfg.batch_size, stream_seed(0, "data"))
    total = 2 * min(steps, len(loader))
    opt = torch.optim.AdamW(model.parameters(), lr=mcfg.lr, weight_decay=mcfg.weight_decay)
    warmup = max(1, round(mcfg.warmup_fraction * total))
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: warmup_cosine(s, warmup, total))
    torch.manual_seed(stream_seed(0, "dropout"))
    rates = (0.0, 0.0)
    for epoch in range(2):
        loader.sampler.set_epoch(epoch)
        t0, c0, n = time.perf_counter(), time.process_time(), 0
        for i, batch in enumerate(loader):
            if i == steps:
                break
            out = model.losses(batch, sigreg)
            values = torch.stack([v.detach() for v in out.values()]).cpu().tolist()
            if not all(math.isfinite(v) for v in values):
                raise RuntimeError("non-finite loss in the plain loop")
            opt.zero_grad(set_to_none=True)
            out["loss_total"].backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), mcfg.grad_clip)
            opt.step()
            sched.step()
            n += int(batch["actions"].shape[0])
        rates = (n / (time.perf_counter() - t0), n / (time.process_time() - c0))
    return rates


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default=None, help="dataset for every preset (its resolution must match)")
    ap.add_argument("--presets", default="tiny,small")
    ap.add_argument("--variant", default="dalewm")
    ap.add_argument("--steps", type=int, default=20, help="steps per measured epoch")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--episodes", type=int, default=24, help="episodes per collected dataset")
    add_results_argument(ap)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    presets = [p for p in args.presets.split(",") if p]
    figures = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, variant {args.variant}, "
              f"{args.steps} steps per measurement, best of {args.repeats}; matmul path {dalewm.numerics.path()} "
              f"(bench/bench_numerics.py times both paths in one run)")
        print("clips/s per wall second and per CPU second (best run of each); Lightning / plain per CPU second: "
              "of the best runs, and the median (all) of the alternating pairs")
        print(f"{'preset':8s} {'params':>10s} {'batch':>5s} | {'wall: light':>10s} {'plain':>10s} | "
              f"{'CPU: light':>10s} {'plain':>10s} | {'best ratio':>10s} | {'pairs':>8s}")
        for preset in presets:
            res = PRESETS[preset].resolution
            dataset = Path(args.dataset) if args.dataset else collect("tworoom", res, args.episodes, root)
            light, plain = [], []
            for _ in range(args.repeats):
                light.append(lightning_rates(dataset, preset, args.variant, args.steps, root / f"run_{preset}"))
                plain.append(plain_rates(dataset, preset, args.variant, args.steps))
            params = parameter_counts(PRESETS[preset])["backbone"]
            lw, lc = max(r[0] for r in light), max(r[1] for r in light)
            pw, pc = max(r[0] for r in plain), max(r[1] for r in plain)
            paired = sorted(a[1] / b[1] for a, b in zip(light, plain))
            figures.update({f"{preset}_lightning_clips_per_s": lw, f"{preset}_plain_clips_per_s": pw,
                            f"{preset}_lightning_over_plain_best": lc / pc,
                            f"{preset}_lightning_over_plain_median": statistics.median(paired)})
            print(f"{preset:8s} {params:>10,d} {PRESETS[preset].batch_size:>5d} | {lw:>10.1f} {pw:>10.1f} | "
                  f"{lc:>10.1f} {pc:>10.1f} | {lc / pc:>10.3f} | {statistics.median(paired):>8.3f} "
                  f"({', '.join(f'{r:.3f}' for r in paired)})", flush=True)
    write_results("bench_train", figures, path=args.results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
