"""The Python read path: ``orchestrator.open_store(path).frame()`` is the rows ``orchestrator query`` prints."""

from __future__ import annotations

import io

import pandas as pd
import pytest

import orchestrator
from dalewm.errors import InputError
from orchestrator.cli import main
from tests.orchestrator.synthetic import fill


def _query_csv(capsys, store, *extra) -> pd.DataFrame:
    assert main(["query", "--store", str(store), "--format", "csv", *extra]) == 0
    return pd.read_csv(io.StringIO(capsys.readouterr().out), keep_default_na=False, dtype=str)


def _as_csv_cells(frame: pd.DataFrame) -> pd.DataFrame:
    text = frame.to_csv(index=False)  # None becomes an empty cell, as in the CLI's CSV
    return pd.read_csv(io.StringIO(text), keep_default_na=False, dtype=str)


def test_the_frame_equals_query_csv_row_for_row_and_filters_like_where(tmp_path, capsys):
    store, _ = fill(tmp_path / "s", pose=True)
    frame = orchestrator.open_store(store.root).frame()
    assert len(frame) > 50 and list(frame.columns)[:4] == ["sweep", "task", "variant", "arm"]
    pd.testing.assert_frame_equal(_as_csv_cells(frame), _query_csv(capsys, store.root))
    # filters are the CLI's --metric and --where
    pose = orchestrator.open_store(store.root).frame("plan_real_spearman", real_cost="pose", variant="dalewm")
    assert len(pose) and set(pose["real_cost"]) == {"pose"} and set(pose["variant"]) == {"dalewm"}
    pd.testing.assert_frame_equal(_as_csv_cells(pose), _query_csv(capsys, store.root, "--metric", "plan_real_spearman",
                                                                  "--where", "real_cost=pose",
                                                                  "--where", "variant=dalewm"))
    # references carry no training seed: a missing cell is None, and None selects it
    refs = orchestrator.open_store(store.root).frame(train_seed=None)
    assert len(refs) and refs["train_seed"].isna().all() and set(refs["variant"]) <= {"oracle", "greedy", "random"}
    assert refs["train_seed"].tolist()[0] is None


def test_an_unknown_column_or_a_missing_store_is_one_input_error(tmp_path):
    store, _ = fill(tmp_path / "s")
    with pytest.raises(InputError, match="unknown key"):
        orchestrator.open_store(store.root).frame(arms="x")
    with pytest.raises(InputError, match="no result store"):
        orchestrator.open_store(tmp_path / "nothing")
