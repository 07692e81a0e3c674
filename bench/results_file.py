"""One JSON file per benchmark run under ``bench/results/``: the figures it measured, the command, the
machine and the date.

These files are the one source of every benchmark figure: ``docs/benchmarks.md`` is generated from them
(``python bench/render_benchmarks.py``) and the cost estimate (``orchestrator/cost_estimate.py``) reads
its measured rates from them. A benchmark calls :func:`write_results` at its end; rerunning it on another
machine rewrites its file, and the page and the estimate follow after ``render_benchmarks.py``.

A file::

    {"benchmark": "bench_envs", "command": "python bench/bench_envs.py", "date": "2026-12-22",
     "machine": {"cpu": "AMD EPYC ...", "isa": "avx2", "cores": 2, "python": "3.11.7", "torch": "2.13.0"},
     "commit": "e55178b", "provenance": "run",
     "figures": {"pusht_physics_steps_per_s_expert": 25189.3, ...}}

Figure names are Python identifiers (the page's template reads them as ``{{bench_envs.NAME}}``);
values are numbers. ``provenance`` is ``run`` for a file a benchmark wrote, or the sentence that says
where figures recorded before these files existed came from.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import platform
import re
import subprocess
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cpu_isa() -> str:
    """The widest x86 vector extension the CPU reports (what decides the matmul path), or the machine."""
    try:
        flags = next((ln for ln in Path("/proc/cpuinfo").read_text().splitlines() if ln.startswith("flags")), "")
    except OSError:
        flags = ""
    words = set(flags.split())
    if "avx512f" in words:
        return "avx512"
    if "avx2" in words:
        return "avx2"
    return platform.machine()


def machine() -> dict:
    try:
        import torch  # noqa: PLC0415  (optional: a benchmark without torch still records its machine)
        torch_version = torch.__version__
    except ImportError:
        torch_version = None
    return {"cpu": cpu_model(), "isa": cpu_isa(), "cores": os.cpu_count(),
            "python": platform.python_version(), "torch": torch_version, "system": platform.system()}


def _commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=RESULTS.parent, capture_output=True,
                             text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def check_figures(figures: dict) -> dict:
    for key, value in figures.items():
        if not NAME.match(key):
            raise ValueError(f"figure name {key!r} is not an identifier")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"figure {key!r} is {value!r}, not a finite number")
    return figures


def write_results(benchmark: str, figures: dict, *, path: str | Path | None = None,
                  argv: list[str] | None = None) -> Path:
    """Write ``bench/results/<benchmark>.json`` (or ``path``) atomically and say where."""
    if not NAME.match(benchmark):
        raise ValueError(f"benchmark name {benchmark!r} is not an identifier")
    argv = sys.argv if argv is None else argv
    script = Path(argv[0]).name if argv else f"{benchmark}.py"
    payload = {
        "benchmark": benchmark,
        "command": " ".join(["python", f"bench/{script}", *argv[1:]]),
        "date": datetime.date.today().isoformat(),
        "machine": machine(),
        "commit": _commit(),
        "provenance": "run",
        "figures": check_figures(dict(figures)),
    }
    out = Path(path) if path is not None else RESULTS / f"{benchmark}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=1) + "\n")
    os.replace(tmp, out)
    print(f"figures written to {out}")
    return out


def read_results(name: str, results: Path = RESULTS) -> dict:
    path = results / f"{name}.json"
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such benchmark results file (run the benchmark that writes it)") from None
    check_figures(data["figures"])
    return data


def all_results(results: Path = RESULTS) -> dict[str, dict]:
    return {p.stem: read_results(p.stem, results) for p in sorted(results.glob("*.json"))}


def add_results_argument(parser) -> None:
    """``--results PATH``: where the figures go (default ``bench/results/<benchmark>.json``)."""
    parser.add_argument("--results", default=None, metavar="PATH",
                        help="the JSON file the figures are written to (default: bench/results/<benchmark>.json, "
                             "the file docs/benchmarks.md and the cost estimate read)")
