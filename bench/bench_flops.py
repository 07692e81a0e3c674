"""FLOPs of the model work the cost estimate converts into GPU time: one training clip (forward +
backward of the `dalewm` loss) and one planning candidate (the model's rollout of 5 blocks), per preset.

FLOP counts are a property of the model, not of the machine or its load: torch's ``FlopCounterMode``
counts the matmuls, convolutions and attention (the math backend, which it can count on every device).
Training is counted on PushT clips of a freshly collected random-policy dataset at the preset's
resolution, on batches of 4 and 8 clips; the per-clip figures of the two must agree (the script fails
otherwise), which shows the count scales with the batch and nothing is per-batch. Planning is
counted on 16 candidates of the model's rollout (``bench_planner.flops_per_candidate``).

Run: ``python bench/bench_flops.py`` (about a minute, most of it the paper preset at 224 px); it writes
``bench/results/bench_flops.json``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

from results_file import add_results_argument, write_results  # noqa: E402

PRESETS = ("tiny", "small", "paper")
BATCHES = (4, 8)
HORIZON = 5


def train_flops_per_clip(preset: str, work: Path) -> float:
    import gpu_check as g  # noqa: PLC0415

    from dalewm.data.collect import CollectConfig, chunk_indices, collect_range, write_dataset  # noqa: PLC0415
    from dalewm.model.config import PRESETS as MODEL_PRESETS  # noqa: PLC0415
    from dalewm.train import TrainConfig  # noqa: PLC0415
    from dalewm.model.objective import VARIANTS  # noqa: PLC0415

    res = MODEL_PRESETS[preset].resolution
    data = work / f"pusht{res}"
    cfg = CollectConfig(task="pusht", policy="random", episodes=20, resolution=res, seed=0, max_steps=40)
    write_dataset(cfg, data, ((i, collect_range(cfg, i)) for i in chunk_indices(20, 8)), overwrite=True)
    per_clip = []
    for b in BATCHES:
        t = TrainConfig(dataset=str(data), out=str(work / "T"), preset=preset, objective=VARIANTS["dalewm"], batch_size=b,
                        device="cpu")
        model, sigreg, batch, _ = g._batch_and_model(t, data, torch.device("cpu"))
        per_clip.append(g.count_step_flops(model, sigreg, batch, torch.device("cpu"), "32") / b)
    if abs(per_clip[0] - per_clip[1]) > 1e-6 * per_clip[1]:
        raise SystemExit(f"{preset}: FLOPs per clip differ between batches {BATCHES}: {per_clip}")
    return per_clip[1]


def plan_flops_per_candidate(preset: str) -> float:
    from bench_planner import build_model, flops_per_candidate  # noqa: PLC0415

    return flops_per_candidate(build_model(preset, torch.device("cpu")), HORIZON)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--presets", nargs="+", default=list(PRESETS), choices=PRESETS)
    add_results_argument(p)
    a = p.parse_args(argv)
    figures = {}
    with tempfile.TemporaryDirectory() as tmp:
        for preset in a.presets:
            figures[f"{preset}_train_gflop_per_clip"] = train_flops_per_clip(preset, Path(tmp)) / 1e9
            figures[f"{preset}_plan_gflop_per_candidate"] = plan_flops_per_candidate(preset) / 1e9
            print(f"{preset:5s}: {figures[f'{preset}_train_gflop_per_clip']:.5g} GFLOP per training clip "
                  f"(forward + backward, dalewm), {figures[f'{preset}_plan_gflop_per_candidate']:.5g} GFLOP per "
                  f"planning candidate (horizon {HORIZON})")
    write_results("bench_flops", figures, path=a.results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
