"""The code version recorded in every dataset, checkpoint and result, so numbers can be traced to code."""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path

from dalewm import __version__

_REPO = Path(__file__).resolve().parent.parent


@functools.lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The checkout's commit (with a ``-dirty`` suffix for uncommitted changes), or None outside git."""
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=_REPO, capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=_REPO, capture_output=True, text=True, timeout=5, check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("-dirty" if dirty else "") if commit else None


def code_version() -> str:
    """``<package version>+g<commit>`` inside a git checkout, else the package version."""
    commit = git_commit()
    return f"{__version__}+g{commit[:12]}{'-dirty' if commit.endswith('-dirty') else ''}" if commit else __version__
