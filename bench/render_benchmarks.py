"""Generate ``docs/benchmarks.md`` from its template, the sections ``bench/sections/*.md.in`` in name
order (one per benchmark), and the benchmark results ``bench/results/*.json``.

The template is the page's prose with every figure a placeholder: ``{{bench_envs.tworoom_steps_per_s}}``
(one figure of one results file) or an expression of figures, ``{{bench_envs.a / bench_envs.b:.1f}}``,
with an optional Python format spec after the last colon. Without one, integers print with thousands
separators and floats to a precision that suits their size (``25,189``, ``72.1``, ``0.94``). Two
generated sections close the page: the figures the cost estimate reads (from ``orchestrator/cost_estimate.py``
``FIGURES``) and where every results file comes from (command, machine, date, commit).

    python bench/render_benchmarks.py           # rewrite docs/benchmarks.md
    python bench/render_benchmarks.py --check   # exit 1 if the page is not what the files give

``tests/bench/test_bench_results.py`` runs the check, so a page that disagrees with its JSON fails the tests.
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from pathlib import Path
from types import SimpleNamespace

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_file import RESULTS, all_results  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SECTIONS = Path(__file__).resolve().parent / "sections"
PAGE = REPO / "docs" / "benchmarks.md"
PLACEHOLDER = re.compile(r"\{\{(.+?)\}\}")
_ALLOWED = (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Name, ast.Attribute, ast.Load, ast.Constant,
            ast.Add, ast.Sub, ast.Mult, ast.Div, ast.USub, ast.Pow, ast.Call)
_FUNCTIONS = {"min": min, "max": max, "abs": abs}


class TemplateError(ValueError):
    pass


def auto_format(value) -> str:
    if isinstance(value, int):
        return f"{value:,}"
    size = abs(value)
    if size >= 100:
        return f"{value:,.0f}"
    if size >= 10:
        return f"{value:.1f}"
    return f"{value:.3g}"


def _split(body: str) -> tuple[str, str | None]:
    """``expr:fmt`` -> (expr, fmt); a colon belongs to the format when what follows has no name in it."""
    head, sep, tail = body.rpartition(":")
    if sep and not re.search(r"[A-Za-z_]\w*\.", tail):
        return head.strip(), tail.strip()
    return body.strip(), None


def evaluate(expr: str, namespace: dict) -> float:
    tree = ast.parse(expr, mode="eval")
    for node in ast.walk(tree):
        if not isinstance(node, _ALLOWED):
            raise TemplateError(f"{{{{{expr}}}}}: {type(node).__name__} is not allowed in a placeholder")
        if isinstance(node, ast.Call) and not (isinstance(node.func, ast.Name) and node.func.id in _FUNCTIONS):
            raise TemplateError(f"{{{{{expr}}}}}: only {sorted(_FUNCTIONS)} may be called")
    try:
        return eval(compile(tree, "<placeholder>", "eval"), {"__builtins__": {}, **_FUNCTIONS}, namespace)
    except AttributeError as e:
        raise TemplateError(f"{{{{{expr}}}}}: {e}") from None
    except NameError as e:
        raise TemplateError(f"{{{{{expr}}}}}: {e} (no bench/results file of that name)") from None


class _Figures(SimpleNamespace):
    def __init__(self, name: str, figures: dict):
        super().__init__(**figures)
        object.__setattr__(self, "_name", name)

    def __getattr__(self, key):   # only for names that are not there
        raise AttributeError(f"bench/results/{self._name}.json has no figure {key!r}")


def fill(template: str, results: dict[str, dict], where: str = "template") -> tuple[str, set[str]]:
    """The template with every placeholder replaced; also the ``file.figure`` names it used."""
    namespace = {name: _Figures(name, data["figures"]) for name, data in results.items()}
    used: set[str] = set()

    def one(m: re.Match) -> str:
        expr, fmt = _split(m.group(1))
        for node in ast.walk(ast.parse(expr, mode="eval")):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
                used.add(f"{node.value.id}.{node.attr}")
        value = evaluate(expr, namespace)
        return auto_format(value) if fmt is None else format(value, fmt)

    lines = []
    for number, line in enumerate(template.split("\n"), 1):
        try:
            lines.append(PLACEHOLDER.sub(one, line))
        except (TemplateError, SyntaxError, ValueError, TypeError) as e:
            raise TemplateError(f"{where}, line {number}: {e}") from None
    return "\n".join(lines), used


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def estimate_section() -> str:
    from orchestrator.cost_estimate import FIGURES   # noqa: PLC0415

    rows = ["## What the cost estimate reads", "",
            "`orchestrator sweep --dry-run` turns a sweep's work into hours with these figures "
            "(`FIGURES` in `orchestrator/cost_estimate.py`); the measured ones are read from the results "
            "files above, so this table and the estimate change when a benchmark is rerun.", "",
            "| figure | value | unit | basis | source |", "|---|---:|---|---|---|"]
    for name, f in FIGURES.items():
        rows.append(f"| `{name}` | {f.value:.4g} | {_cell(f.unit)} | {f.basis} | {_cell(f.source)} |")
    return "\n".join(rows)


def provenance_section(results: dict[str, dict]) -> str:
    rows = ["## Where each figure comes from", "",
            "One JSON file per benchmark run under `bench/results/`; rerunning a benchmark rewrites its file "
            "and `python bench/render_benchmarks.py` this page.", "",
            "| file | command | machine | date | commit | provenance |", "|---|---|---|---|---|---|"]
    for name, data in results.items():
        m = data.get("machine") or {}
        where = ", ".join(str(x) for x in (m.get("cpu"), m.get("isa"), m.get("cores") and f"{m['cores']} cores",
                                              m.get("torch") and f"torch {m['torch']}") if x)
        rows.append(f"| `bench/results/{name}.json` | `{_cell(data['command'])}` | {_cell(where or 'not recorded')} | "
                    f"{data.get('date') or 'not recorded'} | {data.get('commit') or '-'} | "
                    f"{_cell(data.get('provenance', 'run'))} |")
    return "\n".join(rows)


def render_sections(results: dict[str, dict], sections: Path = SECTIONS) -> tuple[str, set[str]]:
    """The sections filled in, in name order, and every ``file.figure`` they use."""
    parts, used = [], set()
    for path in sorted(sections.glob("*.md.in")):
        text, names = fill(path.read_text(), results, f"bench/sections/{path.name}")
        parts.append(text.strip("\n"))
        used |= names
    if not parts:
        raise TemplateError(f"{sections}: no *.md.in sections")
    return "\n\n".join(parts), used


def render(results_dir: Path = RESULTS, sections: Path = SECTIONS) -> str:
    results = all_results(results_dir)
    body, _ = render_sections(results, sections)
    head = ("<!-- generated by `python bench/render_benchmarks.py` from bench/sections/*.md.in and "
            "bench/results/*.json: edit those, not this page -->\n")
    return head + body + "\n\n" + estimate_section() + "\n\n" + provenance_section(results) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--check", action="store_true", help="exit 1 if docs/benchmarks.md differs from its rendering")
    a = p.parse_args(argv)
    try:
        page = render()
    except (TemplateError, FileNotFoundError, KeyError) as e:
        print(f"render_benchmarks: {e}", file=sys.stderr)
        return 2
    if a.check:
        if PAGE.read_text() != page:
            print("docs/benchmarks.md differs from what bench/sections/*.md.in and bench/results/*.json give: "
                  "run python bench/render_benchmarks.py", file=sys.stderr)
            return 1
        return 0
    PAGE.write_text(page)
    print(f"wrote {PAGE.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
