"""Every ``orchestrator`` command the README and docs/ show exists: its ``--help`` runs and exits 0.

A renamed or removed subcommand leaves the pages that teach it wrong; this finds each one named in a
code block or a code span (``orchestrator query ...``) and asks the CLI for its help, in process.
"""

from __future__ import annotations

import re

import pytest

from orchestrator.cli import main
from tests.docs.test_links import CODE_SPAN, pages, rel, split_fences

COMMAND = re.compile(r"(?:^|[\s`(|;&])(?:\.venv/bin/)?orchestrator[ \t]+([a-z][a-z-]*)")


def shown_commands() -> dict[str, list[str]]:
    """subcommand -> the pages that show it."""
    out: dict[str, list[str]] = {}
    for page in pages():
        prose, code = split_fences(page.read_text(encoding="utf-8"))
        spans = [m.group(2) for m in CODE_SPAN.finditer("\n".join(prose))]
        for text in [*code, *spans]:
            for m in COMMAND.finditer(text):
                out.setdefault(m.group(1), [])
                if rel(page) not in out[m.group(1)]:
                    out[m.group(1)].append(rel(page))
    return out


def test_the_pages_show_the_main_commands():
    assert {"sweep", "status", "query", "compare", "report", "evaluate", "diagnose"} <= set(shown_commands())


@pytest.mark.parametrize("command", sorted(shown_commands()))
def test_every_command_shown_has_a_working_help(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--help"])
    assert exit_info.value.code == 0, f"`orchestrator {command} --help` failed; shown in {shown_commands()[command]}"
    assert f"orchestrator {command}" in capsys.readouterr().out
