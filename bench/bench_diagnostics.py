"""Diagnostics wall time: plan_real and cem_stage for one small-preset checkpoint, in-process and on Ray.

The baseline is the in-process run (``dalewm.diagnostics.runner.run_local``: model and simulator in
this process, no Ray); then the same diagnostics go through Ray (a model server and 1, then 2
simulation workers, actors started beforehand so start-up is not timed) and each wall time is printed
with its ratio to the baseline; the baseline runs once more at the end, to show how much the
machine's other load moved the figures. Shares: every model call and simulator call of the suite is timed
where the driver makes it (submission plus waiting for the result). In-process that is the compute
itself (model = encode / latent costs / CEM, simulation = rollouts and real costs; the rest is the
diagnostics' own array work). Through Ray it is the time the driver is blocked on each kind of actor,
next to the model server's own CEM compute time in that run; "Ray" is the wall time beyond the
in-process run of the same work (transfers, scheduling, queueing and contention between the actors'
processes; negative where the model server and the simulation workers overlap). Real costs are the
same in every mode (checked), so only the speed differs.

The data and the model are built here unless given: a PushT expert dataset at 64 px and a
small-preset dalewm checkpoint trained for ``--train-steps`` steps (weights do not change the work;
a few steps make the action conditioning non-zero so that costs vary).

Run: ``python bench/bench_diagnostics.py`` (paper sizes: 30 x 64 plan_real, 15-pair CEM 300 x 30;
long on 2 cores; it writes ``bench/results/bench_diagnostics.json``), or e.g. ``--cem-pairs 3 --samples 100
--iterations 10 --results /tmp/diag.json`` for a quick look.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_file import add_results_argument, write_results  # noqa: E402


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset", help="a 64 px dataset (default: collect PushT expert episodes)")
    p.add_argument("--episodes", type=int, default=40, help="episodes to collect when no --dataset is given")
    p.add_argument("--checkpoint", help="a small-preset checkpoint (default: train one)")
    p.add_argument("--train-steps", type=int, default=30)
    p.add_argument("--pairs", type=int, default=30)
    p.add_argument("--candidates", type=int, default=64)
    p.add_argument("--cem-pairs", type=int, default=15)
    p.add_argument("--samples", type=int, default=300)
    p.add_argument("--iterations", type=int, default=30)
    p.add_argument("--elites", type=int, default=30)
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads in this process and in the model server (1: no OpenMP oversubscription "
                        "next to the simulation workers on 2 cores)")
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="simulation worker counts to time")
    p.add_argument("--skip-ray", action="store_true")
    add_results_argument(p)
    return p.parse_args(argv)


ARGS = parse_args() if __name__ == "__main__" else None
if ARGS is not None:
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(ARGS.threads)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as the model server: no spinning on shared cores
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")

import numpy as np  # noqa: E402
import dalewm  # noqa: E402,F401  - chooses the matmul path (dalewm/numerics.py) before torch loads
import torch  # noqa: E402

from dalewm.data.dataset import open_dataset  # noqa: E402
from dalewm.diagnostics.access import LocalModel, LocalRealWorld  # noqa: E402
from dalewm.diagnostics.config import DiagnosticsConfig  # noqa: E402
from dalewm.diagnostics.runner import run_suite, subject_for  # noqa: E402
from dalewm.envs import make  # noqa: E402
from dalewm.planning.model_spec import load_world_model  # noqa: E402
from dalewm.planning.solver_configs import CEMConfig  # noqa: E402


class Clock:
    """Seconds per category, summed over timed calls."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}

    def add(self, category: str, dt: float, call: bool = False) -> None:
        self.seconds[category] = self.seconds.get(category, 0.0) + dt
        if call:
            self.calls[category] = self.calls.get(category, 0) + 1


class TimedPending:
    def __init__(self, inner, clock: Clock, category: str):
        self.inner, self.clock, self.category = inner, clock, category

    def result(self):
        t0 = time.perf_counter()
        try:
            return self.inner.result()
        finally:
            self.clock.add(self.category, time.perf_counter() - t0)


class Timed:
    """Wraps a ModelAccess or RealWorld: every method call (and its Pending) is charged to ``category``."""

    def __init__(self, inner, clock: Clock, category: str):
        self._inner, self._clock, self._category = inner, clock, category

    def __getattr__(self, name):
        method = getattr(self._inner, name)
        if not callable(method):  # a plain attribute (RealWorld.real_costs: the cost names), not a call
            return method

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            out = method(*args, **kwargs)
            self._clock.add(self._category, time.perf_counter() - t0, call=True)
            return TimedPending(out, self._clock, self._category) if hasattr(out, "result") else out

        return timed


