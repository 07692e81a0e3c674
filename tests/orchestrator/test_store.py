"""The result store: whole records or none, xarray-readable arrays, format and writability checks."""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr

from dalewm.errors import InputError
from dalewm.results import StageResult
from orchestrator.store import DONE, FAILED, JobRecord, ResultStore, now
from tests.orchestrator.synthetic import SWEEP, fill


def test_records_round_trip_and_every_array_opens_with_xarray(tmp_path):
    store, graph = fill(tmp_path / "s")
    records = store.records()
    assert set(records) == {j.id for j in graph.jobs}
    rec = records[graph.of_kind("diagnose")[0].id]
    assert rec["state"] == DONE and rec["stages"] == ["plan_real", "cost_range_ratio"]
    assert set(rec["provenance"]) >= {"git_commit", "packages", "host", "device"}
    assert rec["config"]["run"] == ["plan_real"]
    for job_id, r in records.items():
        for stage in r["stages"]:
            ds = xr.open_zarr(str(store.root), group=store.stage_path(job_id, stage), consolidated=False)
            back = store.stage(job_id, stage)
            assert set(ds.variables) == set(back.arrays)
            for name, (dims, values) in back.arrays.items():
                assert ds[name].dims == dims
                np.testing.assert_array_equal(ds[name].values, values)
    plan = store.stage(graph.of_kind("diagnose")[0].id, "plan_real")
    assert plan.metrics["plan_real_spearman"].n == 5 and plan.attrs == {
        "settings": {"candidates": 8}, "diagnostic": "plan_real", "real_cost": "paper"}


def test_buffered_records_are_invisible_until_flushed_and_a_failed_write_leaves_nothing(tmp_path):
    store = ResultStore(tmp_path / "s", writable=True)
    store.create()
    rec = JobRecord("train-x", "train", "x", {"a": 1}, [], DONE, now(), now(), 0.0)
    store.writer.add(rec, [StageResult("train")])
    assert store.records() == {} and store.writer.pending() == 1
    store.writer.flush()
    assert list(store.records()) == ["train-x"]
    bad = StageResult("evaluate")
    bad.add_array("a", ("episode",), np.zeros(3))
    bad.add_array("b", ("episode",), np.zeros(4))  # inconsistent dimension sizes
    store.writer.add(JobRecord("evaluate-y", "evaluate", "y", {}, [], DONE, now(), now(), 0.0), [bad])
    with pytest.raises(ValueError, match="dimension 'episode'"):
        store.writer.flush()
    assert list(store.records()) == ["train-x"]
    assert not any((store.root / ".staging").iterdir())


def test_a_failed_record_is_replaced_by_its_rerun(tmp_path):
    store = ResultStore(tmp_path / "s", writable=True)
    store.create()
    store.writer.add(JobRecord("train-x", "train", "x", {}, [], FAILED, now(), now(), 0.0, error="boom"), [])
    store.writer.flush()
    assert store.record("train-x")["error"] == "boom"
    store.writer.add(JobRecord("train-x", "train", "x", {}, [], DONE, now(), now(), 0.0), [])
    store.writer.flush()
    assert store.record("train-x")["state"] == DONE and store.record("train-x")["error"] is None


def test_incompatible_unwritable_and_foreign_stores_are_refused(tmp_path):
    old = tmp_path / "old"
    old.mkdir()
    for fmt in ("dalewm-results/0", "dalewm-results/4"):   # 4: training job ids held preset names (format 5)
        (old / "zarr.json").write_text(json.dumps({"zarr_format": 3, "node_type": "group",
                                                   "attributes": {"format": fmt}}))
        with pytest.raises(InputError, match="incompatible version") as refused:
            ResultStore(old, writable=True)
        assert refused.value.field == "format" and f"format {fmt!r}" in str(refused.value)
        assert str(refused.value).endswith("rerun the sweep into a new store") and "\n" not in str(refused.value)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="not a result store"):
        ResultStore(foreign, writable=True)
    afile = tmp_path / "afile"
    afile.write_text("")
    with pytest.raises(InputError, match="not a directory"):
        ResultStore(afile / "store", writable=True)
    with pytest.raises(InputError, match="no result store"):
        ResultStore(tmp_path / "absent")
    assert not (tmp_path / "absent").exists()


def test_sweep_records_keep_the_newest_definition_per_name(tmp_path):
    store, graph = fill(tmp_path / "s")
    (latest,) = store.sweeps()
    assert latest["name"] == SWEEP["name"] and len(latest["jobs"]) == len(graph.jobs)
    assert latest["runs"][0]["pid"] > 0


def test_a_record_is_announced_only_once_it_is_committed(tmp_path):
    """The scheduler says "done" from ``on_commit``: never before the record is in the store."""
    store = ResultStore(tmp_path / "s", writable=True)
    store.create()
    seen = []
    store.writer.start(block_wait_s=0.2)
    try:
        rec = JobRecord("train-z", "train", "z", {}, [], DONE, now(), now(), 0.0)
        store.writer.add(rec, [StageResult("train")], lambda: seen.append(store.record("train-z") is not None))
        assert seen == []           # buffered: nothing said yet
        store.writer.flush()
    finally:
        store.writer.stop()
    assert seen == [True]           # said once, with the record already committed
