"""``orchestrator sweep`` on bad input: one line naming file, field and reason, exit 2, nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from orchestrator.cli import main
from tests.orchestrator.synthetic import SWEEP

REPO = Path(__file__).resolve().parents[2]


def _write(tmp_path, data) -> Path:
    p = tmp_path / "s.yaml"
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return p


@pytest.mark.parametrize("data, expect", [
    ("name: x\n  bad: [\n", "malformed YAML"),
    ({**SWEEP, "extra": 1}, "extra: unknown key"),
    ({**SWEEP, "variants": {"lewm": {}, "magic": {}}}, "variants.magic: unknown variant"),
    ({**SWEEP, "task": "mars"}, "task: unknown task 'mars'"),
    ({**SWEEP, "evaluate": {"episodes": -1}}, "evaluate.episodes: must be at least 1"),
    ({**SWEEP, "evaluate": {"references": ["oracle", "expert"]}}, "evaluate.references[1]: unknown reference"),
])
def test_bad_sweep_files_exit_2_with_one_line_and_write_nothing(tmp_path, capsys, data, expect):
    path = _write(tmp_path, data)
    store = tmp_path / "store"
    assert main(["sweep", str(path), "--store", str(store)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and expect in err, err
    assert not store.exists()


def test_bad_stores_and_arguments_exit_2(tmp_path, capsys):
    path = _write(tmp_path, SWEEP)
    afile = tmp_path / "afile"
    afile.write_text("")
    old = tmp_path / "old"
    old.mkdir()
    (old / "zarr.json").write_text(json.dumps({"zarr_format": 3, "node_type": "group",
                                               "attributes": {"format": "dalewm-results/0"}}))
    for argv, expect in (
        (["--store", str(afile / "store")], "not a directory"),
        (["--store", str(old)], "incompatible version"),
        (["--store", str(tmp_path / "s"), "--preset", "huge"], "--preset: huge: unknown preset"),
        (["--store", str(tmp_path / "s"), "--num-cpus", "0"], "--num-cpus"),
    ):
        assert main(["sweep", str(path), *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and expect in err, err
    assert not (tmp_path / "s").exists() and sorted(p.name for p in old.iterdir()) == ["zarr.json"]


def test_dry_run_prints_the_job_table_and_writes_nothing(tmp_path, capsys):
    path = _write(tmp_path, SWEEP)
    assert main(["sweep", str(path), "--store", str(tmp_path / "s"), "--dry-run"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["kind", "job", "id", "state", "label"]
    trains = 3 * len(SWEEP["train"]["seeds"])  # lewm and dalewm at two betas, per training seed
    assert out[-1].endswith("to run") and sum(1 for line in out if line.startswith("train ")) == trains
    assert not (tmp_path / "s").exists()


def test_query_commands_refuse_a_missing_store(tmp_path, capsys):
    for cmd in (["status"], ["query"], ["compare", "--baseline", "lewm"], ["report", "--out", str(tmp_path / "r")]):
        assert main([*cmd, "--store", str(tmp_path / "none")]) == 2
        assert "no result store" in capsys.readouterr().err
    assert main(["compare", "--store", str(tmp_path / "none"), "--baseline", "bogus"]) == 2


def test_an_unreachable_address_exits_2_before_anything_is_written(tmp_path, capsys):
    import socket

    with socket.socket() as sock:  # a loopback port that is certainly closed once this block ends
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    path = _write(tmp_path, SWEEP)
    assert main(["sweep", str(path), "--store", str(tmp_path / "s"), "--address", f"127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"--address: 127.0.0.1:{port}: no Ray cluster answers there" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "s").exists()
    assert main(["sweep", str(path), "--store", str(tmp_path / "s"), "--address", "nonsense"]) == 2
    assert "HOST:PORT" in capsys.readouterr().err
