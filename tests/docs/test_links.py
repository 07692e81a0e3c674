"""The documentation holds together: README.md is the front door (at most 200 lines), every relative
link of README.md and docs/*.md reaches a file that exists, every anchor names a heading of its page (as
GitHub makes heading ids), and every repository path quoted in backticks exists.

Plain text parsing, no Markdown library and no subprocess: a second or less.
"""

from __future__ import annotations

import re
import unicodedata
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
DOCS = REPO / "docs"
README_MAX_LINES = 200

# a repository file quoted in backticks: one of the top-level folders, ending in one of these suffixes
REPO_PATH = re.compile(
    r"(?<![\w./~-])((?:sweeps|bench|tools|dalewm|orchestrator|workers|tests|docs)/[\w./*-]*"
    r"\.(?:py|yaml|yml|md|sh|c))(?![\w/-])")
FENCE = re.compile(r"^\s*(```|~~~)")
HEADING = re.compile(r"^(#{1,6})[ \t]+(.*?)(?:[ \t]+#+)?[ \t]*$")
CODE_SPAN = re.compile(r"(`+)(.+?)(?<!`)\1(?!`)", re.DOTALL)
INLINE_LINK = re.compile(r"!?\[((?:[^\[\]]|\[[^\]]*\])*)\]\(\s*<?([^)\s>]*)>?(?:\s+[\"'(][^)]*)?\)")
REFERENCE_DEF = re.compile(r"^[ ]{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s|$)", re.MULTILINE)
SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:|^//")


def pages() -> list[Path]:
    return [README, *sorted(DOCS.glob("*.md"))]


def rel(path: Path) -> str:
    return path.relative_to(REPO).as_posix()


def split_fences(text: str) -> tuple[list[str], list[str]]:
    """(prose lines, code lines): fenced code blocks go to the second list, blank lines in their place
    in the first (so paragraphs stay apart)."""
    prose, code, fence = [], [], None
    for line in text.split("\n"):
        m = FENCE.match(line)
        if fence is None and m:
            fence = m.group(1)
            prose.append("")
        elif fence is not None:
            if line.strip().startswith(fence) and not line.strip()[len(fence):].strip():
                fence = None
            else:
                code.append(line)
            prose.append("")
        else:
            prose.append(line)
    return prose, code


def paragraphs(prose: list[str]) -> list[str]:
    """Blank-line separated blocks of prose (a code span never crosses one)."""
    return [block for block in re.split(r"\n[ \t]*\n", "\n".join(prose)) if block.strip()]


def slug(heading: str) -> str:
    """GitHub's heading id: the rendered text, lowercased, punctuation other than '-' and '_' dropped,
    each space a '-'."""
    text = CODE_SPAN.sub(lambda m: m.group(2).strip(), heading)
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", text)      # a link's text stays
    text = re.sub(r"<[^>]+>", "", text)                         # HTML tags go
    text = text.strip().lower()
    kept = "".join(ch for ch in text
                   if ch in "-_ " or ch.isalnum() or unicodedata.category(ch).startswith("M"))
    return kept.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """Every heading id of a page, with GitHub's -1, -2 ... for repeated headings."""
    prose, _ = split_fences(path.read_text(encoding="utf-8"))
    seen: dict[str, int] = {}
    ids = set()
    for line in prose:
        m = HEADING.match(line)
        if not m:
            continue
        base = slug(m.group(2))
        n = seen.get(base, 0)
        seen[base] = n + 1
        ids.add(base if n == 0 else f"{base}-{n}")
    return ids


def links(path: Path) -> list[str]:
    """The targets of a page's inline links and reference definitions, outside code."""
    prose, _ = split_fences(path.read_text(encoding="utf-8"))
    targets = []
    for block in paragraphs(prose):
        block = CODE_SPAN.sub(" ", block)
        targets += [m.group(2) for m in INLINE_LINK.finditer(block)]
        targets += [m.group(1) for m in REFERENCE_DEF.finditer(block)]
    return targets


def quoted_paths(path: Path) -> list[str]:
    """Repository paths written in backticks: in inline code spans and in fenced code blocks."""
    prose, code = split_fences(path.read_text(encoding="utf-8"))
    spans = [m.group(2) for block in paragraphs(prose) for m in CODE_SPAN.finditer(block)]
    found = []
    for text in [*spans, *code]:
        found += [m.group(1) for m in REPO_PATH.finditer(text)]
    return found


