"""The layering rule inside ``dalewm``: the model layer imports nothing from the layers built on it.

``dalewm.model`` is read by planning, diagnostics and training; an import the other way round (even a
lazy one inside a function) would make the model depend on them, so every ``import`` statement of
every module under ``dalewm/model`` is checked, wherever it sits in the file.
"""

from __future__ import annotations

import ast
from pathlib import Path

import dalewm

PACKAGE = Path(dalewm.__file__).parent
FORBIDDEN = ("dalewm.planning", "dalewm.diagnostics", "dalewm.training")


def _imported_modules(path: Path, package_dir: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) for every import statement in the file, in line order; ``from A
    import B`` yields both ``A`` and ``A.B`` (B may be a submodule, as in ``from dalewm import planning``)."""
    package = ".".join(path.relative_to(package_dir.parent).with_suffix("").parts[:-1])
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[:len(parts) - node.level + 1] + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            found.append((node.lineno, base))
            found += [(node.lineno, f"{base}.{alias.name}") for alias in node.names]
    return sorted(found, key=lambda item: item[0])


def _violations(path: Path, package_dir: Path = PACKAGE) -> list[str]:
    return [f"{path.relative_to(package_dir.parent)}:{line} imports {name}"
            for line, name in _imported_modules(path, package_dir)
            if any(name == f or name.startswith(f + ".") for f in FORBIDDEN)]


def test_no_module_of_dalewm_model_imports_planning_diagnostics_or_training():
    files = sorted((PACKAGE / "model").rglob("*.py"))
    assert len(files) > 5  # the check really looked at the model layer
    bad = [v for f in files for v in _violations(f)]
    assert not bad, "dalewm.model must not import the layers above it:\n" + "\n".join(bad)


def test_the_check_sees_absolute_relative_and_lazy_imports(tmp_path):
    fake = tmp_path / "dalewm"
    (fake / "model").mkdir(parents=True)
    source = ("import numpy\nfrom dalewm.model.vit import ViT\nfrom .. import planning\n"
              "def f():\n    from dalewm.training.module import WorldModelModule\n"
              "import dalewm.diagnostics.pairs as pairs\nfrom ..observations import Observations\n")
    (fake / "model" / "m.py").write_text(source)
    assert [v.split(" imports ")[1] for v in _violations(fake / "model" / "m.py", fake)] == [
        "dalewm.planning", "dalewm.training.module", "dalewm.training.module.WorldModelModule",
        "dalewm.diagnostics.pairs"]
