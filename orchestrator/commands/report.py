"""``orchestrator report --out DIR``: the Markdown report with the paper's tables and PNG figures."""

from __future__ import annotations

from orchestrator.commands.sweep import DEFAULT_STORE


def register(sub) -> None:
    p = sub.add_parser("report", help="write a Markdown report with tables and figures")
    p.add_argument("--store", default=DEFAULT_STORE)
    p.add_argument("--out", required=True)
    p.add_argument("--sweep", action="append", default=None, help="only these sweeps (repeatable)")
    p.set_defaults(run=run)


def run(args) -> int:
    import shutil
    from pathlib import Path

    from dalewm.errors import InputError
    from orchestrator.cli import check_output_dir
    from orchestrator.commands.query import check_sweeps
    from orchestrator.report import write_report
    from orchestrator.store import ResultStore

    store = ResultStore(args.store)
    out = Path(args.out)
    check_output_dir("--out", args.out)  # before the report is computed, not a traceback when it is written
    check_sweeps(store, args.sweep)
    created = not out.exists()
    try:
        path = write_report(store, out, args.sweep)
    except InputError:  # a damaged result found while writing: leave no half-written report behind
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise
    print(path)
    return 0
