"""``orchestrator evaluate``: a real oracle run, and bad input as one line with exit code 2 before Ray."""

from __future__ import annotations

import json

import pytest

from orchestrator.cli import main

SMALL = ["--samples", "24", "--iterations", "3", "--elites", "4"]


def test_oracle_evaluation_prints_success_per_seed(ray_session, tiny_tworoom, capsys):
    args = ["evaluate", "--model", "oracle", "--task", "tworoom", "--dataset", str(tiny_tworoom.path),
            "--episodes", "3", "--eval-seeds", "4", "5", "--workers", "1", *SMALL]
    assert main([*args, "--format", "json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert sorted(out["online_success_per_seed"]) == ["4", "5"]
    assert out["n"] == 6 and out["unit"] == "percent"
    values = list(out["online_success_per_seed"].values())
    assert out["online_success_mean"] == pytest.approx(sum(values) / 2)
    assert all(any(abs(v - k * 100 / 3) < 1e-9 for k in range(4)) for v in values)  # 3 episodes per seed
    assert "6/6" in captured.err  # the progress bar counts episodes on stderr
    assert main(args) == 0
    table = capsys.readouterr().out
    assert "eval_seed" in table and "mean" in table and "std" in table


@pytest.mark.parametrize("solver", [["--solver", "icem", "--samples", "24", "--iterations", "3", "--elites", "4"],
                                    ["--solver", "mppi", "--samples", "24", "--iterations", "3", "--temperature", "0.5"]])
def test_the_oracle_plans_with_any_sampling_solver(ray_session, tiny_tworoom, capsys, solver):
    assert main(["evaluate", "--model", "oracle", "--task", "tworoom", "--dataset", str(tiny_tworoom.path),
                 "--episodes", "2", "--eval-seeds", "0", "--workers", "1", *solver, "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n"] == 2 and list(out["online_success_per_seed"]) == ["0"]


def test_checkpoint_evaluation_runs(ray_session, tiny_tworoom, tmp_path, capsys):
    from dalewm.data.dataset import split_episodes
    from dalewm.model.checkpoint import save_checkpoint
    from dalewm.model.config import PRESETS
    from dalewm.model.objective import VARIANTS
    from dalewm.model.world_model import LeWorldModel

    split = split_episodes(tiny_tworoom.num_episodes, seed=0)
    path = save_checkpoint(tmp_path / "tiny.ckpt", LeWorldModel(PRESETS["tiny"], 2, VARIANTS["dalewm"]), preset="tiny", norm=tiny_tworoom.norm_stats(split.train),
                           dataset=tiny_tworoom.identity(), task="tworoom", epoch=1, global_step=1,
                           train={"seed": 0}, split=split.to_dict())
    assert main(["evaluate", "--checkpoint", str(path), "--task", "tworoom", "--dataset", str(tiny_tworoom.path),
                 "--episodes", "2", "--eval-seeds", "0", "--workers", "1", *SMALL, "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n"] == 2 and list(out["online_success_per_seed"]) == ["0"]
    # the gradient solver differentiates the learned model, warm-started from the shifted previous plan
    assert main(["evaluate", "--checkpoint", str(path), "--task", "tworoom", "--dataset", str(tiny_tworoom.path),
                 "--episodes", "2", "--eval-seeds", "0", "--workers", "1", "--solver", "gradient", "--restarts", "4",
                 "--steps", "3", "--warm-start", "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out)["n"] == 2


def _bad(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_bad_input_is_one_line_and_exit_2(no_ray, tiny_tworoom, tmp_path, capsys):
    ds = str(tiny_tworoom.path)
    base = ["evaluate", "--task", "tworoom", "--dataset", ds]
    assert "no such dataset" in _bad(capsys, ["evaluate", "--model", "oracle", "--task", "tworoom",
                                              "--dataset", str(tmp_path / "nothing")])
    assert "--episodes: 0" in _bad(capsys, [*base, "--model", "oracle", "--episodes", "0"])
    assert "is a tworoom dataset, not pusht" in _bad(capsys, ["evaluate", "--model", "oracle", "--task", "pusht",
                                                              "--dataset", ds])
    assert "unknown task" in _bad(capsys, ["evaluate", "--model", "oracle", "--task", "maze", "--dataset", ds])
    assert "no such file" in _bad(capsys, [*base, "--checkpoint", str(tmp_path / "missing.ckpt")])
    (tmp_path / "junk.ckpt").write_bytes(b"not a checkpoint")
    assert "junk.ckpt" in _bad(capsys, [*base, "--checkpoint", str(tmp_path / "junk.ckpt")])
    assert "must list distinct seeds" in _bad(capsys, [*base, "--model", "oracle", "--eval-seeds", "1", "1"])
    assert "--samples" in _bad(capsys, [*base, "--model", "oracle", "--samples", "0"])
    assert "unknown solver" in _bad(capsys, [*base, "--model", "oracle", "--solver", "annealing"])
    assert "temperature must be a positive" in _bad(capsys, [*base, "--model", "oracle", "--solver", "mppi",
                                                             "--temperature", "0"])
    assert "lr must be a positive" in _bad(capsys, [*base, "--model", "oracle", "--solver", "gradient", "--lr", "-1"])
    assert "noise_beta must lie in [0, 4]" in _bad(capsys, [*base, "--model", "oracle", "--solver", "icem",
                                                            "--noise-beta", "5"])
    assert "--solver: gradient: needs a differentiable model" in _bad(capsys, [*base, "--model", "oracle",
                                                                               "--solver", "gradient"])
    assert "--temperature: 0.5: not a setting of the cem solver" in _bad(capsys, [*base, "--model", "oracle",
                                                                                  "--temperature", "0.5"])


def test_a_checkpoint_for_another_task_is_refused(no_ray, tiny_tworoom, tmp_path, capsys):
    from dalewm.data.dataset import split_episodes
    from dalewm.model.checkpoint import save_checkpoint
    from dalewm.model.config import PRESETS
    from dalewm.model.objective import VARIANTS
    from dalewm.model.world_model import LeWorldModel

    split = split_episodes(tiny_tworoom.num_episodes, seed=0)
    path = save_checkpoint(tmp_path / "pusht.ckpt", LeWorldModel(PRESETS["tiny"], 2, VARIANTS["lewm"]), preset="tiny", norm=tiny_tworoom.norm_stats(split.train),
                           dataset={"fingerprint": "elsewhere"}, task="pusht", epoch=1, global_step=1,
                           train={"seed": 0}, split=split.to_dict())
    err = _bad(capsys, ["evaluate", "--checkpoint", str(path), "--task", "tworoom", "--dataset",
                        str(tiny_tworoom.path)])
    assert "is a pusht model, not tworoom" in err


def _small_dataset(tmp_path_factory, task: str, policy: str, episodes: int, max_steps: int):
    from dalewm.data.collect import CollectConfig, chunk_indices, collect_range, write_dataset
    from dalewm.data.dataset import open_dataset

    cfg = CollectConfig(task=task, policy=policy, episodes=episodes, resolution=16, seed=0, max_steps=max_steps)
    out = tmp_path_factory.mktemp(task) / "data"
    write_dataset(cfg, out, ((i, collect_range(cfg, i)) for i in chunk_indices(episodes, episodes)))
    return open_dataset(out)


@pytest.fixture(scope="module")
def reference_datasets(tiny_tworoom, tiny_pusht, tmp_path_factory):
    """A dataset per task with at least two held-out trajectories (Reacher and Cube at 16 px, short)."""
    return {"tworoom": tiny_tworoom, "pusht": tiny_pusht,
            "reacher": _small_dataset(tmp_path_factory, "reacher", "random", 20, 30),
            "cube": _small_dataset(tmp_path_factory, "cube", "expert", 20, 30)}


@pytest.mark.parametrize("task", ["tworoom", "pusht", "reacher", "cube"])
def test_greedy_and_random_references_evaluate_alone_on_every_task(ray_session, reference_datasets, task, capsys):
    ds = reference_datasets[task]
    budget = 50 if task != "cube" else 10
    for model in ("greedy", "random"):
        args = ["evaluate", "--model", model, "--task", task, "--dataset", str(ds.path), "--episodes", "1",
                "--eval-seeds", "0", "1", "--workers", "1", "--budget", str(budget)]
        assert main([*args, "--format", "json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["model"] == model and out["budget"] == budget and out["n"] == 2
        assert all(v in (0.0, 100.0) for v in out["online_success_per_seed"].values())
    if task == "tworoom":
        assert main(args) == 0  # the table names the reference as model-free
        assert "online success of random on tworoom" in capsys.readouterr().out


def test_reference_options_are_checked_before_ray(no_ray, tiny_tworoom, capsys):
    base = ["evaluate", "--task", "tworoom", "--dataset", str(tiny_tworoom.path)]
    assert "applies to --model oracle only" in _bad(capsys, [*base, "--model", "greedy", "--oracle-cost", "paper"])
    assert "--budget: 0" in _bad(capsys, [*base, "--model", "random", "--budget", "0"])
    assert "held-out" in _bad(capsys, [*base, "--model", "greedy", "--episodes", "50"])
    with pytest.raises(SystemExit):
        main([*base, "--model", "expert"])
    assert "invalid choice" in capsys.readouterr().err


def test_oracle_cost_is_checked_before_ray(no_ray, tiny_tworoom, tmp_path, capsys):
    base = ["evaluate", "--task", "tworoom", "--dataset", str(tiny_tworoom.path)]
    assert "tworoom has the real costs paper" in _bad(capsys, [*base, "--model", "oracle", "--oracle-cost", "pose"])
    (tmp_path / "m.ckpt").write_bytes(b"x")
    assert "oracle only" in _bad(capsys, [*base, "--checkpoint", str(tmp_path / "m.ckpt"), "--oracle-cost", "paper"])
