"""``orchestrator compare --baseline V``: paired statistics of every variant against the baseline.

With two or more training seeds the primary test is across seeds (per-seed means paired by seed, cluster
bootstrap CI over training seed and trajectory); with one it is per unit and says that it covers
evaluation variation only. Holm's correction runs across the whole printed table.
"""

from __future__ import annotations

from orchestrator.commands.sweep import DEFAULT_STORE


def register(sub) -> None:
    p = sub.add_parser("compare", help="paired tests of every variant against a baseline variant "
                                       "(across training seeds when there are several; Holm across the table)")
    p.add_argument("--store", default=DEFAULT_STORE)
    p.add_argument("--baseline", required=True)
    p.add_argument("--metric", default=None)
    p.add_argument("--format", default="table", choices=("table", "json", "csv"))
    p.set_defaults(run=run)


def run(args) -> int:
    from dalewm.errors import InputError
    from orchestrator import open_store
    from orchestrator.commands.query import check_metric
    from orchestrator.query import arm_values, compare, format_compare
    from orchestrator.store import ResultStore
    from orchestrator.sweep import VARIANT_WEIGHTS

    if args.baseline not in VARIANT_WEIGHTS:
        raise InputError("--baseline", args.baseline, f"unknown variant; known: {', '.join(VARIANT_WEIGHTS)}")
    store = ResultStore(args.store)
    present = sorted({arm.variant for arm in arm_values(store).values()})
    if args.baseline not in present:  # a valid name with no results would give a table of "no results"
        raise InputError("--baseline", args.baseline,
                         f"no results of this variant in the store; variants there: {', '.join(present) or 'none'}")
    rows = compare(store, args.baseline, args.metric)
    if not rows and args.metric is not None:
        frame = open_store(args.store).frame()
        check_metric(frame[frame["train_seed"].notna()], args.metric)  # only trained arms are compared
    print(format_compare(rows, args.format))
    return 0