def build_inputs(args, tmp: Path) -> tuple[str, str]:
    dataset = args.dataset
    if dataset is None:
        from dalewm.data.collect import CollectConfig, chunk_indices, collect_range, write_dataset

        cfg = CollectConfig(task="pusht", policy="expert", episodes=args.episodes, resolution=64, seed=0)
        t0 = time.perf_counter()
        dataset = str(write_dataset(cfg, tmp / "pusht64",
                                    ((i, collect_range(cfg, i)) for i in chunk_indices(cfg.episodes, 8))))
        print(f"collected {args.episodes} PushT expert episodes at 64 px in {time.perf_counter() - t0:.1f}s")
    checkpoint = args.checkpoint
    if checkpoint is None:
        from dalewm.train import fit
        from dalewm.training.config import TrainConfig
        from dalewm.model.objective import VARIANTS

        t0 = time.perf_counter()
        result = fit(TrainConfig(dataset=dataset, out=str(tmp / "ckpt"), objective=VARIANTS["dalewm"], preset="small", epochs=1,
                                 max_steps_per_epoch=max(1, args.train_steps), max_val_steps=0, device="cpu",
                                 threads=args.threads))
        checkpoint = str(result.checkpoints[1])
        print(f"trained a small dalewm checkpoint for {args.train_steps} steps in {time.perf_counter() - t0:.1f}s")
    return dataset, checkpoint


def one_run(label, which, model, real, subject, cfg):
    clock = Clock()
    t0 = time.perf_counter()
    res = run_suite(which, Timed(model, clock, "model"), Timed(real, clock, "simulation"), subject, cfg)
    wall = time.perf_counter() - t0
    return {"label": label, "wall": wall, "clock": clock, "result": res}


def real_costs(res: dict) -> np.ndarray:
    out = []
    for r in res.values():
        out += [v for k, (_, v) in sorted(r.arrays.items()) if k.startswith("real_cost")]
    return np.concatenate([a.reshape(-1) for a in out])


def report(runs: list[dict], base: dict) -> None:
    print(f"\n{'run':34s} {'wall s':>8s} {'vs base':>8s} {'model s':>8s} {'sim s':>8s} {'other s':>8s}  shares")
    for r in runs:
        model = r["clock"].seconds.get("model", 0.0)
        sim = r["clock"].seconds.get("simulation", 0.0)
        other = r["wall"] - model - sim
        wall = r["wall"]
        if r is base or "in-process" in r["label"]:
            shares = f"model {model / wall:.0%}, simulation {sim / wall:.0%}, diagnostics {other / wall:.0%}"
        else:
            ray_s = wall - base["wall"]  # the same compute as the baseline, plus whatever Ray adds or overlaps
            shares = (f"blocked on model {model / wall:.0%}, on simulation {sim / wall:.0%}; "
                      f"Ray (wall beyond in-process) {ray_s:+.1f}s = {ray_s / wall:+.0%}; calls: {r['clock'].calls}")
        print(f"{r['label']:34s} {r['wall']:8.1f} {r['wall'] / base['wall']:8.2f} {model:8.1f} {sim:8.1f} "
              f"{other:8.1f}  {shares}")


def page_figures(all_runs: dict[str, list[dict]]) -> dict:
    """The figures docs/benchmarks.md shows: every run's wall time, the in-process shares, and for cem_stage
    Ray's share of each Ray run (as ``report`` prints it) and the model server's CEM time in the first Ray
    run next to the in-process model time."""
    f = {}
    for name, runs in all_runs.items():
        base, ray_runs, again = runs[0], runs[1:-1], runs[-1]
        f[f"{name}_inprocess_s"] = base["wall"]
        for r in ray_runs:
            f[f"{name}_ray_{r['workers']}_s"] = r["wall"]
        f[f"{name}_inprocess_again_s"] = again["wall"]
        f[f"{name}_inprocess_model_share"] = base["clock"].seconds.get("model", 0.0) / base["wall"]
    plan, cem = all_runs["plan_real"][0], all_runs["cem_stage"]
    f["plan_real_inprocess_sim_share"] = plan["clock"].seconds.get("simulation", 0.0) / plan["wall"]
    f["cem_stage_inprocess_model_s"] = cem[0]["clock"].seconds.get("model", 0.0)
    for r in cem[1:-1]:
        f[f"cem_stage_ray_{r['workers']}_share"] = (r["wall"] - cem[0]["wall"]) / r["wall"]
    if len(cem) > 2:
        f[f"cem_stage_ray_{cem[1]['workers']}_server_cem_s"] = cem[1]["server_plan_s"]
    return f