def link_problems(path: Path) -> list[str]:
    problems = []
    for target in links(path):
        if not target or SCHEME.match(target):
            continue
        file_part, _, anchor = target.partition("#")
        dest = path if not file_part else (path.parent / file_part).resolve()
        where = f"{rel(path)}: link ({target})"
        if file_part and not dest.is_relative_to(REPO):
            problems.append(f"{where} leaves the repository")
            continue
        if not dest.exists():
            problems.append(f"{where}: {file_part} does not exist")
            continue
        if anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            problems.append(f"{where}: {rel(dest)} has no heading with the id '{anchor}'")
    return problems


def path_problems(path: Path) -> list[str]:
    problems = []
    for quoted in quoted_paths(path):
        exists = any(REPO.glob(quoted)) if "*" in quoted else (REPO / quoted).exists()
        if not exists:
            problems.append(f"{rel(path)}: `{quoted}` does not exist in the repository")
    return problems


# --- the helpers themselves ---------------------------------------------------------------------------


@pytest.mark.parametrize("heading, expected", [
    ("Matmul path (`dalewm/numerics.py`)", "matmul-path-dalewmnumericspy"),
    ("The paper's results in one command (`sweeps/paper/`)", "the-papers-results-in-one-command-sweepspaper"),
    ("Result store (Zarr 3)", "result-store-zarr-3"),
    ("Solvers and the goal-head start on the CPU experiments' checkpoints (TwoRoom, then PushT)",
     "solvers-and-the-goal-head-start-on-the-cpu-experiments-checkpoints-tworoom-then-pusht"),
    ("A `snake_case` name, [linked](x.md) & more", "a-snake_case-name-linked--more"),
])
def test_slug_is_githubs(heading, expected):
    assert slug(heading) == expected


def test_repeated_headings_get_numbered_ids(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("# Top\n\n## Notes\n\ntext\n\n## Notes\n\n```\n## Notes\n```\n\n### Notes\n")
    assert anchors(page) == {"top", "notes", "notes-1", "notes-2"}


def test_checks_catch_broken_links_and_paths(tmp_path, monkeypatch):
    """The checks fail on a missing file, a missing anchor and a missing quoted path, and pass on sound
    ones (a page outside the repository stands in for README.md)."""
    monkeypatch.setitem(globals(), "REPO", tmp_path)
    (tmp_path / "docs").mkdir()
    (tmp_path / "sweeps").mkdir()
    (tmp_path / "sweeps" / "smoke.yaml").write_text("name: smoke\n")
    (tmp_path / "docs" / "a.md").write_text("# A page\n\n## Two words\n")
    good = tmp_path / "README.md"
    good.write_text("[a](docs/a.md#two-words) [top](#readme) [web](https://example.org)\n"
                    "`sweeps/smoke.yaml` and `sweeps/*.yaml`\n\n# README\n")
    assert link_problems(good) == [] and path_problems(good) == []
    bad = tmp_path / "BAD.md"
    bad.write_text("[gone](docs/b.md) [no heading](docs/a.md#three-words) [here](#nowhere)\n"
                   "`sweeps/missing.yaml`, `python tools/none.py`\n\n```\nbash bench/absent.sh\n```\n")
    assert len(link_problems(bad)) == 3
    assert len(path_problems(bad)) == 3


# --- the repository's documentation -------------------------------------------------------------------


def test_readme_is_the_front_door():
    lines = README.read_text(encoding="utf-8").count("\n")
    assert lines <= README_MAX_LINES, (
        f"README.md has {lines} lines, at most {README_MAX_LINES}: move reference, figures and results "
        "into docs/")


def test_readme_links_every_docs_page():
    linked = {(README.parent / t.partition("#")[0]).resolve() for t in links(README) if not SCHEME.match(t)}
    missing = [rel(p) for p in sorted(DOCS.glob("*.md")) if p.resolve() not in linked]
    assert DOCS.is_dir() and not missing, f"README.md links no docs page {missing}"


@pytest.mark.parametrize("page", pages(), ids=rel)
def test_relative_links_and_anchors_resolve(page):
    problems = link_problems(page)
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("page", pages(), ids=rel)
def test_quoted_repository_paths_exist(page):
    problems = path_problems(page)
    assert not problems, "\n".join(problems)
