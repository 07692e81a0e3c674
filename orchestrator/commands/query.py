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
    from orchestrator.query import filter_rows, format_rows, load_rows, parse_where
    from orchestrator.store import ResultStore

    where = parse_where(args.where)
    rows = filter_rows(load_rows(ResultStore(args.store)), args.metric, where)
    print(format_rows(rows, args.format))
    return 0
