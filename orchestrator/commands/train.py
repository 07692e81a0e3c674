"""``orchestrator train``: one training job in this process (no Ray), with a progress bar and one
summary line per epoch.

Exit codes: 0 done; 1 the run failed while training (a NaN or Inf loss: the message names the step and
the loss term; the job ran and failed, it is not bad input); 2 bad input (unknown variant or preset, a
negative weight, a dataset missing an array or of the wrong resolution, a checkpoint that does not
match the model, an ``--out`` that cannot be created or written), printed as one line by orchestrator.cli.
"""

from __future__ import annotations

import sys

_RENAME = {"num_workers": "--workers"}
_OBJECTIVE = "objective_"   # namespace prefix of the objective's flags (--variant, --beta, ...)


def register(sub) -> None:
    from dalewm.model.objective import Objective
    from dalewm.training.config import TrainConfig
    from orchestrator.commands.config_flags import add_config_flags

    p = sub.add_parser("train", help="train one world-model variant on one dataset",
                       description="Flags are the fields of dalewm.training.config.TrainConfig, and those of its "
                                   "objective (dalewm.model.objective.Objective): a weight not given is the "
                                   "variant's default.")
    add_config_flags(p, TrainConfig, rename=_RENAME, required=("dataset", "out"))
    add_config_flags(p.add_argument_group("objective (the variant and its loss weights)"), Objective,
                     prefix=_OBJECTIVE, required=("variant",))
    p.set_defaults(run=run)


def objective_from_args(args):
    """The Objective of ``--variant`` with the weights given as flags, the variant's defaults for the rest."""
    from dalewm.errors import InputError
    from dalewm.model.objective import VARIANT_NAMES, Objective
    from orchestrator.commands.config_flags import config_from_flags

    variant = getattr(args, _OBJECTIVE + "variant")
    if variant not in VARIANT_NAMES:
        raise InputError("--variant", variant, f"unknown variant; known: {', '.join(VARIANT_NAMES)}")
    defaults = {k: v for k, v in Objective.of(variant).weights.items() if getattr(args, _OBJECTIVE + k) is None}
    return config_from_flags(args, Objective, prefix=_OBJECTIVE, **defaults)


def config_from_args(args):
    """The TrainConfig of the command line (a progress bar unless --no-progress); an invalid field is
    reported under its flag."""
    from dalewm.training.config import TrainConfig
    from orchestrator.commands.config_flags import config_from_flags

    progress = {} if args.progress is not None else {"progress": True}
    return config_from_flags(args, TrainConfig, rename=_RENAME, objective=objective_from_args(args), **progress)


def summary_line(row: dict) -> str:
    losses = " ".join(f"{k}={row[k]:.4g}" for k in row if k.startswith("loss_") or k == "val_loss_pred")
    return f"epoch {row['epoch']}: {losses} | {row['steps']} steps, {row['clips_per_second']:.1f} clips/s"


def run(args) -> int:
    from dalewm.train import NonFiniteLossError, fit
    from orchestrator.cli import check_output_dir

    cfg = config_from_args(args)
    check_output_dir("--out", cfg.out)  # before the dataset is read, not a traceback when out is created

    def on_epoch(row: dict) -> None:
        print(summary_line(row), flush=True)

    try:
        result = fit(cfg, on_epoch=on_epoch)
    except NonFiniteLossError as exc:
        sys.stderr.write(f"orchestrator train: error: {exc}\n")
        return 1
    print(f"trained {cfg.objective.label} ({cfg.preset}) for {len(result.checkpoints)} epoch(s), {result.total_steps} steps, "
          f"{result.clips_per_second:.1f} clips/s; checkpoints in {result.out}")
    return 0
