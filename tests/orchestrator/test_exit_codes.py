"""Exit codes of the command line on bad input: one line on stderr naming the file or flag, the field and
the reason, and exit code 2; never a traceback, never exit 0 with an empty answer."""

from __future__ import annotations

import http.server
import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml

from dalewm.errors import InputError
from orchestrator.cli import main
from tests.orchestrator.synthetic import SWEEP, fill

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def synth_dir(tmp_path_factory) -> Path:
    """One synthetic store per module; tests that damage a store damage a copy."""
    path = tmp_path_factory.mktemp("exit_codes") / "s"
    fill(path)
    return path


@pytest.fixture()
def damaged(synth_dir, tmp_path) -> Path:
    path = tmp_path / "s"
    shutil.copytree(synth_dir, path)
    return path


def _one_line(capsys, argv, code: int = 2) -> str:
    assert main(argv) == code, argv
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


# -- 1. names that are not in the store ----------------------------------------------------------------

@pytest.mark.parametrize("argv, expect", [
    (["query", "--metric", "online_sucess"], "--metric: online_sucess: no such metric in the store; known: "),
    (["query", "--where", "variant=all_heads"],
     "--where: variant=all_heads: no result has this variant; present: dalewm, greedy, lewm, oracle, random"),
    (["query", "--metric", "loss_total", "--where", "epoch=7"], "--where: epoch=7: no result has this epoch; "
                                                                 "present: 1, 2, none"),
    (["compare", "--baseline", "all_heads"],
     "--baseline: all_heads: no results of this variant in the store; variants there: dalewm, lewm"),
    (["compare", "--baseline", "lewm", "--metric", "online_sucess"], "--metric: online_sucess: no such metric"),
    (["report", "--sweep", "nope", "--out", "REPORT"], "--sweep: nope: no such sweep in the store; known: synth"),
])
def test_names_missing_from_the_store_exit_2_naming_what_is_there(synth_dir, tmp_path, capsys, argv, expect):
    argv = [str(tmp_path / "r") if a == "REPORT" else a for a in argv]
    err = _one_line(capsys, [*argv, "--store", str(synth_dir)])
    assert expect in err, err
    if expect.startswith("--metric"):
        assert "loss_total, online_success, plan_real_spearman" in err, err  # the known ones, sorted
    assert not (tmp_path / "r").exists()


def test_known_values_that_match_nothing_together_are_an_empty_answer(synth_dir, capsys):
    assert main(["query", "--store", str(synth_dir), "--metric", "loss_total", "--where", "eval_seed=0"]) == 0
    assert capsys.readouterr().out.strip() == "(no rows)"
    err = _one_line(capsys, ["query", "--store", str(synth_dir), "--where", "colour=red"])
    assert "--where: colour: unknown key" in err


# -- 2. duplicate keys in a sweep file -----------------------------------------------------------------

@pytest.mark.parametrize("extra, key", [
    ("preset: tiny\n", "preset"),                    # a top-level key given twice
    ("variants:\n  lewm: {}\n  lewm: {}\n", "lewm"),  # a key inside a nested mapping
])
def test_duplicate_keys_in_a_sweep_file_exit_2_naming_file_key_and_line(tmp_path, capsys, extra, key):
    sweep = {k: v for k, v in SWEEP.items() if k != "variants"} if "variants" in extra else dict(SWEEP)
    text = yaml.safe_dump(sweep, sort_keys=False) + extra
    path = tmp_path / "dup.yaml"
    path.write_text(text)
    lines = text.splitlines()
    first, second = [i + 1 for i, ln in enumerate(lines) if ln.strip().startswith(f"{key}:")][:2]
    err = _one_line(capsys, ["sweep", str(path), "--store", str(tmp_path / "s"), "--dry-run"])
    assert f"{path}: {key}: duplicate key at line {second} (first at line {first})" in err, err
    assert not (tmp_path / "s").exists()


def test_a_duplicate_key_on_one_line_is_placed_by_its_column(tmp_path, capsys):
    path = tmp_path / "flow.yaml"
    text = yaml.safe_dump({k: v for k, v in SWEEP.items() if k != "dataset"}, sort_keys=False)
    path.write_text(text + "dataset: {episodes: 80, episodes: 90}\n")
    line = len(text.splitlines()) + 1
    err = _one_line(capsys, ["sweep", str(path), "--store", str(tmp_path / "s"), "--dry-run"])
    assert f"episodes: duplicate key at line {line}, column 25 (first at line {line}, column 11)" in err, err


