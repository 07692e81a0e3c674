"""Planner throughput: CEM candidates per second and the share of the machine's matmul rate achieved.

For each model preset (an untrained LeWM of that size: weights do not change the work) and each
batch size R (requests planned together; 1 is the plain one-request-at-a-time loop that is the
baseline), one batched CEM (``dalewm.planning.planner.plan_requests``, 300 samples per request by
default) is timed, in both model-call layouts when R > 1: one request per model call (the CPU
default: bit-identical plans whatever the batch) and all R requests in one call (the accelerator
default). At R = 1 the rollout by its definition (``rollout_reference``: the whole history window
through the predictor at every step) is timed too, as the baseline of the model's own rollout
(action modulations computed once, cached keys while the window grows, last token only in the
last block). FLOPs per candidate are counted with ``torch.utils.flop_counter.FlopCounterMode`` on
the rollout that runs (H = 5 blocks), so "achieved" means executed FLOP/s.

The reference is a large float32 ``torch.matmul`` measured in the same process right before and
after each timed run (their mean is that run's reference, so both see the same machine load).
Rates are given per wall second and per CPU second of this process (``time.process_time``): on a
shared machine the wall figures drift with other load, the CPU-second ratio much less.

OpenMP threads wait passively by default (``--omp-wait``): with the default spinning, two torch
threads on a machine with other load ran 5-20x slower here (see the model server's docstring).

Run: ``python bench/bench_planner.py`` (paper and small presets, R = 1 and 50; several minutes on
2 cores), or e.g. ``--presets small --requests 1 10`` for a quick look; it writes
``bench/results/bench_planner.json``, one figure per table cell named ``{preset}_{rollout}_{layout}_...``
(rollout ``window`` for the baseline, ``model``; layout ``r1``, ``r{R}_per_call``, ``r{R}_one_call``).
``--device cuda`` runs the same on a GPU (the matmul reference is then a CUDA matmul).
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_file import add_results_argument, write_results  # noqa: E402


def _set_threads(n: int, wait_policy: str) -> None:
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(n)
    os.environ["OMP_WAIT_POLICY"] = wait_policy


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--presets", nargs="+", default=["small", "paper"])
    p.add_argument("--requests", type=int, nargs="+", default=[1, 50])
    p.add_argument("--samples", type=int, default=300)
    p.add_argument("--iterations", type=int, default=1, help="CEM iterations timed per run (default 1)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--device", default="cpu")
    p.add_argument("--omp-wait", choices=["passive", "active"], default="passive",
                   help="OpenMP wait policy (default passive: spinning threads collapse on a shared machine)")
    add_results_argument(p)
    return p.parse_args(argv)


ARGS = parse_args() if __name__ == "__main__" else None
if ARGS is not None:
    _set_threads(ARGS.threads, ARGS.omp_wait.upper())

import numpy as np  # noqa: E402
import dalewm  # noqa: E402,F401  - chooses the matmul path (dalewm/numerics.py) before torch loads
import torch  # noqa: E402
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

from dalewm.planning.cem import CEMConfig  # noqa: E402
from dalewm.data.normalization import ActionNormalizer  # noqa: E402
from dalewm.observations import Observations  # noqa: E402
from dalewm.planning.planner import plan_requests  # noqa: E402
from dalewm.planning.requests import PlanRequest  # noqa: E402


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def matmul_rate(device: torch.device, n: int = 2048, reps: int = 6) -> tuple[float, float]:
    """FLOP per wall second and per CPU second of a float32 n x n matmul."""
    a = torch.randn(n, n, device=device)
    b = torch.randn(n, n, device=device)
    a @ b
    sync(device)
    w, c = time.perf_counter(), time.process_time()
    for _ in range(reps):
        a @ b
    sync(device)
    flops = reps * 2.0 * n ** 3
    return flops / (time.perf_counter() - w), flops / max(1e-9, time.process_time() - c)


def build_model(preset: str, device: torch.device, raw_action_dim: int = 2):
    from dalewm.model.config import PRESETS
    from dalewm.model.objective import VARIANTS
    from dalewm.model.latent_world_model import LatentWorldModel
    from dalewm.model.world_model import LeWorldModel

    return LatentWorldModel(LeWorldModel(PRESETS[preset], raw_action_dim, VARIANTS["lewm"]), device)


def flops_per_candidate(model, horizon: int, n: int = 16) -> float:
    ctx = torch.zeros(1, model.latent_dim, device=model.device)
    actions = torch.zeros(1, n, horizon, model.block_dim, device=model.device)
    with torch.inference_mode(), FlopCounterMode(display=False) as counter:
        model.rollout(ctx, actions)
    return counter.get_total_flops() / n


def with_reference_rollout(model):
    """The same model (shared weights) planning with the rollout's whole-window definition."""
    ref = copy.copy(model)
    ref.model = copy.copy(model.model)
    ref.model.rollout = ref.model.rollout_reference
    return ref


