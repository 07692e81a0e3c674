"""``orchestrator collect``: a dataset from the command line, and one clear line for bad arguments."""

from __future__ import annotations

import pytest

from dalewm.data.dataset import open_dataset
from orchestrator.cli import main


def test_collect_writes_a_dataset(tmp_path, ray_session, capsys):
    out = tmp_path / "data"
    code = main(["collect", "--task", "tworoom", "--episodes", "3", "--out", str(out), "--resolution", "16",
                 "--max-steps", "20", "--workers", "2", "--seed", "2"])
    assert code == 0
    ds = open_dataset(out)
    assert ds.num_episodes == 3 and ds.resolution == 16
    assert "tworoom dataset: 3 episodes" in capsys.readouterr().out


@pytest.mark.parametrize("args, fragment", [
    (["--task", "chess"], "--task: chess: unknown task"),
    (["--episodes", "0"], "--episodes: 0: must be at least 1"),
    (["--workers", "0"], "--workers: 0: must be at least 1"),
    (["--resolution", "4"], "--resolution: 4: must be at least 8"),
    (["--policy", "telepathy"], "--policy: telepathy"),
])
def test_bad_arguments_give_one_line_and_exit_2(tmp_path, capsys, args, fragment):
    base = {"--task": "tworoom", "--episodes": "2", "--out": str(tmp_path / "d")}
    for k, v in zip(args[::2], args[1::2]):
        base[k] = v
    argv = ["collect"] + [x for kv in base.items() for x in kv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert fragment in err and len(err.splitlines()) == 1
    assert not (tmp_path / "d").exists()


def test_non_empty_out_is_refused(tmp_path, capsys):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "keep.txt").write_text("x")
    assert main(["collect", "--task", "tworoom", "--episodes", "1", "--out", str(tmp_path / "d")]) == 2
    assert "not empty" in capsys.readouterr().err
    assert [p.name for p in (tmp_path / "d").iterdir()] == ["keep.txt"]


def test_missing_required_argument_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["collect", "--task", "tworoom"])
    assert exc.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
