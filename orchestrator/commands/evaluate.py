"""``orchestrator evaluate``: online MPC success of one model on a dataset's held-out episodes.

``--model oracle|greedy|random`` evaluates a reference instead of a checkpoint on the same episodes:
the simulator as world model under the same CEM, or a model-free controller
(``dalewm.planning.references``; no model server, the CEM options do not apply).

Prints the success rate per evaluation seed and the mean and std over seeds (percent; std with
ddof 1 over seeds), with a progress bar over episodes on stderr. Every input is checked before Ray
starts: a bad one is one line and exit code 2.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from dalewm.envs.real_costs import REAL_COST_NAMES
from dalewm.errors import InputError
from dalewm.planning.references import CONTROLLERS, REFERENCES


_RENAME = {"seeds": "--eval-seeds"}


def register(sub) -> None:
    from dalewm.planning.cem import CEMConfig
    from dalewm.planning.evaluation import EvaluationConfig
    from orchestrator.commands.config_flags import add_config_flags

    p = sub.add_parser("evaluate", help="online MPC evaluation of a checkpoint (or a reference)",
                       description="Evaluation flags are the fields of dalewm.planning.evaluation.EvaluationConfig "
                                   "and of its CEMConfig.")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--checkpoint", help="a trained model checkpoint")
    which.add_argument("--model", choices=list(REFERENCES),
                       help="a reference: 'oracle' plans with the simulator itself; 'greedy' steps straight at "
                            "the goal, 'random' takes uniform actions (model-free)")
    p.add_argument("--oracle-cost", choices=list(REAL_COST_NAMES), default=None,
                   help="the real cost the oracle plans on (default: the task's; pose on PushT, paper elsewhere)")
    p.add_argument("--task", required=True)
    p.add_argument("--dataset", required=True, help="the dataset whose held-out split gives the episodes")
    add_config_flags(p, EvaluationConfig, rename=_RENAME)
    add_config_flags(p.add_argument_group("planner (dalewm.planning.cem.CEMConfig; elites at most --samples)"),
                     CEMConfig, prefix="cem_")
    p.add_argument("--workers", type=int, default=2, help="simulation workers (default 2)")
    p.add_argument("--split-seed", type=int, default=0, help="seed of the train/val split (default 0)")
    p.add_argument("--format", choices=["table", "json"], default="table")
    p.set_defaults(run=run)


def evaluation_config(args):
    """The EvaluationConfig of the flags; without --elites, the elites are at most --samples."""
    from dalewm.planning.cem import CEMConfig
    from dalewm.planning.evaluation import EvaluationConfig
    from orchestrator.commands.config_flags import config_from_flags

    clamp = {}
    if args.cem_elites is None and args.cem_samples is not None:
        clamp["elites"] = min(CEMConfig.model_fields["elites"].default, args.cem_samples)
    cem = config_from_flags(args, CEMConfig, prefix="cem_", **clamp)
    return config_from_flags(args, EvaluationConfig, rename=_RENAME, cem=cem)


def validate(args):
    """(model spec, EvaluationConfig) for valid arguments; InputError for the first bad one."""
    from dalewm.data.dataset import open_dataset, split_episodes
    from dalewm.envs import TASK_NAMES
    from dalewm.planning.model_spec import model_info
    from workers.evaluation import check_compatible

    if args.task not in TASK_NAMES:
        raise InputError("--task", args.task, f"unknown task; known: {', '.join(TASK_NAMES)}")
    if args.workers < 1:
        raise InputError("--workers", str(args.workers), "must be at least 1")
    cem = evaluation_config(args)
    ds = open_dataset(args.dataset)
    if ds.task != args.task:
        raise InputError("--dataset", args.dataset, f"is a {ds.task} dataset, not {args.task}")
    if args.model in CONTROLLERS:
        if getattr(args, "oracle_cost", None) is not None:
            raise InputError("--oracle-cost", args.oracle_cost, "applies to --model oracle only")
        _check_episodes(args, ds, split_episodes(ds.num_episodes, seed=args.split_seed))
        return {"kind": "reference", "name": args.model}, cem
    if args.checkpoint is not None:
        if not Path(args.checkpoint).is_file():
            raise InputError("--checkpoint", args.checkpoint, "no such file")
        spec = {"kind": "checkpoint", "path": str(Path(args.checkpoint).resolve())}
        where = "--checkpoint"
    else:
        spec = {"kind": "oracle", "task": args.task, "dataset": str(Path(args.dataset).resolve()),
                "split_seed": args.split_seed}
        where = "--model"
    if getattr(args, "oracle_cost", None) is not None:
        from dalewm.envs import task_class
        from dalewm.envs.real_costs import real_cost_names

        if args.checkpoint is not None:
            raise InputError("--oracle-cost", args.oracle_cost, "applies to --model oracle only")
        names = real_cost_names(task_class(args.task))
        if args.oracle_cost not in names:
            raise InputError("--oracle-cost", args.oracle_cost, f"{args.task} has the real costs {', '.join(names)}")
        spec["cost"] = args.oracle_cost
    info = model_info(spec, where)
    if info.task != args.task:
        raise InputError(where, args.checkpoint or args.model, f"is a {info.task} model, not {args.task}")
    split = split_episodes(ds.num_episodes, seed=args.split_seed)
    check_compatible(info, ds, split, where)
    _check_episodes(args, ds, split)
    return spec, cem


def _check_episodes(args, ds, split) -> None:
    """An InputError unless the held-out split supplies every seed's episodes."""
    from dalewm.data.episodes import select_start_goals

    try:  # every seed's episodes, from distinct held-out trajectories (disjoint across seeds)
        evaluation = evaluation_config(args)
        for seed in evaluation.seeds:
            select_start_goals(ds, split.val, evaluation.episodes, seed, "evaluate")
    except ValueError as exc:
        raise InputError("--dataset", args.dataset, str(exc)) from exc