@pytest.mark.parametrize("change, expect", [
    ({"dataset": {"episodes": -5}}, "dataset.episodes: input should be greater than 0, got -5"),
    ({"evaluate": {"solver": {"kind": "cma"}}}, "evaluate.solver: unknown kind 'cma'; known: 'cem', 'icem'"),
])
def test_union_errors_name_the_file_key_not_pydantic_internals(tmp_path, capsys, change, expect):
    path = tmp_path / "u.yaml"
    path.write_text(yaml.safe_dump({**SWEEP, **change}, sort_keys=False))
    err = _one_line(capsys, ["sweep", str(path), "--store", str(tmp_path / "s"), "--dry-run"])
    assert expect in err and "constrained" not in err and "_kind()" not in err, err


def test_yaml_merge_keys_may_still_be_overridden():
    from orchestrator.sweep import _UniqueKeyLoader

    text = "base: &cem {samples: 16, iterations: 2}\ncem:\n  <<: *cem\n  samples: 8\n"
    data = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
    assert data["cem"] == {"samples": 8, "iterations": 2}


# -- 3. an --out that cannot be written -----------------------------------------------------------------

@pytest.fixture()
def small_dataset(tmp_path) -> Path:
    """A small TwoRoom-shaped dataset written directly (no simulator): enough for train's input checks."""
    from dalewm.data.dataset import DatasetWriter, EpisodeRecord

    rng = np.random.default_rng(0)
    w = DatasetWriter(tmp_path / "ds")
    for _ in range(20):
        action = rng.normal(size=(30, 2))
        action[-1] = np.nan
        w.append(EpisodeRecord(rng.integers(0, 256, (30, 32, 32, 3), dtype=np.uint8), action,
                               rng.normal(size=(30, 2)), rng.normal(size=(30, 2)), success=1))
    w.commit({"task": "tworoom", "policy": "expert", "seed": 0, "resolution": 32, "code_version": "test"})
    return tmp_path / "ds"


def _train(ds, out) -> list[str]:
    return ["train", "--dataset", str(ds), "--variant", "lewm", "--out", str(out), "--preset", "tiny",
            "--threads", "1", "--epochs", "1", "--max-steps-per-epoch", "1"]


