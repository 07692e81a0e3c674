"""Queries, paired comparisons and the report over a store of StageResults built in the test."""

from __future__ import annotations

import json

import pytest

from dalewm.errors import InputError
from orchestrator.query import compare, filter_rows, format_rows, load_rows, parse_where, unit_samples
from orchestrator.report import write_report
from orchestrator.stats import compare_table
from tests.orchestrator.synthetic import SWEEP, fill


@pytest.fixture()
def synth(tmp_path):
    return fill(tmp_path / "s")


def test_rows_carry_the_configuration_and_per_seed_success(synth):
    store, graph = synth
    rows = load_rows(store)
    for key in ("sweep", "task", "variant", "alpha", "beta", "train_seed", "epoch", "eval_seed", "metric", "value", "n"):
        assert all(key in r for r in rows)
    success = filter_rows(rows, "online_success")
    assert len(success) == 3 * 2 * 2 * 2  # arms x train seeds x epochs x eval seeds
    assert {r["eval_seed"] for r in success} == {0, 1} and all(r["n"] == 4 for r in success)
    assert all(0.0 <= r["value"] <= 100.0 for r in success)
    losses = filter_rows(rows, "loss_total", parse_where(["variant=lewm", "train_seed=1"]))
    assert [r["epoch"] for r in losses] == [1, 2]
    assert losses[0]["value"] == pytest.approx(1.0)
    betas = {r["beta"] for r in filter_rows(rows, "plan_real_spearman", parse_where(["variant=dalewm"]))}
    assert betas == {0.03, 0.3}
    assert filter_rows(rows, "plan_real_spearman", parse_where(["beta=0.03", "epoch=2"]))


def test_where_refuses_unknown_keys_and_table_shows_differing_columns(synth):
    store, _ = synth
    with pytest.raises(InputError, match="unknown key"):
        parse_where(["colour=red"])
    with pytest.raises(InputError, match="KEY=VALUE"):
        parse_where(["beta"])
    rows = filter_rows(load_rows(store), "plan_real_spearman", parse_where(["train_seed=0", "epoch=1"]))
    table = format_rows(rows, "table")
    header = table.splitlines()[0].split()
    assert "arm" in header and "beta" in header and "train_seed" not in header and "task" not in header
    assert "same in every row" in table and "task=pusht" in table
    data = json.loads(format_rows(rows, "json"))
    assert len(data) == 3 and all("train_seed" in d for d in data)
    csv = format_rows(rows, "csv").splitlines()
    assert csv[0].startswith("sweep,task,variant") and len(csv) == 4


def test_compare_pairs_units_by_explicit_keys(synth):
    store, _ = synth
    rows = [r for r in compare(store, "lewm", "plan_real_spearman") if r.epoch == 2]
    assert {r.comparison.variant for r in rows} == {"dalewm(beta=0.03)", "dalewm(beta=0.3)"}
    samples = unit_samples(store, "plan_real_spearman")[("synth", "pusht", 2, "plan_real_spearman")]
    expected = compare_table(samples, "lewm")
    for row, exp in zip(sorted(rows, key=lambda r: r.comparison.variant), sorted(expected, key=lambda c: c.variant)):
        assert row.comparison == exp
        assert row.comparison.n == 2 * 5  # training seeds x pairs
    key = next(iter(samples["lewm"]))
    assert dict(key)["start_goal"] == (0, 1, 25)
    success = [r for r in compare(store, "lewm", "online_success") if r.epoch == 1]
    assert all(r.comparison.n == 2 * 2 * 4 for r in success)  # train seeds x eval seeds x episodes


def test_undefined_pairs_are_excluded_and_counted(tmp_path):
    store, _ = fill(tmp_path / "s", undefined_in_lewm=2)
    rows = [r for r in compare(store, "lewm", "plan_real_spearman")]
    assert rows and all(r.comparison.excluded == 2 and r.comparison.n == 8 for r in rows)


def test_report_has_tables_with_n_and_p_and_figures(synth, tmp_path):
    store, _ = synth
    path = write_report(store, tmp_path / "report")
    text = path.read_text()
    assert "### Online success (%)" in text and "Plan-Real Spearman (pusht)" in text
    assert "Sensitivity to beta" in text and "p=" in text and "n=" in text
    assert "Online success over epochs (pusht, %)" in text
    pngs = sorted(p.name for p in (tmp_path / "report").glob("*.png"))
    assert pngs == ["synth_learning_curves.png", "synth_training_loss.png"]
    for name in pngs:
        assert f"]({name})" in text
        assert (tmp_path / "report" / name).read_bytes()[:4] == b"\x89PNG"


def test_sigreg_table_and_cube_left_out_of_spearman_tables(tmp_path):
    sweep = {**SWEEP, "name": "cross", "task": None, "tasks": ["pusht", "cube"],
             "dataset": {"episodes": 6, "max_steps": 40}, "variants": {"lewm": {}, "no_sigreg": {}},
             "train": {"seeds": [0], "epochs": 1}}
    store, _ = fill(tmp_path / "s", sweep=sweep)
    text = write_report(store, tmp_path / "r").read_text()
    assert "### SIGReg effect (LeWM vs No-SIGReg)" in text
    sigreg = text.split("### SIGReg effect")[1].split("###")[0]
    cube_row = [line for line in sigreg.splitlines() if line.startswith("| cube")][0]
    assert "excluded" in cube_row and "1.005" in cube_row and "(n=" in cube_row
    assert "Plan-Real Spearman (pusht)" in text and "Plan-Real Spearman (cube)" not in text
    support = text.split("### Spearman support")[1].split("###")[0]
    cube = [line for line in support.splitlines() if line.startswith("| cube")]
    assert cube and all("| 5 | 0 | 5 | excluded: tie-dominated" in line for line in cube)
    assert "cost_range_ratio" in text.split("### Other diagnostics (cube)")[1]
