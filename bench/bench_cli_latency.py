"""CPU seconds of the interactive commands (``--help``, ``status``, ``query``, ``compare``) on a store of about
a thousand jobs, each in a fresh interpreter, against the interpreter's own start-up as the baseline.

The store is the synthetic one of the query and report tests (``tests/orchestrator/synthetic.py``), widened to
6 arms x 4 training seeds x 20 checkpoints: 989 done jobs, every evaluate and diagnose job with its stages.
Building it takes a few minutes; ``--store DIR`` keeps it for the next run. Best of ``--repeats`` per command,
in CPU seconds of the child (user + system), which other load on the machine moves less than wall time.

Run: ``python bench/bench_cli_latency.py --store runs/cli_store``; it writes ``bench/results/bench_cli_latency.json``
(each command's CPU seconds and the store's job count).
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
from results_file import add_results_argument, write_results  # noqa: E402


def build(store: Path, epochs: int) -> None:
    from tests.orchestrator.synthetic import SWEEP, fill

    sweep = dict(SWEEP, name="big", variants={"lewm": {}, "dalewm": {"beta": [0.01, 0.03, 0.1, 0.3, 1.0]}},
                 train={"seeds": [0, 1, 2, 3], "epochs": epochs, "checkpoints": "all"})
    fill(store, sweep=sweep)


def cpu_seconds(argv: list[str]) -> tuple[float, float]:
    """(CPU seconds, wall seconds) of one child process running ``argv``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(argv, cwd=str(ROOT), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime, wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", default=None, help="store directory (built there when it holds none)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=20, help="checkpoints per training of a store built here "
                                                            "(20: 989 jobs)")
    add_results_argument(ap)
    args = ap.parse_args()
    store = Path(args.store) if args.store else Path(os.environ.get("TMPDIR", "/tmp")) / "bench_cli_store"
    if not (store / "zarr.json").exists():
        t = time.perf_counter()
        build(store, args.epochs)
        print(f"built {store} in {time.perf_counter() - t:.0f} s", flush=True)
    cli = [sys.executable, "-m", "orchestrator.cli"]
    # (figure name, label, command)
    commands = [("python_pass", "python -c pass (baseline)", [sys.executable, "-c", "pass"]),
                ("help", "orchestrator --help", [*cli, "--help"]),
                ("status", "orchestrator status", [*cli, "status", "--store", str(store)]),
                ("query", "orchestrator query --metric online_success", [*cli, "query", "--store", str(store),
                                                                         "--metric", "online_success"]),
                ("compare", "orchestrator compare --metric online_success",
                 [*cli, "compare", "--store", str(store), "--baseline", "lewm", "--metric", "online_success"])]
    jobs = sum(1 for _ in (store / "jobs").iterdir())
    print(f"{jobs} jobs in the store; best of {args.repeats} per command")
    print(f"{'command':48s} {'CPU s':>7s} {'wall s':>7s}")
    figures = {"store_jobs": jobs}
    for key, label, argv in commands:
        runs = [cpu_seconds(argv) for _ in range(args.repeats)]
        cpu, wall = min(runs)
        figures[f"{key}_cpu_s"] = cpu
        print(f"{label:48s} {cpu:7.2f} {wall:7.2f}", flush=True)
    write_results("bench_cli_latency", figures, path=args.results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
