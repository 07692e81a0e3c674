"""``orchestrator``: the command line. Bad input is one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from dalewm.errors import InputError
from orchestrator.commands import COMMANDS


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse prints usage plus the error otherwise)
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="orchestrator", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"orchestrator.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"orchestrator.commands.{name}":
                raise
            continue
        module.register(sub)
    return parser


def check_output_dir(flag: str, path) -> None:
    """Refuse an output directory that cannot be created or written, before any work is done (so that
    the error is one line at the start, not a traceback at the end)."""
    from pathlib import Path

    out = Path(path)
    if out.exists() and not out.is_dir():
        raise InputError(flag, str(path), "exists and is not a directory")
    from orchestrator.store import existing_parent

    probe = existing_parent(out)
    if not probe.is_dir():
        raise InputError(flag, str(path), f"cannot be created ({probe} is not a directory)")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise InputError(flag, str(path), f"not writable ({probe} denies writing)")


def _stdout_gone() -> bool:
    """Whether stdout is a pipe whose reader has closed it (poll reports an error on the write end): only
    then is a BrokenPipeError the reader's doing and not a failure of the work (a worker's pipe)."""
    import select

    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(event & select.POLLERR for _, event in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll, or not a real file (a test's capture)
        return False


def _quiet_stdout() -> None:
    """After a reader closed our stdout (``orchestrator query | head -1``): point it at devnull so the
    interpreter's final flush raises nothing (Python docs, signal module, "Note on SIGPIPE")."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


def main(argv: list[str] | None = None) -> int:
    """Run one command. Exit codes: 0 done, 1 the work failed (or a reader closed stdout early),
    2 bad input (one line on stderr), 130 interrupted."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    # Idle OpenMP threads sleep instead of spinning: on a few shared cores a spinning torch pool next to
    # simulators and Ray workers slows model work by an order of magnitude.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    args = build_parser().parse_args(argv)
    try:
        from dalewm import numerics

        numerics.check_setting()
        code = int(args.run(args) or 0)
        sys.stdout.flush()  # a closed pipe shows up here, inside the handler, not at interpreter exit
        return code
    except BrokenPipeError:
        if not _stdout_gone():
            raise
        _quiet_stdout()
        return 1
    except InputError as exc:
        sys.stderr.write(f"orchestrator {args.command}: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write(f"orchestrator {args.command}: interrupted\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
