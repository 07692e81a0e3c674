"""A result store in object storage (s3:// through fsspec / s3fs) against a local S3-compatible server
(moto's server mode, started by the ``s3_server`` fixture): records written through the bucket read back
the same from a machine that never saw them, readers never see a record without its files, the writer
lock is exclusive through S3's conditional writes, and bad locations are one line with exit 2."""

from __future__ import annotations

import json
import time

import fsspec
import pytest

from dalewm import object_storage as remote
from dalewm.errors import InputError
from orchestrator.cli import main
from orchestrator.results_frame import open_store
from orchestrator.store import ResultStore
from orchestrator.store_lock import HOLDER_FILE, ObjectStoreLock, StoreLocked
from tests.orchestrator.synthetic import fill


def _s3():
    return fsspec.filesystem("s3", skip_instance_cache=True)


def test_records_written_through_the_bucket_read_the_same_from_another_machine(s3_env, tmp_path, monkeypatch):
    url = f"s3://{s3_env}/synth"
    local, _ = fill(tmp_path / "local")
    fill(url)
    assert _s3().exists(f"{s3_env}/synth/jobs/zarr.json") and _s3().exists(f"{s3_env}/synth/zarr.json")
    monkeypatch.setenv("DALEWM_CACHE", str(tmp_path / "another-machine"))  # nothing of the writer's copy
    reader = ResultStore(url)
    assert reader.root.is_relative_to(tmp_path / "another-machine")
    assert sorted(reader.records()) == sorted(local.records())
    expected = open_store(tmp_path / "local").frame()
    got = open_store(url).frame()
    assert got.drop(columns=["job"]).equals(expected.drop(columns=["job"])) if "job" in got else got.equals(expected)


def test_a_reader_sees_a_record_replaced_or_removed_in_the_bucket(s3_env, tmp_path, monkeypatch):
    url = f"s3://{s3_env}/synth"
    writer, _ = fill(url)
    job_id = sorted(writer.records())[0]
    monkeypatch.setenv("DALEWM_CACHE", str(tmp_path / "reader"))
    assert job_id in ResultStore(url).records()
    remote.remove(remote.join(url, "jobs", job_id), first=["zarr.json"])   # as a writer replacing it does first
    assert job_id not in ResultStore(url).records()   # the reader's copy drops it: the bucket is the truth


def test_a_record_in_the_bucket_carries_its_marker_last(s3_env, tmp_path):
    """The job group's zarr.json is uploaded after every file of the record: a reader that lists the
    marker finds the rest (the upload order is what ``publish(last=...)`` promises)."""
    src = tmp_path / "tree"
    (src / "stage" / "c").mkdir(parents=True)
    (src / "stage" / "c" / "0").write_bytes(b"chunk")
    (src / "stage" / "zarr.json").write_text("{}")
    (src / "zarr.json").write_text('{"attributes": {}}')
    order = []
    fs = remote.filesystem(f"s3://{s3_env}/t")[0]
    put_file = fs.put_file
    fs.put_file = lambda lpath, rpath, **kw: (order.append(rpath.rsplit("/t/", 1)[1]), put_file(lpath, rpath, **kw))[1]
    put = fs.put
    fs.put = lambda lpaths, rpaths, **kw: (order.extend(r.rsplit("/t/", 1)[1] for r in rpaths), put(lpaths, rpaths, **kw))[1]
    try:
        remote.publish(src, f"s3://{s3_env}/t", last=["zarr.json"])
    finally:
        fs.put_file, fs.put = put_file, put
    assert order[-1] == "zarr.json" and set(order) == {"zarr.json", "stage/zarr.json", "stage/c/0"}
    fetched = remote.fetch(f"s3://{s3_env}/t")
    assert (fetched / "stage" / "c" / "0").read_bytes() == b"chunk"


def test_the_writer_lock_is_exclusive_and_a_dead_holder_is_taken_over(s3_env):
    url = f"s3://{s3_env}/locked"
    first = ObjectStoreLock(url, heartbeat_s=0.05)
    first.acquire()
    try:
        with pytest.raises(StoreLocked, match=r"in use by another orchestrator \(pid \d+ on .*heartbeat"):
            ObjectStoreLock(url).acquire()
    finally:
        first.release()
    assert not _s3().exists(f"{s3_env}/locked/{HOLDER_FILE}")
    # a holder on another host whose heartbeat stopped an hour ago
    _s3().pipe_file(f"{s3_env}/locked/{HOLDER_FILE}", json.dumps(
        {"pid": 1, "host": "gone-host", "started": "2026-01-01T00:00:00Z", "heartbeat_unix": time.time() - 3600,
         "token": "dead"}).encode())
    said = []

    class Stream:
        def write(self, text):
            said.append(text)

        def flush(self):
            pass

    taker = ObjectStoreLock(url, heartbeat_s=0.05, stream=Stream())
    taker.acquire()
    try:
        assert taker.held and any("took over the store from a dead writer (pid 1 on gone-host" in s for s in said)
    finally:
        taker.release()


def test_a_writer_whose_record_was_replaced_learns_it_lost_the_store(s3_env):
    url = f"s3://{s3_env}/lost"
    lock = ObjectStoreLock(url, heartbeat_s=0.05)
    lock.acquire()
    try:
        _s3().pipe_file(f"{s3_env}/lost/{HOLDER_FILE}", json.dumps(   # what a taker-over on another host writes
            {"pid": 2, "host": "other-host", "started": "2026-01-01T00:00:00Z", "heartbeat_unix": time.time(),
             "token": "other"}).encode())
        deadline = time.monotonic() + 30
        while lock.lost is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert lock.lost and "taken over by another orchestrator (pid 2 on other-host" in lock.lost
    finally:
        lock.release()
    assert _s3().exists(f"{s3_env}/lost/{HOLDER_FILE}")   # the new holder's record is left alone


def test_bad_object_storage_locations_are_one_line_and_exit_2(s3_env, capsys):
    with pytest.raises(InputError, match="bucket or key not found"):
        ResultStore("s3://no-such-bucket-here/x", writable=True)
    with pytest.raises(InputError, match="no result store here"):
        ResultStore(f"s3://{s3_env}/nothing")
    with pytest.raises(InputError, match="object storage must be one of s3://"):
        ResultStore("gs://bucket/x")
    _s3().pipe_file(f"{s3_env}/foreign/data.bin", b"x")
    with pytest.raises(InputError, match="holds objects and is not a result store"):
        ResultStore(f"s3://{s3_env}/foreign", writable=True)
    assert main(["query", "--store", f"s3://{s3_env}/nothing"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no result store here" in err[0]
