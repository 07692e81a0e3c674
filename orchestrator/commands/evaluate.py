"""``orchestrator evaluate``: online MPC success of one model on a dataset's held-out episodes.

``--model oracle|greedy|random`` evaluates a reference instead of a checkpoint on the same episodes:
the simulator as world model under the same CEM, or a model-free controller
(``dalewm.planning.references``; no model server, the CEM options do not apply).

``--goal-start`` (``SolverSettings.goal_start``) starts every plan from the checkpoint's goal-action
head; a checkpoint without one (LeWM, no_sigreg, inverse_only), the oracle and the model-free
references are refused before anything runs.

Prints the success rate per evaluation seed and the mean and std over seeds (percent; std with
ddof 1 over seeds), with a progress bar over episodes on stderr. Every input is checked before Ray
starts: a bad one is one line and exit code 2.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

from dalewm.envs.real_costs import REAL_COST_NAMES
from dalewm.errors import InputError
from dalewm.planning.references import CONTROLLERS, REFERENCES


_RENAME = {"seeds": "--eval-seeds"}


@dataclass(frozen=True)
class Controller:
    """A model-free reference (``greedy``, ``random``; ``dalewm.planning.references.CONTROLLERS``): what is
    evaluated instead of a model spec, as nothing plans and no model server runs. A checkpoint and the
    oracle are model specs (``dalewm.planning.model_spec``)."""

    name: str


def register(sub) -> None:
    from dalewm.planning.evaluation import EvaluationConfig
    from orchestrator.commands.config_flags import add_config_flags, add_solver_flags

    p = sub.add_parser("evaluate", help="online MPC evaluation of a checkpoint (or a reference)",
                       description="Evaluation flags are the fields of dalewm.planning.evaluation.EvaluationConfig "
                                   "and of the chosen solver's config (dalewm.planning.solver_configs).")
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
    add_solver_flags(p, _solver_configs(), prefix="solver_")
    p.add_argument("--workers", type=int, default=2, help="simulation workers (default 2)")
    p.add_argument("--split-seed", type=int, default=0, help="seed of the train/val split (default 0)")
    p.add_argument("--format", choices=["table", "json"], default="table")
    p.set_defaults(run=run)


def _solver_configs() -> dict[str, type]:
    from dalewm.planning.solvers import configs

    return configs()


def evaluation_config(args):
    """The EvaluationConfig of the flags; without --elites, the elites of a solver that has them are at
    most what --samples allows (iCEM keeps its population at least twice its elites)."""
    from dalewm.planning.evaluation import EvaluationConfig
    from orchestrator.commands.config_flags import config_from_flags, solver_from_flags

    configs = _solver_configs()
    config = configs.get(args.solver)
    clamp = {}
    if config is not None and "elites" in config.model_fields and args.solver_elites is None \
            and args.solver_samples is not None:
        most = args.solver_samples // 2 if args.solver == "icem" else args.solver_samples
        clamp["elites"] = max(2, min(config.model_fields["elites"].default, most))
    solver = solver_from_flags(args, configs, prefix="solver_", **clamp)
    return config_from_flags(args, EvaluationConfig, rename=_RENAME, solver=solver)


def validate(args):
    """(model spec or Controller, EvaluationConfig) for valid arguments; InputError for the first bad one."""
    from dalewm.data.dataset import open_dataset, split_episodes
    from dalewm.envs import TASK_NAMES
    from dalewm.planning.model_spec import model_info
    from dalewm.planning.solvers import needs_gradient
    from workers.evaluation import check_compatible

    if args.task not in TASK_NAMES:
        raise InputError("--task", args.task, f"unknown task; known: {', '.join(TASK_NAMES)}")
    if args.workers < 1:
        raise InputError("--workers", str(args.workers), "must be at least 1")
    evaluation = evaluation_config(args)
    ds = open_dataset(args.dataset)
    if ds.task != args.task:
        raise InputError("--dataset", args.dataset, f"is a {ds.task} dataset, not {args.task}")
    if args.model in CONTROLLERS:
        if getattr(args, "oracle_cost", None) is not None:
            raise InputError("--oracle-cost", args.oracle_cost, "applies to --model oracle only")
        spec = Controller(args.model)
        _check_goal_start(evaluation, spec)
        _check_episodes(args, ds, split_episodes(ds.num_episodes, seed=args.split_seed))
        return spec, evaluation
    if args.checkpoint is not None:
        if not Path(args.checkpoint).is_file():
            raise InputError("--checkpoint", args.checkpoint, "no such file")
        spec = {"kind": "checkpoint", "path": str(Path(args.checkpoint).resolve())}
        where = "--checkpoint"
    else:
        spec = {"kind": "oracle", "task": args.task, "dataset": str(Path(args.dataset).resolve()),
                "split_seed": args.split_seed}
        where = "--model"
        if needs_gradient(evaluation.solver):
            raise InputError("--solver", evaluation.solver.kind, "needs a differentiable model; the oracle plans on "
                                                                 "the simulator (use cem, icem or mppi)")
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
    _check_goal_start(evaluation, spec)
    _check_episodes(args, ds, split)
    return spec, evaluation


def _check_goal_start(evaluation, spec: dict | Controller) -> None:
    """An InputError when a goal-head start asks a model for the goal-action head it does not have."""
    if not evaluation.solver.goal_start:
        return
    need = "a goal-head start needs a dalewm or all_heads checkpoint"
    if isinstance(spec, Controller):
        raise InputError("--goal-start", "", f"the {spec.name} reference has no goal-action head; {need}")
    if spec["kind"] == "oracle":
        raise InputError("--goal-start", "", f"the oracle plans on the simulator, which has no goal-action head; "
                                             f"{need}")
    from dalewm.model.checkpoint import load_checkpoint
    from dalewm.planning.model_cost import GOAL_HEAD

    ckpt = load_checkpoint(spec["path"])
    if GOAL_HEAD not in ckpt.objective.active_heads():
        raise InputError("--goal-start", "", f"the checkpoint is a {ckpt.objective.label} model without a "
                                             f"goal-action head; {need}")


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
    solver, budget, episodes, seeds = evaluation.solver, evaluation.budget, evaluation.episodes, evaluation.seeds
    init_ray(num_cpus=args.workers)
    total = episodes * len(seeds)
    with tqdm(total=total, desc=f"evaluate {args.task}", unit="ep", file=sys.stderr) as bar:
        def progress(done, _total):
            bar.update(done - bar.n)

        if isinstance(spec, Controller):
            result = evaluate_reference(spec.name, args.dataset, seeds, episodes, args.workers,
                                        progress=progress, split_seed=args.split_seed, budget=budget)
        else:
            result = evaluate(spec, args.dataset, seeds, episodes, args.workers, solver, progress=progress,
                              warm_start=evaluation.warm_start, split_seed=args.split_seed, budget=budget,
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
    how = ("model-free reference" if isinstance(spec, Controller)
           else f"{solver.kind} scoring {solver.candidates_per_plan} candidates per plan"
           + (", warm-started" if evaluation.warm_start else "")
           + (", goal-head start" if solver.goal_start else ""))
    print(f"online success of {model} on {args.task} ({episodes} episodes per seed, budget {budget}, "
          f"{how})")
    print(f"{'eval_seed':>9}  {'success %':>9}")
    for seed, value in per_seed.items():
        print(f"{seed:>9}  {value:>9.1f}")
    print(f"{'mean':>9}  {metric.value:>9.1f}  std {attrs['online_success_std']:.1f} over {len(per_seed)} "
          f"seed(s), n = {metric.n}")
    return 0