def run(args) -> int:
    import torch
    from tqdm import tqdm

    from workers.evaluation import evaluate, evaluate_reference
    from workers.runtime import init_ray

    spec, evaluation = validate(args)
    cem, budget, episodes, seeds = evaluation.cem, evaluation.budget, evaluation.episodes, evaluation.seeds
    init_ray(num_cpus=args.workers)
    total = episodes * len(seeds)
    with tqdm(total=total, desc=f"evaluate {args.task}", unit="ep", file=sys.stderr) as bar:
        def progress(done, _total):
            bar.update(done - bar.n)

        if spec["kind"] == "reference":
            result = evaluate_reference(spec["name"], args.dataset, seeds, episodes, args.workers,
                                        progress=progress, split_seed=args.split_seed, budget=budget)
        else:
            result = evaluate(spec, args.dataset, seeds, episodes, args.workers, cem,
                              progress=progress, split_seed=args.split_seed, budget=budget,
                              server_gpus=1.0 if torch.cuda.is_available() else 0.0)
    attrs, metric = result.attrs, result.metrics["online_success"]
    per_seed = dict(zip(attrs["eval_seeds"], attrs["online_success_per_seed"]))
    model = args.checkpoint or args.model
    if args.format == "json":
        print(json.dumps({"model": model, "task": args.task, "episodes_per_seed": episodes, "budget": budget,
                          "online_success_per_seed": {str(k): v for k, v in per_seed.items()},
                          "online_success_mean": metric.value, "online_success_std": attrs["online_success_std"],
                          "n": metric.n, "unit": "percent"}))
        return 0
    how = ("model-free reference" if spec["kind"] == "reference"
           else f"CEM {cem.samples} x {cem.iterations}, top {cem.elites}")
    print(f"online success of {model} on {args.task} ({episodes} episodes per seed, budget {budget}, "
          f"{how})")
    print(f"{'eval_seed':>9}  {'success %':>9}")
    for seed, value in per_seed.items():
        print(f"{seed:>9}  {value:>9.1f}")
    print(f"{'mean':>9}  {metric.value:>9.1f}  std {attrs['online_success_std']:.1f} over {len(per_seed)} "
          f"seed(s), n = {metric.n}")
    return 0
