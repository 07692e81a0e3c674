"""``orchestrator query``: rows of the result store, filtered by metric and configuration keys."""

from __future__ import annotations

from orchestrator.commands.sweep import DEFAULT_STORE

_LISTED = 12  # values named in an error before "... (N in all)"


def register(sub) -> None:
    p = sub.add_parser("query", help="rows of the result store (one per job, metric, epoch, eval seed)")
    p.add_argument("--store", default=DEFAULT_STORE)
    p.add_argument("--metric", default=None, help="one metric (default: all)")
    p.add_argument("--where", action="append", default=[], metavar="KEY=VALUE", help="filter (repeatable)")
    p.add_argument("--format", default="table", choices=("table", "json", "csv"))
    p.set_defaults(run=run)


def _listing(values) -> str:
    """``a, b, c`` of the distinct values (missing cells as ``none``), cut after ``_LISTED``."""
    distinct = {v for v in values}
    numbers = sorted(v for v in distinct if isinstance(v, (int, float)) and not isinstance(v, bool))
    names = [*map(str, numbers), *sorted(str(v) for v in distinct - set(numbers) - {None}),
             *(["none"] if None in distinct else [])]
    if not names:
        return "none (the store holds no results yet)"
    shown = ", ".join(names[:_LISTED])
    return shown if len(names) <= _LISTED else f"{shown}, ... ({len(names)} in all)"


def check_metric(frame, metric: str | None, flag: str = "--metric") -> None:
    """Refuse a metric that no row of ``frame`` has (a misspelt name would otherwise be an empty answer)."""
    from dalewm.errors import InputError

    if metric is not None and metric not in set(frame["metric"]):
        raise InputError(flag, metric, f"no such metric in the store; known: {_listing(frame['metric'])}")


def check_sweeps(store, names: list[str] | None, flag: str = "--sweep") -> None:
    """Refuse a sweep name the store does not hold (``report --sweep``, ``compare --sweep``)."""
    from dalewm.errors import InputError

    known = {s["name"] for s in store.sweeps()}
    for name in names or []:
        if name not in known:
            raise InputError(flag, name, f"no such sweep in the store; known: {', '.join(sorted(known)) or 'none'}")


def check_selection(reader, metric: str | None, where: list[str]) -> None:
    """Why a query came back empty, when it is bad input: a metric or a ``--where`` value that no row
    of the store has (each filter alone). A combination of known values that matches nothing is a
    valid, empty answer and passes."""
    from dalewm.errors import InputError
    from orchestrator.query import filter_rows, parse_where

    frame = reader.frame()
    check_metric(frame, metric)
    rows = frame.to_dict("records")
    for key, value in parse_where(where):
        if not filter_rows(rows, None, [(key, value)]):
            raise InputError("--where", f"{key}={value}",
                             f"no result has this {key}; present: {_listing(frame[key])}")


def run(args) -> int:
    from orchestrator import open_store
    from orchestrator.query import format_rows

    reader = open_store(args.store)
    frame = reader.frame(args.metric, where=args.where)
    if frame.empty:
        check_selection(reader, args.metric, args.where)
    print(format_rows(frame.to_dict("records"), args.format))
    return 0
