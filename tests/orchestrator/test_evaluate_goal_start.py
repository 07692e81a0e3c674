"""``orchestrator evaluate --goal-start``: refused (one line, exit 2, before Ray) without a goal-action head,
and run end to end through the model server with a DA-LeWM checkpoint (with iCEM carrying its elites)."""

from __future__ import annotations

import json


from orchestrator.cli import main


def _checkpoint(tmp_path, ds, variant: str):
    from dalewm.data.dataset import split_episodes
    from dalewm.model.checkpoint import save_checkpoint
    from dalewm.model.config import PRESETS
    from dalewm.model.objective import VARIANTS
    from dalewm.model.world_model import LeWorldModel

    split = split_episodes(ds.num_episodes, seed=0)
    return save_checkpoint(tmp_path / f"{variant}.ckpt", LeWorldModel(PRESETS["tiny"], 2, VARIANTS[variant]),
                           preset="tiny", norm=ds.norm_stats(split.train), dataset=ds.identity(),
                           task="tworoom", epoch=1, global_step=1, train={"seed": 0}, split=split.to_dict())


def _bad(capsys, argv) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert len(err.splitlines()) == 1 and not captured.out, err
    return err


def test_goal_start_without_a_goal_head_is_refused(no_ray, tiny_tworoom, tmp_path, capsys):
    base = ["evaluate", "--task", "tworoom", "--dataset", str(tiny_tworoom.path), "--goal-start"]
    for variant in ("lewm", "inverse_only"):
        err = _bad(capsys, [*base, "--checkpoint", str(_checkpoint(tmp_path, tiny_tworoom, variant))])
        assert err.startswith("orchestrator evaluate: error: --goal-start: ")
        assert f"a {variant} model" in err and "without a goal-action head" in err
    for reference in ("oracle", "greedy", "random"):
        err = _bad(capsys, [*base, "--model", reference])
        assert "--goal-start" in err and "no goal-action head" in err


def test_goal_start_plans_with_a_dalewm_checkpoint(ray_session, tiny_tworoom, tmp_path, capsys):
    path = _checkpoint(tmp_path, tiny_tworoom, "dalewm")
    argv = ["evaluate", "--checkpoint", str(path), "--task", "tworoom", "--dataset", str(tiny_tworoom.path),
            "--episodes", "2", "--eval-seeds", "0", "--workers", "1", "--goal-start", "--solver", "icem",
            "--samples", "24", "--iterations", "3", "--elites", "4", "--horizon", "4", "--receding-horizon", "2"]
    assert main([*argv, "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n"] == 2 and list(out["online_success_per_seed"]) == ["0"]
    assert main(argv) == 0
    assert "goal-head start" in capsys.readouterr().out