def make_requests(n: int, resolution: int, cfg: CEMConfig) -> list[PlanRequest]:
    rng = np.random.default_rng(0)

    def obs():
        return Observations(rng.integers(0, 256, size=(1, resolution, resolution, 3), dtype=np.uint8), np.zeros((1, 2)))

    # unit action statistics and the box [-1, 1]^2: the planner projects its candidates as in evaluation
    normalizer = ActionNormalizer(np.zeros(2), np.ones(2), -np.ones(2), np.ones(2))
    return [PlanRequest(obs(), obs(), seed=i, solver=cfg, normalizer=normalizer) for i in range(n)]


def time_plan(model, requests, per_call) -> tuple[float, float]:
    sync(model.device)
    w, c = time.perf_counter(), time.process_time()
    plan_requests(model, requests, requests_per_call=per_call)
    sync(model.device)
    return time.perf_counter() - w, time.process_time() - c


def main(args) -> int:
    device = torch.device(args.device)
    if device.type == "cpu":
        torch.set_num_threads(args.threads)
    cfg = CEMConfig(samples=args.samples, iterations=args.iterations, elites=min(30, args.samples))
    print(f"device {device}, torch threads {torch.get_num_threads()} (OMP_WAIT_POLICY "
          f"{os.environ.get('OMP_WAIT_POLICY')}), CEM {cfg.samples} samples x {cfg.iterations} iteration(s), "
          f"horizon {cfg.horizon}; each run is bracketed by a float32 2048^3 matmul reference; matmul path "
          f"{dalewm.numerics.path()} (bench/bench_numerics.py times both paths in one run)")
    rows, references, figures = [], [], {}
    for preset in args.presets:
        fast = build_model(preset, device)
        reference = with_reference_rollout(fast)
        fpc = {"reference": flops_per_candidate(reference, cfg.horizon), "model": flops_per_candidate(fast, cfg.horizon)}
        figures[f"{preset}_window_gflop_per_candidate"] = fpc["reference"] / 1e9
        figures[f"{preset}_model_gflop_per_candidate"] = fpc["model"] / 1e9
        print(f"\n{preset}: {fpc['model'] / 1e9:.4f} GFLOP per candidate (rollout of {cfg.horizon} blocks; "
              f"{fpc['reference'] / 1e9:.4f} with the whole window re-run at every step)")
        warm_up = make_requests(1, fast.resolution, CEMConfig(samples=32, iterations=1, elites=4))
        plan_requests(fast, warm_up)
        plan_requests(reference, warm_up)
        for r in args.requests:
            reqs = make_requests(r, fast.resolution, cfg)
            runs = [("reference", 1), ("model", 1)] if r == 1 else [("model", 1), ("model", None)]
            for rollout, per_call in runs:
                model = reference if rollout == "reference" else fast
                before = matmul_rate(device)
                wall, cpu = time_plan(model, reqs, per_call)
                after = matmul_rate(device)
                references += [before[0], after[0]]
                ref_wall, ref_cpu = (before[0] + after[0]) / 2, (before[1] + after[1]) / 2
                cands = r * cfg.samples * cfg.iterations
                f = fpc[rollout]
                rows.append((preset, rollout, r, per_call, cands / wall, cands * f / wall / ref_wall,
                             cands * f / cpu / ref_cpu))
                layout = ("reference rollout, " if rollout == "reference" else "") + (
                    "1 request/call" if per_call == 1 else f"{r} requests/call")
                print(f"  R={r:>3} {layout:>36}: {cands / wall:9.1f} candidates/s, {cands * f / wall / 1e9:7.1f} "
                      f"GFLOP/s wall (matmul {ref_wall / 1e9:6.1f}), {cands * f / cpu / 1e9:7.1f} GFLOP per "
                      f"CPU-s (matmul {ref_cpu / 1e9:6.1f})", flush=True)
        del fast, reference
    print(f"\n{'preset':>6} {'rollout':>9} {'R':>4} {'layout':>10} {'cand/s':>9} {'x baseline':>10} "
          f"{'of matmul (wall)':>17} {'(CPU-s)':>8}")
    base = {p: c for p, ro, r, pc, c, _, _ in rows if r == 1 and ro == "reference"}
    for preset, rollout, r, per_call, cps, fw, fc in rows:
        layout = "per-req" if per_call == 1 else "one call"
        print(f"{preset:>6} {rollout:>9} {r:>4} {layout:>10} {cps:9.1f} {cps / base.get(preset, cps):10.2f} "
              f"{fw:17.0%} {fc:8.0%}")
        key = "_".join([preset, "window" if rollout == "reference" else "model",
                        "r1" if r == 1 else f"r{r}_{'per_call' if per_call == 1 else 'one_call'}"])
        figures.update({f"{key}_candidates_per_s": cps, f"{key}_x_baseline": cps / base.get(preset, cps),
                        f"{key}_matmul_share_wall": fw, f"{key}_matmul_share_cpu": fc})
        if key.endswith("_model_r1"):   # a plan of the paper's CEM budget, one request
            figures[f"{preset}_cem_300x30_plan_s"] = 300 * 30 / cps
    print("x baseline: candidates/s over the reference rollout planning one request at a time")
    figures["matmul_reference_gflop_per_s_min"] = min(references) / 1e9
    figures["matmul_reference_gflop_per_s_max"] = max(references) / 1e9
    write_results("bench_planner", figures, path=args.results)
    return 0


if __name__ == "__main__":
    sys.exit(main(ARGS))
