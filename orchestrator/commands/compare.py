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
    from orchestrator.query import compare, format_compare
    from orchestrator.store import ResultStore
    from orchestrator.sweep import VARIANT_WEIGHTS

    if args.baseline not in VARIANT_WEIGHTS:
        raise InputError("--baseline", args.baseline, f"unknown variant; known: {', '.join(VARIANT_WEIGHTS)}")
    print(format_compare(compare(ResultStore(args.store), args.baseline, args.metric), args.format))
    return 0
