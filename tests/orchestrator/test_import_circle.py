"""No import circle inside ``orchestrator``: what a module imports when it is loaded (its top-level
imports, not those inside functions or under ``if TYPE_CHECKING:``) never leads back to it. A circle
works only while one side reads the other's names late, and breaks on the first edit that does not (as
``job_graph`` and ``store`` did for ``STORE_FORMAT``, now in ``store_format``)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import orchestrator

PACKAGE = Path(orchestrator.__file__).parent


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _load_time_imports(statements: list[ast.stmt]) -> list[str]:
    """Modules the statements import when run at module level: ``from A import B`` yields ``A`` and
    ``A.B``; function and class bodies and ``if TYPE_CHECKING:`` blocks are skipped."""
    found = []
    for node in statements:
        if isinstance(node, ast.Import):
            found += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            found += [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        elif isinstance(node, ast.If):
            found += _load_time_imports(node.orelse if _is_type_checking(node.test) else node.body + node.orelse)
        elif isinstance(node, ast.Try):
            found += _load_time_imports(node.body + node.orelse + node.finalbody
                                        + [s for h in node.handlers for s in h.body])
    return found


def import_graph(package_dir: Path) -> dict[str, set[str]]:
    """Module -> the modules of the same package it imports at load time."""
    name = package_dir.name
    modules = {".".join(p.relative_to(package_dir.parent).with_suffix("").parts).removesuffix(".__init__"): p
               for p in package_dir.rglob("*.py")}
    return {m: {i for i in _load_time_imports(ast.parse(p.read_text(), filename=str(p)).body)
                if i in modules and i != m and i.startswith(name + ".")}
            for m, p in modules.items()}


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One path per circle found by a depth-first walk, each from a module back to itself."""
    found, done = [], set()

    def walk(module: str, path: list[str]) -> None:
        for target in sorted(graph.get(module, ())):
            if target in path:
                found.append(path[path.index(target):] + [target])
            elif target not in done:
                walk(target, path + [target])
        done.add(module)

    for module in sorted(graph):
        if module not in done:
            walk(module, [module])
    return found


def test_no_orchestrator_module_imports_itself_back_at_load_time():
    graph = import_graph(PACKAGE)
    assert "orchestrator.store_format" in graph["orchestrator.job_graph"]   # the walk sees real imports
    assert "orchestrator.job_graph" not in graph["orchestrator.store"]
    assert "orchestrator.store" not in graph["orchestrator.job_graph"]
    found = circles(graph)
    assert not found, "import circles:\n" + "\n".join(" -> ".join(c) for c in found)


def test_job_graph_and_store_each_load_without_the_other():
    code = ("import sys, importlib; importlib.import_module(sys.argv[1]); "
            "print(sorted({'orchestrator.job_graph', 'orchestrator.store'} & set(sys.modules)))")
    for module, other in (("orchestrator.job_graph", "orchestrator.store"),
                          ("orchestrator.store", "orchestrator.job_graph")):
        out = subprocess.run([sys.executable, "-c", code, module], capture_output=True, text=True, check=True,
                             cwd=PACKAGE.parent).stdout
        assert other not in out and module in out, (module, out)


def test_the_walk_finds_a_circle_and_skips_type_checking_and_lazy_imports(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.b import X\n")
    (pkg / "b.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.a import Y\n"
                              "def f():\n    import pkg.a\ntry:\n    import pkg.c\nexcept ImportError:\n    pass\n")
    (pkg / "c.py").write_text("import pkg.a\n")
    graph = import_graph(pkg)
    assert graph["pkg.b"] == {"pkg.c"}
    assert circles(graph) == [["pkg.a", "pkg.b", "pkg.c", "pkg.a"]]
