"""A Markdown table as report lines: the one table format every report section writes."""

from __future__ import annotations


def markdown_table(header: list[str], rows: list[list[str]]) -> list[str]:
    """Header, rule and rows, then a blank line; nothing for no rows."""
    if not rows:
        return []
    return ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|",
            *("| " + " | ".join(r) + " |" for r in rows), ""]
