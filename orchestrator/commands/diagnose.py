"""``orchestrator diagnose``: the decision-metric diagnostics of one model on one task's held-out split.

Runs through Ray (a model server and ``--workers`` simulation workers) or, with ``--in-process``,
without Ray. Every input is checked before Ray starts: bad input is one line and exit code 2.
plan_real, cem_stage and margin are reported once per real cost of the task (``paper``; on PushT also
``pose``), each entry naming its diagnostic and real cost.
"""

from __future__ import annotations

import json
import math
import sys

from dalewm.errors import InputError



_RENAME = {"low_support_below": "--low-support"}


def register(sub) -> None:
    from dalewm.diagnostics.config import DIAGNOSTICS, DiagnosticsConfig
    from dalewm.planning.solvers import configs
    from orchestrator.commands.config_flags import add_config_flags, add_solver_flags

    p = sub.add_parser("diagnose", help="decision-metric diagnostics (Plan-Real, CEM-stage, probes, ...) of one model",
                       description="Diagnostics flags are the fields of dalewm.diagnostics.config.DiagnosticsConfig "
                                   "and of its sampling solver's config (dalewm.planning.solver_configs).")
    model = p.add_mutually_exclusive_group(required=True)
    model.add_argument("--checkpoint", help="a trained checkpoint")
    model.add_argument("--model", choices=["oracle"], help="the simulator as the world model (validation)")
    p.add_argument("--sigma", type=float, default=None,
                   help="with --model oracle: the noisy oracle, N(0, sigma^2) error (task-state units: px on PushT "
                        "and TwoRoom) on every predicted coordinate, to read diagnostics against a known error")
    p.add_argument("--task", required=True)
    p.add_argument("--dataset", required=True, help="the dataset the model was trained on (its held-out split is used)")
    p.add_argument("--which", default=",".join(DIAGNOSTICS), help=f"comma-separated, of: {', '.join(DIAGNOSTICS)}")
    p.add_argument("--pairs", type=int, default=None,
                   help="shorthand for both --plan-real-pairs and --cem-pairs")
    add_config_flags(p.add_argument_group("sizes (dalewm.diagnostics.config.DiagnosticsConfig)"), DiagnosticsConfig,
                     rename=_RENAME)
    add_solver_flags(p, configs(sampling=True), prefix="solver_", skip=("receding_horizon", "goal_start"),
                     help="the sampling solver cem_stage and elite_geometry plan with (default: cem, the paper's "
                          "300 x 30); its settings are the flags below, and its --horizon is plan_real's too")
    p.add_argument("--workers", type=int, default=2, help="simulation workers")
    p.add_argument("--in-process", action="store_true", help="run without Ray (model and simulator in this process)")
    p.add_argument("--format", choices=["table", "json"], default="table")
    p.set_defaults(run=run)


def _config(args):
    """The DiagnosticsConfig of the flags, with the --solver's config: one plan per pair, so its receding
    horizon is its horizon."""
    from dalewm.diagnostics.config import DiagnosticsConfig
    from dalewm.planning.solvers import configs
    from orchestrator.commands.config_flags import config_from_flags, solver_from_flags

    if args.workers < 1:
        raise InputError("--workers", str(args.workers), "must be at least 1")
    pairs = {}
    if args.pairs is not None:
        if args.pairs < 1:
            raise InputError("--pairs", str(args.pairs), "must be at least 1")
        pairs = {name: args.pairs for name in ("plan_real_pairs", "cem_pairs") if getattr(args, name) is None}
    sampling = configs(sampling=True)
    if args.solver not in sampling:
        raise InputError("--solver", args.solver, f"not a sampling solver; cem_stage ranks the populations of "
                                                  f"{', '.join(sampling)}")
    horizon = args.solver_horizon or sampling[args.solver].model_fields["horizon"].default
    solver = solver_from_flags(args, sampling, prefix="solver_", receding_horizon=horizon)
    return config_from_flags(args, DiagnosticsConfig, rename=_RENAME, solver=solver, **pairs)