def test_an_out_that_cannot_be_created_exits_2_before_any_work(small_dataset, synth_dir, tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("")
    err = _one_line(capsys, _train(small_dataset, afile / "run"))
    assert err == f"orchestrator train: error: --out: {afile / 'run'}: cannot be created ({afile} is not a directory)"
    err = _one_line(capsys, ["report", "--store", str(synth_dir), "--out", str(afile / "r")])
    assert f"--out: {afile / 'r'}: cannot be created" in err, err


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_a_read_only_out_exits_2_before_any_work(small_dataset, synth_dir, tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        for argv in (_train(small_dataset, locked / "run"), ["report", "--store", str(synth_dir), "--out",
                                                              str(locked / "r")]):
            err = _one_line(capsys, argv)
            assert f"--out: {locked}" in err and "not writable" in err, err
    finally:
        locked.chmod(0o755)


# -- 4. a reader that closes the pipe early ------------------------------------------------------------

def test_a_closed_stdout_ends_quietly(synth_dir):
    """``orchestrator query | head -1``: the reader is gone before the rows are written."""
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "query", "--store", str(synth_dir)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the command is still importing: every row it writes meets a closed pipe
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 1
    assert err == "", err


def test_a_broken_pipe_elsewhere_is_not_taken_for_a_gone_reader(monkeypatch, synth_dir):
    import orchestrator.commands.query as query_command

    def broken(args):
        raise BrokenPipeError("a worker's pipe")

    monkeypatch.setattr(query_command, "run", broken)
    with pytest.raises(BrokenPipeError, match="a worker's pipe"):
        main(["query", "--store", str(synth_dir)])


# -- 5. a damaged store ----------------------------------------------------------------------------------

def _truncate(path: Path) -> Path:
    path.write_bytes(path.read_bytes()[:40])
    return path


def _job(store: Path, kind: str) -> Path:
    return sorted(p for p in (store / "jobs").iterdir() if p.name.startswith(kind))[0]


READERS = (["status"], ["query"], ["compare", "--baseline", "lewm"], ["report", "--out", "REPORT"])


@pytest.mark.parametrize("damage", ["job record", "jobs group", "sweep record"])
def test_a_truncated_zarr_json_exits_2_naming_it(damaged, tmp_path, capsys, damage):
    sweep = next(p for p in (damaged / "sweeps").iterdir() if p.is_dir())
    target = {"job record": _job(damaged, "diagnose"), "jobs group": damaged / "jobs", "sweep record": sweep}[damage]
    target = target / "zarr.json"
    _truncate(target)
    for argv in READERS:
        argv = [str(tmp_path / "r") if a == "REPORT" else a for a in argv]
        err = _one_line(capsys, [*argv, "--store", str(damaged)])
        assert f"{target}: unreadable store entry (JSONDecodeError" in err, (argv, err)
    assert not (tmp_path / "r").exists()


def test_a_sweep_on_a_store_with_a_damaged_record_exits_2_before_ray_starts(damaged, tmp_path, capsys, monkeypatch):
    import workers.runtime

    def no_ray(*args, **kwargs):
        raise AssertionError("Ray was started for a store with a damaged record")

    monkeypatch.setattr(workers.runtime, "init_ray", no_ray)
    target = _truncate(_job(damaged, "diagnose") / "zarr.json")
    sweep_file = tmp_path / "synth.yaml"
    sweep_file.write_text(yaml.safe_dump(SWEEP, sort_keys=False))
    runs_before = sorted(p.name for p in (damaged / "sweeps").iterdir())
    err = _one_line(capsys, ["sweep", str(sweep_file), "--store", str(damaged)])
    assert f"{target}: unreadable store entry (JSONDecodeError" in err, err
    assert sorted(p.name for p in (damaged / "sweeps").iterdir()) == runs_before   # no run recorded


def test_a_corrupt_chunk_or_array_exits_2_naming_it(damaged, tmp_path, capsys):
    job = _job(damaged, "diagnose")
    chunk = next((job / "plan_real" / "spearman" / "c").iterdir())
    chunk.write_bytes(b"not a zstd frame")
    for argv in (["query"], ["compare", "--baseline", "lewm"], ["report", "--out", str(tmp_path / "r")]):
        err = _one_line(capsys, [*argv, "--store", str(damaged)])
        assert f"{job / 'plan_real' / 'spearman'}: unreadable stored array (RuntimeError" in err, (argv, err)
    assert not (tmp_path / "r").exists()  # the report begun before the damage was found is removed
    _truncate(job / "plan_real" / "spearman" / "zarr.json")
    err = _one_line(capsys, ["query", "--store", str(damaged)])
    assert f"{job / 'plan_real'}: unreadable stored result (JSONDecodeError" in err, err


def test_store_reads_raise_input_error_with_the_path(damaged):
    from orchestrator.store import ResultStore

    job = _job(damaged, "evaluate")
    _truncate(job / "zarr.json")
    store = ResultStore(damaged)
    with pytest.raises(InputError, match="unreadable job record"):
        store.record(job.name)
    with pytest.raises(InputError, match=str(job / "zarr.json")):
        store.records()


# -- 6. an address where something other than Ray listens --------------------------------------------------

@pytest.fixture()
def web_server():
    """A plain HTTP server on a free loopback port (what ``python -m http.server`` runs)."""
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):  # the probe's bytes are a bad request: keep the test output clean
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


def test_an_address_that_is_not_ray_is_refused_by_the_probe(web_server):
    from workers.runtime import check_address

    with pytest.raises(InputError, match="something answers there, but not a Ray cluster"):
        check_address(web_server)


def test_a_ray_cluster_passes_the_probe(ray_session):
    from workers.runtime import check_address

    check_address(ray_session.get_runtime_context().gcs_address)


def test_sweep_on_an_address_that_is_not_ray_exits_2_with_one_line(web_server, tmp_path):
    """In a subprocess with a deadline: before the probe, Ray's client retried there for minutes."""
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(SWEEP))
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "sweep", str(path), "--store",
                           str(tmp_path / "s"), "--address", web_server], cwd=REPO, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (f"orchestrator sweep: error: --address: {web_server}: something answers there, "
                                   "but not a Ray cluster (no gRPC server)"), proc.stderr
    assert not (tmp_path / "s").exists()
