"""``orchestrator query``: rows of the result store, filtered by metric and configuration keys."""

from __future__ import annotations

from orchestrator.commands.sweep import DEFAULT_STORE


def register(sub) -> None:
    p = sub.add_parser("query", help="rows of the result store (one per job, metric, epoch, eval seed)")
    p.add_argument("--store", default=DEFAULT_STORE)
    p.add_argument("--metric", default=None, help="one metric (default: all)")
    p.add_argument("--where", action="append", default=[], metavar="KEY=VALUE", help="filter (repeatable)")
    p.add_argument("--format", default="table", choices=("table", "json", "csv"))
    p.set_defaults(run=run)


def run(args) -> int:
    from orchestrator.query import format_rows
    from orchestrator.results_frame import open_store

    frame = open_store(args.store).frame(args.metric, where=args.where)
    print(format_rows(frame.to_dict("records"), args.format))
    return 0