def validate(args):
    """(which, model spec, dataset, config), or an InputError; nothing is started."""
    from dalewm.data.dataset import open_dataset
    from dalewm.data.episodes import GOAL_OFFSET
    from dalewm.diagnostics.runner import PROBE_GOAL_OFFSET, check_pair_sets, check_which, subject_for
    from dalewm.envs import TASK_NAMES, make
    from dalewm.planning.model_spec import load_world_model

    try:
        which = check_which(args.which.split(","))
    except ValueError as exc:
        raise InputError("--which", args.which, str(exc)) from exc
    if args.task not in TASK_NAMES:
        raise InputError("--task", args.task, f"unknown task; known: {', '.join(TASK_NAMES)}")
    cfg = _config(args)
    ds = open_dataset(args.dataset)
    if ds.task != args.task:
        raise InputError(args.dataset, "task", f"is a {ds.task} dataset, --task says {args.task}")
    if args.sigma is not None and (args.checkpoint or not math.isfinite(args.sigma) or args.sigma < 0):
        raise InputError("--sigma", str(args.sigma), "the noisy oracle's error: a number >= 0, with --model oracle")
    if args.checkpoint:
        spec = {"kind": "checkpoint", "path": args.checkpoint}
    else:
        spec = {"kind": "oracle", "task": args.task, "dataset": args.dataset}
        if args.sigma is not None:
            spec.update(sigma=args.sigma, noise_seed=cfg.seed)
    model, info = load_world_model(spec, "cpu")
    if info.task != args.task:
        raise InputError(args.checkpoint or "--model", "task", f"is a {info.task} model, --task says {args.task}")
    task = make(ds.task, resolution=ds.resolution)
    try:
        subject = subject_for(ds, info, task)
    finally:
        task.close()
        close = getattr(model, "close", None)
        if close:
            close()
    lengths = ds.episode_length[subject.val_episodes]
    if not (lengths > GOAL_OFFSET).any():
        raise InputError(args.dataset, "episodes", f"no held-out episode is longer than the goal offset {GOAL_OFFSET}")
    try:
        check_pair_sets(which, ds, subject.val_episodes, cfg)
    except ValueError as exc:
        raise InputError(args.dataset, "episodes", str(exc)) from exc
    if "probes" in which and (lengths > PROBE_GOAL_OFFSET).sum() < 2:
        raise InputError(args.dataset, "episodes", "the probes need at least 2 held-out episodes longer than "
                                                   f"{PROBE_GOAL_OFFSET} steps (leave probes out of --which)")
    return which, spec, ds, cfg


class _Bars:
    """One tqdm bar per stage on stderr."""

    def __init__(self):
        self.stage, self.bar = None, None

    def __call__(self, stage: str, done: int, total: int) -> None:
        from tqdm import tqdm

        if stage != self.stage:
            self.close()
            unit = "frame" if stage == "encode" else "pair"
            self.stage, self.bar = stage, tqdm(total=total, desc=stage, unit=unit, file=sys.stderr, leave=False)
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        self.stage, self.bar = None, None


def _clean(x):
    """JSON-safe: NaN / Inf -> None, numpy scalars -> Python numbers."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def as_json(results: dict) -> dict:
    """Per stage (``plan_real``, ``plan_real.pose``, ...): its diagnostic and real cost (None for a diagnostic
    without one), metrics (value, n), the pair summaries and counts, and the pairs measured."""
    from dalewm.diagnostics.real_cost import diagnostic_of

    out = {}
    for name, res in results.items():
        diagnostic, real_cost = diagnostic_of(res)
        entry = {"diagnostic": diagnostic, "real_cost": real_cost,
                 "metrics": {m: {"value": v.value, "n": v.n} for m, v in res.metrics.items()}}
        for key in ("summary", "bound_holds", "bound_checked", "undefined"):
            if key in res.attrs:
                entry[key] = res.attrs[key]
        if "pairs" in res.arrays:
            entry["pairs"] = res.arrays["pairs"][1].tolist()
        out[name] = entry
    return _clean(out)


def _note(res, metric: str) -> str:
    from dalewm.diagnostics.real_cost import diagnostic_of

    diagnostic = diagnostic_of(res)[0]
    summary = res.attrs.get("summary")
    if summary and diagnostic == "cem_stage":
        summary = summary.get(metric.rsplit("_", 1)[-1])
    if summary:
        return (f"defined {summary['defined']}, undefined {summary['undefined']}, positive {summary['positive']}, "
                f"low support (<{summary['low_support_below']} distinct real costs) {summary['low_support']}")
    if diagnostic == "margin" and metric == "margin_p":
        return f"tau_a >= q(2p - 1) holds on {res.attrs['bound_holds']}/{res.attrs['bound_checked']} pairs"
    return ""


def table(results: dict) -> str:
    from dalewm.diagnostics.real_cost import diagnostic_of

    rows = [("diagnostic", "real_cost", "metric", "value", "n", "")]
    for res in results.values():
        diagnostic, real_cost = diagnostic_of(res)
        for metric, m in res.metrics.items():
            value = f"{m.value:+.4f}" if math.isfinite(m.value) else "undefined"
            rows.append((diagnostic, real_cost or "-", metric, value, str(m.n), _note(res, metric)))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    return "\n".join(("  ".join(c.ljust(w) for c, w in zip(r[:5], widths)) + "  " + r[5]).rstrip() for r in rows)


def run(args) -> int:
    which, spec, ds, cfg = validate(args)
    bars = _Bars()
    try:
        if args.in_process:
            from dalewm.diagnostics.runner import run_local_spec

            results = run_local_spec(which, spec, ds, cfg, progress=bars)
        else:
            import ray

            from workers.diagnostics import run_diagnostics
            from workers.runtime import init_ray

            init_ray(num_cpus=args.workers)
            gpus = 1 if ray.cluster_resources().get("GPU", 0) >= 1 else 0
            results = run_diagnostics(spec, ds, which, cfg, workers=args.workers, progress=bars,
                                      server_options={"num_gpus": gpus})
    finally:
        bars.close()
    print(json.dumps(as_json(results), indent=2) if args.format == "json" else table(results))
    return 0