def main(args) -> int:
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory(prefix="bench_diag_") as tmp:
        return run_bench(args, Path(tmp))


def run_bench(args, tmp: Path) -> int:
    dataset, checkpoint = build_inputs(args, tmp)
    ds = open_dataset(dataset)
    spec = {"kind": "checkpoint", "path": checkpoint}
    cfg = DiagnosticsConfig(plan_real_pairs=args.pairs, candidates=args.candidates, cem_pairs=args.cem_pairs,
                            solver=CEMConfig(samples=args.samples, iterations=args.iterations, elites=args.elites))
    print(f"dataset {dataset} ({ds.num_episodes} episodes), checkpoint {checkpoint}")
    print(f"plan_real {args.pairs} pairs x {args.candidates} candidates; cem_stage {args.cem_pairs} pairs, "
          f"CEM {args.samples} x {args.iterations}, top {args.elites}; torch threads {args.threads}; "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")

    model, info = load_world_model(spec, "cpu")
    task = make(ds.task, resolution=ds.resolution)
    subject = subject_for(ds, info, task)
    all_runs = {}
    for which in (["plan_real"], ["cem_stage"]):
        base = one_run(f"{which[0]} in-process", which, LocalModel(model), LocalRealWorld(task), subject, cfg)
        all_runs[which[0]] = [base]
        print(f"{base['label']}: {base['wall']:.1f}s", flush=True)

    if not args.skip_ray:
        import ray

        from workers.diagnostics import ServerModel, SimWorkersWorld, start_sim_workers
        from workers.model_server import start_model_server
        from workers.runtime import init_ray

        init_ray(num_cpus=max(2, max(args.workers)))
        t0 = time.perf_counter()
        server = start_model_server({"model": spec}, threads=args.threads)
        print(f"model server up in {time.perf_counter() - t0:.1f}s")
        try:
            for k in args.workers:
                t0 = time.perf_counter()
                workers = start_sim_workers(k, ds.resolution)
                print(f"{k} simulation worker(s) up in {time.perf_counter() - t0:.1f}s")
                try:
                    for name, runs in all_runs.items():
                        busy = ray.get(server.stats.remote())["compute_s"]
                        run = one_run(f"{name} Ray, {k} sim worker(s)", [name], ServerModel(server, "model"),
                                      SimWorkersWorld(workers, ds.task, task), subject, cfg)
                        run["server_plan_s"] = ray.get(server.stats.remote())["compute_s"] - busy
                        run["workers"] = k
                        np.testing.assert_allclose(real_costs(run["result"]), real_costs(runs[0]["result"]),
                                                   rtol=1e-6)
                        runs.append(run)
                        print(f"{run['label']}: {run['wall']:.1f}s (model server CEM compute "
                              f"{run['server_plan_s']:.1f}s)", flush=True)
                finally:
                    for w in workers:
                        ray.kill(w)
            stats = ray.get(server.stats.remote())
            print(f"model server: {stats['plans_served']} plans in {stats['batches']} batches "
                  f"(mean batch {stats['mean_batch_size']:.1f}), plan compute {stats['compute_s']:.1f}s")
        finally:
            ray.kill(server)
    for which in (["plan_real"], ["cem_stage"]):  # the baseline again: how much the machine's load drifted
        again = one_run(f"{which[0]} in-process, again", which, LocalModel(model), LocalRealWorld(task), subject, cfg)
        np.testing.assert_array_equal(real_costs(again["result"]), real_costs(all_runs[which[0]][0]["result"]))
        all_runs[which[0]].append(again)
        print(f"{again['label']}: {again['wall']:.1f}s", flush=True)
    for runs in all_runs.values():
        report(runs, runs[0])
    task.close()
    write_results("bench_diagnostics", page_figures(all_runs), path=args.results)
    return 0


if __name__ == "__main__":
    sys.exit(main(ARGS))
