"""Planning time per solver at a matched budget: seconds per plan and candidates scored per second.

The solvers and their budgets are the ones a planners sweep declares (``--sweep``, default
``sweeps/planners_tworoom.yaml``: CEM, iCEM, MPPI and the gradient solver at 9,000 candidates per plan,
and CEM started from the goal-action head), read from the file, so the benchmark times exactly what
the sweep evaluates. The model is an untrained DA-LeWM of the sweep's preset (weights do not change the
work; DA-LeWM so that the goal-head start has its head) with PyTorch's default initialisation of its
modulations, planning one request per model call as the CPU planner does.

Every round plans ``--requests`` seeded requests (random 64 px frames, 2-D actions) with each solver in
turn, so every solver sees the same machine load; CEM is the baseline and each solver's time is given
as a ratio to CEM's in the same round (median over rounds), per wall second and per CPU second of this
process. The gradient solver scores as many candidates as CEM but adds one backward pass through the
predictor per update, which is what its ratio shows.

Run: ``python bench/bench_solvers.py`` (2 threads, 3 rounds of 2 requests: a few minutes on 2 cores); it
writes ``bench/results/bench_solvers.json``, ``--json F`` also every row; ``--iterations N`` shortens every
solver to N rounds (the tests).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_file import add_results_argument, write_results  # noqa: E402


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sweep", type=Path, default=ROOT / "sweeps" / "planners_tworoom.yaml")
    p.add_argument("--preset", default=None, help="model preset (default: the sweep's)")
    p.add_argument("--requests", type=int, default=2, help="requests planned per solver and round")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--iterations", type=int, default=None,
                   help="shorten every solver to this many rounds (iterations / steps); default: the sweep's")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", type=Path, default=None)
    add_results_argument(p)
    return p.parse_args(argv)


ARGS = parse_args() if __name__ == "__main__" else None
if ARGS is not None:
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(ARGS.threads)
    os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
    sys.path.insert(0, str(ROOT))

import dalewm  # noqa: E402,F401  - chooses the matmul path (dalewm/numerics.py) before torch loads
import torch  # noqa: E402

from bench_planner import make_requests  # noqa: E402  (random frames, unit action box)
from dalewm.planning.planner import plan_requests  # noqa: E402


def labels(solvers) -> list[str]:
    """The sweep's own short names of its solvers (``cem``, ``cem(goal_start)``, ...)."""
    from orchestrator.job_graph import canonical_json, solver_labels

    names = solver_labels([s.to_dict() for s in solvers])
    return [names[canonical_json(s.to_dict())] for s in solvers]


def shortened(cfg, rounds: int | None):
    if rounds is None:
        return cfg
    return cfg.model_copy(update={"steps" if cfg.kind == "gradient" else "iterations": rounds})


def build_model(preset: str):
    """An untrained DA-LeWM whose AdaLN-zero modulations get Linear's default start (non-zero), so the
    actions change the rollout as in a trained model."""
    from dalewm.model.config import PRESETS
    from dalewm.model.objective import VARIANTS
    from dalewm.model.latent_world_model import LatentWorldModel
    from dalewm.model.world_model import LeWorldModel

    torch.manual_seed(0)
    net = LeWorldModel(PRESETS[preset], 2, VARIANTS["dalewm"])
    for module in net.modules():
        if isinstance(module, torch.nn.Linear) and not module.weight.any():
            module.reset_parameters()
    model = LatentWorldModel(net, torch.device("cpu"))
    model.model.eval()
    return model


def page_figures(rows: list[dict]) -> dict:
    """The figures docs/benchmarks.md shows, keyed by solver (``cem(goal_start)`` -> ``cem_goal_start``);
    CEM's ratios to itself are 1 by construction and not recorded."""
    f = {}
    for r in rows:
        n = re.sub(r"\W+", "_", r["solver"]).strip("_")
        f.update({f"s_per_plan_{n}": r["s_per_plan"], f"cpu_s_per_plan_{n}": r["cpu_s_per_plan"],
                  f"candidates_per_s_{n}": r["candidates_per_s"]})
        if r["solver"] != "cem":
            f.update({f"x_cem_wall_{n}": r["x_cem_wall"], f"x_cem_cpu_{n}": r["x_cem_cpu"]})
    return f


def main(args) -> dict:
    from orchestrator.sweep import load_sweep
    from orchestrator.sweep_schema import preset_resolution

    start = time.perf_counter()
    torch.set_num_threads(args.threads)
    sweep = load_sweep(args.sweep)
    preset = args.preset or sweep.preset
    resolution = sweep.dataset.resolution or preset_resolution(preset)
    model = build_model(preset)
    solvers = [shortened(s, args.iterations) for s in sweep.solvers]
    names = labels(sweep.solvers)
    if "cem" not in names:
        raise SystemExit(f"{args.sweep}: the baseline solver cem is not among {names}")
    print(f"{args.sweep.name}: preset {preset}, {resolution} px, torch threads {torch.get_num_threads()}, "
          f"{args.requests} request(s) x {args.rounds} round(s); CEM is the baseline in every round")
    requests = {n: make_requests(args.requests, resolution, s) for n, s in zip(names, solvers)}
    for n in names:  # warm-up: first calls allocate
        plan_requests(model, requests[n][:1], requests_per_call=1)
    times: dict[str, list[tuple[float, float]]] = {n: [] for n in names}
    for _ in range(args.rounds):
        for n in names:
            w, c = time.perf_counter(), time.process_time()
            plan_requests(model, requests[n], requests_per_call=1)
            times[n].append(((time.perf_counter() - w) / args.requests, (time.process_time() - c) / args.requests))
    rows = []
    for n, s in zip(names, solvers):
        wall = statistics.median(t[0] for t in times[n])
        cpu = statistics.median(t[1] for t in times[n])
        ratio_wall = statistics.median(t[0] / b[0] for t, b in zip(times[n], times["cem"]))
        ratio_cpu = statistics.median(t[1] / b[1] for t, b in zip(times[n], times["cem"]))
        rows.append({"solver": n, "candidates_per_plan": s.candidates_per_plan, "s_per_plan": wall,
                     "cpu_s_per_plan": cpu, "candidates_per_s": s.candidates_per_plan / wall,
                     "x_cem_wall": ratio_wall, "x_cem_cpu": ratio_cpu})
    print(f"{'solver':<18}{'candidates/plan':>16}{'s/plan':>9}{'CPU s/plan':>12}{'candidates/s':>14}"
          f"{'time x CEM (wall; CPU)':>26}")
    for r in rows:
        print(f"{r['solver']:<18}{r['candidates_per_plan']:>16,}{r['s_per_plan']:>9.2f}{r['cpu_s_per_plan']:>12.2f}"
              f"{r['candidates_per_s']:>14,.0f}{r['x_cem_wall']:>15.2f}; {r['x_cem_cpu']:.2f}")
    out = {"sweep": str(args.sweep.name), "preset": preset, "resolution": resolution, "threads": args.threads,
           "requests": args.requests, "rounds": args.rounds, "iterations": args.iterations, "solvers": rows}
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    write_results("bench_solvers", {**page_figures(rows), "run_minutes": (time.perf_counter() - start) / 60},
                  path=args.results)
    return out


if __name__ == "__main__":
    main(ARGS)
