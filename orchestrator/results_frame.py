"""The Python read path: a result store as a pandas DataFrame, for notebooks and for ``orchestrator query``.

``open_store(path).frame(**where)`` has one row per (job, stage metric, epoch, evaluation seed) with the
columns of ``orchestrator.query.COLUMNS`` (the sweep, the task, the arm as values: variant and one column
per loss weight of the training objective (``orchestrator.read_model``), the training seed, the epoch, the
solver, the evaluation seed, the metric, its real cost, value and n), the same rows ``orchestrator query
--format csv`` prints. Missing values (a reference has no training
seed, a per-seed row no undefined count) are ``None``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from orchestrator.query import (COLUMNS, COMPARE_COLUMNS, compare, compare_solvers, filter_rows, load_rows,
                                parse_where, unit_rows)
from orchestrator.store import ResultStore


class StoreReader:
    """A result store opened for reading (never written)."""

    def __init__(self, path: str | Path):
        self.store = ResultStore(path)

    def frame(self, metric: str | None = None, where: Sequence[str] = (), units: bool = False,
              **columns) -> pd.DataFrame:
        """The store's rows, optionally one ``metric`` and filters: ``column=value`` keywords
        (``real_cost="pose"``, ``variant="dalewm"``, ``epoch=2``; None selects missing cells) and
        ``where``, the CLI's ``KEY=VALUE`` strings. ``units=True``: one row per unit instead (episode,
        pair, or training seed for a scalar), with a ``unit`` column naming it: the rows
        ``compare`` and ``report`` pair on (``orchestrator.query.unit_rows``)."""
        filters = parse_where([*where, *(f"{k}={'' if v is None else v}" for k, v in columns.items())])
        rows = filter_rows(list(unit_rows(self.store, metric)) if units else load_rows(self.store), metric, filters)
        names = [*COLUMNS, "unit"] if units else list(COLUMNS)
        frame = pd.DataFrame([[r.get(c) for c in names] for r in rows], columns=names, dtype=object)
        return frame.where(frame.notna(), None)


    def compare(self, baseline: str | None = None, metric: str | None = None, *,
                baseline_solver: str | None = None, sweeps: list[str] | None = None) -> pd.DataFrame:
        """``orchestrator compare --format csv`` as a DataFrame: one row per (sweep, task, epoch, metric,
        real cost, variant, solver), every variant paired against the ``baseline`` variant (per solver) or,
        with ``baseline_solver`` instead, every solver against that solver (per variant and the oracle);
        of every sweep or of ``sweeps`` only; Holm across the whole frame; a table that could not be paired
        is a row with ``error`` set."""
        if (baseline is None) == (baseline_solver is None):
            raise ValueError("give exactly one of baseline (a variant) and baseline_solver (a solver label)")
        found = (compare(self.store, baseline, metric, sweeps=sweeps) if baseline is not None
                 else compare_solvers(self.store, baseline_solver, metric, sweeps=sweeps))
        rows = [r.to_dict() for r in found]
        frame = pd.DataFrame([[r.get(c) for c in COMPARE_COLUMNS] for r in rows], columns=list(COMPARE_COLUMNS),
                             dtype=object)
        return frame.where(frame.notna(), None)


def open_store(path: str | Path) -> StoreReader:
    """Open the result store at ``path`` for reading (one clear error when there is none)."""
    return StoreReader(path)
