"""Results describe themselves: a metric names its per-unit array where it is computed, and query,
compare and report pair and show a diagnostic they have never heard of from that declaration alone."""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.results import PerUnit, StageResult
from orchestrator import open_store
from orchestrator.query import compare
from orchestrator.report import write_report
from tests.orchestrator.synthetic import PAIRS, SEED_EFFECT, _rng, _shift, fill


def made_up_stage(job, train_job) -> StageResult:
    """The stages of a diagnostic no orchestrator module names: per pair, with a per-unit declaration."""
    rng = _rng(train_job, 900, job.config.epoch)
    r = StageResult("made_up")
    r.add_array("pairs", ("pair", "pair_field"), PAIRS)
    score = rng.normal(1.0 + _shift(train_job) + SEED_EFFECT[train_job.config.seed], 0.05, len(PAIRS))
    r.add_array("score", ("pair",), score)
    r.add_array("noise", ("pair", "candidate"), rng.random((len(PAIRS), 3)))
    r.add_metric("made_up_score", float(score.mean()), len(score), PerUnit("score"))
    r.add_metric("made_up_scalar", float(score.max()), 1)   # one number per checkpoint
    return [r]


def test_a_new_diagnostic_is_paired_and_reported_from_its_declaration(tmp_path):
    store, _ = fill(tmp_path / "s", extra=made_up_stage)
    rows = [r for r in compare(store, "lewm", metric="made_up_score") if r.comparison is not None]
    assert rows and {r.comparison.n for r in rows} == {3 * len(PAIRS)}    # 3 training seeds x the pairs
    scalar = [r for r in compare(store, "lewm", metric="made_up_scalar") if r.comparison is not None]
    assert scalar and {r.comparison.n for r in scalar} == {3}             # its unit is the training seed
    frame = open_store(tmp_path / "s").frame("made_up_score", variant="lewm", epoch=2)
    assert len(frame) == 3 and frame["n"].tolist() == [len(PAIRS)] * 3
    table = open_store(tmp_path / "s").compare("lewm", "made_up_score")
    assert len(table) == len(rows) and table["n"].tolist() == [r.comparison.n for r in rows]
    per_unit = open_store(tmp_path / "s").frame("made_up_score", units=True, epoch=2)
    assert len(per_unit) == 3 * 3 * len(PAIRS)                             # arms x training seeds x pairs
    assert {u[0][0] for u in per_unit["unit"]} == {"start_goal"}           # pairs named by what they are
    report = write_report(store, tmp_path / "r").read_text()
    other = report[report.index("### Other diagnostics"):]
    assert "made_up_score" in other and "made_up_scalar" in other


def test_the_declaration_is_stored_with_the_metric(tmp_path):
    store, graph = fill(tmp_path / "s", extra=made_up_stage)
    job = next(j for j in graph.jobs if j.kind == "diagnose")
    assert store.record(job.id)["metrics"]["made_up"]["made_up_score"]["per_unit"] == {
        "array": "score", "select": {}, "scale": 1.0}
    stage = store.stage(job.id, "made_up")
    dims, values = stage.per_unit("made_up_score")
    assert dims == ("pair",) and np.array_equal(values, stage.arrays["score"][1])
    assert stage.per_unit("made_up_scalar") is None


def test_a_declaration_must_name_an_array_along_unit_dimensions():
    r = StageResult("made_up")
    r.add_array("noise", ("pair", "candidate"), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="not in the stage"):
        r.add_metric("m", 0.0, 2, PerUnit("missing"))
    with pytest.raises(ValueError, match="candidate"):
        r.add_metric("m", 0.0, 2, PerUnit("noise"))
    r.add_array("by_stage", ("pair", "stage"), np.zeros((2, 3)))
    r.attrs["stages"] = ["random", "mid", "elite"]
    r.add_metric("m", 0.0, 2, PerUnit("by_stage", {"stage": "mid"}))
    assert r.per_unit("m")[0] == ("pair",)
