"""``orchestrator train``: one training job in this process (no Ray), with a progress bar and one
summary line per epoch.

Exit codes: 0 done; 1 the run failed while training (a NaN or Inf loss: the message names the step and
the loss term; the job ran and failed, it is not bad input); 2 bad input (unknown variant or preset, a
negative weight, a dataset missing an array or of the wrong resolution, a checkpoint that does not
match the model), printed as one line by orchestrator.cli.
"""

from __future__ import annotations

import sys

from dalewm.errors import InputError


def register(sub) -> None:
    p = sub.add_parser("train", help="train one world-model variant on one dataset")
    p.add_argument("--dataset", required=True, help="dataset directory (orchestrator collect)")
    p.add_argument("--variant", required=True, help="lewm | no_sigreg | inverse_only | all_heads | dalewm")
    p.add_argument("--out", required=True, help="output directory for checkpoints, losses.csv, train_result.json")
    p.add_argument("--alpha", type=float, default=None, help="inverse-head weight (default: the variant's)")
    p.add_argument("--beta", type=float, default=None, help="goal-action-head weight (default: the variant's)")
    p.add_argument("--lambda-sig", type=float, default=None, help="SIGReg weight (default: the variant's)")
    p.add_argument("--preset", default="small", help="paper | small | tiny (default small)")
    p.add_argument("--epochs", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lr", type=float, default=None, help="peak learning rate (default: the preset's)")
    p.add_argument("--batch-size", type=int, default=None, help="clips per step (default: the preset's)")
    p.add_argument("--max-steps-per-epoch", type=int, default=None)
    p.add_argument("--max-val-steps", type=int, default=None, help="validation batches per epoch (0: none)")
    p.add_argument("--schedule-epochs", type=int, default=None, help="schedule length in epochs (default --epochs)")
    p.add_argument("--split-seed", type=int, default=0)
    p.add_argument("--device", default="auto", help="auto | cpu | cuda")
    p.add_argument("--precision", default="auto", help="auto | 32 | bf16-mixed")
    p.add_argument("--workers", type=int, default=0, help="DataLoader worker processes")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--init-from", default=None, help="checkpoint whose weights initialise the model")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier run in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


_FLAGS = {"num_workers": "--workers"}


def config_from_args(args):
    """The TrainConfig of the command line; an invalid field is reported under its flag."""
    from dalewm.training.config import TrainConfig

    fields = dict(dataset=args.dataset, out=args.out, variant=args.variant, alpha=args.alpha, beta=args.beta,
                  lambda_sig=args.lambda_sig, preset=args.preset, epochs=args.epochs, seed=args.seed, lr=args.lr,
                  batch_size=args.batch_size, max_steps_per_epoch=args.max_steps_per_epoch,
                  max_val_steps=args.max_val_steps, schedule_epochs=args.schedule_epochs, split_seed=args.split_seed,
                  device=args.device, precision=args.precision, num_workers=args.workers, threads=args.threads,
                  progress=not args.no_progress, overwrite=args.overwrite, init_from=args.init_from)
    try:
        return TrainConfig(**fields)
    except InputError as exc:
        flag = _FLAGS.get(exc.field, "--" + exc.field.replace("_", "-"))
        value = fields.get(exc.field)
        raise InputError(flag, "" if value is None else str(value), exc.reason) from exc


def summary_line(row: dict) -> str:
    losses = " ".join(f"{k}={row[k]:.4g}" for k in row if k.startswith("loss_") or k == "val_loss_pred")
    return f"epoch {row['epoch']}: {losses} | {row['steps']} steps, {row['clips_per_second']:.1f} clips/s"


def run(args) -> int:
    from dalewm.train import NonFiniteLossError, fit

    cfg = config_from_args(args)

    def on_epoch(row: dict) -> None:
        print(summary_line(row), flush=True)

    try:
        result = fit(cfg, on_epoch=on_epoch)
    except NonFiniteLossError as exc:
        sys.stderr.write(f"orchestrator train: error: {exc}\n")
        return 1
    print(f"trained {cfg.variant} ({cfg.preset}) for {len(result.checkpoints)} epoch(s), {result.total_steps} steps, "
          f"{result.clips_per_second:.1f} clips/s; checkpoints in {result.out}")
    return 0
