"""``orchestrator diagnose``: bad input is one line and exit 2 before Ray starts; good input prints metrics."""

from __future__ import annotations

import json
import re

import pytest

from dalewm.data.dataset import split_episodes
from dalewm.errors import InputError
from orchestrator.cli import main

SMALL = ["--pairs", "3", "--candidates", "8", "--samples", "24", "--iterations", "3", "--elites", "4"]


@pytest.fixture()
def no_ray(monkeypatch):
    """Fail loudly if the command gets as far as starting Ray."""
    import workers.runtime

    def refuse(*args, **kwargs):
        raise AssertionError("Ray was started for bad input")

    monkeypatch.setattr(workers.runtime, "init_ray", refuse)


@pytest.fixture(scope="module")
def tworoom_checkpoint(tiny_tworoom, tmp_path_factory):
    from dalewm.model.checkpoint import save_checkpoint
    from dalewm.model.config import model_config
    from dalewm.model.objective import Objective
    from dalewm.model.world_model import LeWorldModel

    split = split_episodes(tiny_tworoom.num_episodes, 0)
    model = LeWorldModel(model_config("tiny"), tiny_tworoom.raw_action_dim, Objective.of("lewm"), seed=0)
    return str(save_checkpoint(tmp_path_factory.mktemp("ckpt") / "epoch_001.ckpt", model, preset="tiny", norm=tiny_tworoom.norm_stats(split.train),
                               dataset=tiny_tworoom.identity(), task="tworoom", epoch=1, global_step=0,
                               train={"seed": 0}, split=split.to_dict()))


def _bad_cases(tworoom, pusht, ckpt, tmp_path):
    oracle = ["--model", "oracle", "--task", "tworoom", "--dataset", tworoom]
    not_a_ckpt = tmp_path / "junk.ckpt"
    not_a_ckpt.write_bytes(b"not a checkpoint")
    return {
        "unknown diagnostic": (oracle + ["--which", "plan_real,rank_magic"], "rank_magic"),
        "missing checkpoint": (["--checkpoint", str(tmp_path / "none.ckpt"), "--task", "tworoom", "--dataset", tworoom],
                               "no such file"),
        "corrupt checkpoint": (["--checkpoint", str(not_a_ckpt), "--task", "tworoom", "--dataset", tworoom],
                               "checkpoint"),
        "missing dataset": (["--model", "oracle", "--task", "tworoom", "--dataset", str(tmp_path / "nothing")],
                            "no such dataset"),
        "dataset of another task": (["--model", "oracle", "--task", "tworoom", "--dataset", pusht], "pusht dataset"),
        "checkpoint of another task": (["--checkpoint", ckpt, "--task", "pusht", "--dataset", pusht], "tworoom model"),
        "unknown task": (["--model", "oracle", "--task", "snake", "--dataset", tworoom], "unknown task"),
        "zero pairs": (oracle + ["--pairs", "0"], "--pairs"),
        "negative samples": (oracle + ["--samples", "-3"], "--samples"),
        "one candidate": (oracle + ["--candidates", "1"], "--candidates"),
        "zero workers": (oracle + ["--workers", "0"], "--workers"),
        "elites above samples": (oracle + ["--samples", "10", "--elites", "20"], "--elites"),
        "probes without enough held-out episodes": (["--model", "oracle", "--task", "tworoom", "--dataset",
                                                     _two_episodes(tmp_path), "--which", "probes"], "probes"),
        "too few held-out trajectories": (oracle + ["--pairs", "31"], "need 31 held-out trajectories"),
        "a solver that samples no population": (oracle + ["--solver", "gradient"], "not a sampling solver"),
        "a solver's setting without --solver": (oracle + ["--temperature", "0.5"], "--temperature"),
        "a setting the solver does not have": (oracle + ["--solver", "mppi", "--var-scale", "2"], "--var-scale"),
        "a solver's setting out of range": (oracle + ["--solver", "icem", "--noise-beta", "5"], "--noise-beta"),
        "a negative sigma": (oracle + ["--sigma", "-1"], "--sigma"),
        "a sigma for a checkpoint": (["--checkpoint", ckpt, "--task", "tworoom", "--dataset", tworoom, "--sigma", "1"],
                                     "--sigma"),
    }


def _two_episodes(tmp_path) -> str:
    """A 4-episode TwoRoom dataset: one held-out episode, too few for the probes."""
    from dalewm.data.collect import CollectConfig, chunk_indices, collect_range, write_dataset

    cfg = CollectConfig(task="tworoom", policy="expert", episodes=4, resolution=32, seed=0, max_steps=40)
    out = tmp_path / "four"
    write_dataset(cfg, out, ((i, collect_range(cfg, i)) for i in chunk_indices(4, 4)))
    return str(out)


CASES = ["unknown diagnostic", "missing checkpoint", "corrupt checkpoint", "missing dataset", "dataset of another task",
         "checkpoint of another task", "unknown task", "zero pairs", "negative samples", "one candidate",
         "zero workers", "elites above samples", "probes without enough held-out episodes",
         "too few held-out trajectories", "a solver that samples no population", "a solver's setting without --solver",
         "a setting the solver does not have", "a solver's setting out of range", "a negative sigma",
         "a sigma for a checkpoint"]


@pytest.mark.parametrize("case", CASES)
def test_bad_input_is_one_line_and_exit_2_before_ray(case, no_ray, tiny_tworoom, tiny_pusht, tworoom_checkpoint,
                                                      tmp_path, capsys):
    argv, needle = _bad_cases(str(tiny_tworoom.path), str(tiny_pusht.path), tworoom_checkpoint, tmp_path)[case]
    assert main(["diagnose", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("orchestrator diagnose: error:")
    assert needle in err


def test_argparse_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["diagnose", "--task", "tworoom", "--dataset", "x"])  # neither --checkpoint nor --model
    assert exc.value.code == 2


def test_oracle_in_process_json(tiny_tworoom, no_ray, capsys):
    rc = main(["diagnose", "--model", "oracle", "--task", "tworoom", "--dataset", str(tiny_tworoom.path),
               "--which", "plan_real,cem_stage,margin", "--in-process", "--format", "json", *SMALL])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["plan_real"]["metrics"]["plan_real_spearman"] == {"value": pytest.approx(1.0), "n": 3}
    assert out["plan_real"]["summary"]["defined"] == 3 and len(out["plan_real"]["pairs"]) == 3
    assert out["cem_stage"]["metrics"]["cem_stage_spearman_elite"]["value"] == pytest.approx(1.0)
    assert out["margin"]["metrics"]["margin_p"]["value"] == 1.0 and out["margin"]["bound_holds"] == 3
    assert out["plan_real"]["real_cost"] == "paper" and out["plan_real"]["diagnostic"] == "plan_real"
    assert not any("." in name for name in out)  # TwoRoom has the paper's real cost only


def test_the_sigma_flag_diagnoses_the_noisy_oracle(tiny_tworoom, no_ray, capsys):
    argv = ["diagnose", "--model", "oracle", "--task", "tworoom", "--dataset", str(tiny_tworoom.path),
            "--which", "plan_real", "--in-process", "--format", "json", *SMALL]
    assert main(argv + ["--sigma", "0"]) == 0
    exact = json.loads(capsys.readouterr().out)["plan_real"]["metrics"]["plan_real_spearman"]["value"]
    assert main(argv + ["--sigma", "20"]) == 0
    noisy = json.loads(capsys.readouterr().out)["plan_real"]["metrics"]["plan_real_spearman"]["value"]
    assert exact == pytest.approx(1.0) and noisy < exact


def test_the_solver_flag_picks_the_cem_stage_solver(tiny_tworoom, no_ray, capsys):
    """--solver names the CEM-stage solver (default cem), --samples, --iterations, --elites and --horizon are
    its settings, its receding horizon its horizon (one plan per pair), and a setting it lacks is refused."""
    from dalewm.planning.cem import CEMConfig
    from dalewm.planning.icem import ICEMConfig
    from orchestrator.cli import build_parser
    from orchestrator.commands.diagnose import _config

    base = ["diagnose", "--model", "oracle", "--task", "tworoom", "--dataset", str(tiny_tworoom.path), *SMALL]

    def config(*flags):
        return _config(build_parser().parse_args([*base, *flags]))

    default = config()
    assert config("--solver", "cem") == default
    assert default.solver == CEMConfig(samples=24, iterations=3, elites=4, receding_horizon=5)
    icem = config("--solver", "icem", "--noise-beta", "2", "--horizon", "4")
    assert icem.solver == ICEMConfig(samples=24, iterations=3, elites=4, noise_beta=2.0, horizon=4, receding_horizon=4)
    assert icem.horizon == 4 and icem.resolved_mid_iteration == 1       # plan_real's candidates: 4 blocks too
    for flags, where in [(("--solver", "mppi", "--var-scale", "2"), "--var-scale"),
                         (("--solver", "gradient"), "--solver"), (("--noise-beta", "2"), "--noise-beta")]:
        with pytest.raises(InputError) as info:
            config(*flags)
        assert info.value.where == where
    # and it runs: the oracle ranks every population of the solver perfectly
    assert main([*base, "--which", "cem_stage", "--in-process", "--format", "json", "--solver", "mppi"]) == 0
    out = json.loads(capsys.readouterr().out)["cem_stage"]
    assert out["metrics"]["cem_stage_spearman_elite"] == {"value": pytest.approx(1.0), "n": 3}


def test_pusht_json_carries_plan_real_for_both_real_costs(tiny_pusht, no_ray, capsys):
    rc = main(["diagnose", "--model", "oracle", "--task", "pusht", "--dataset", str(tiny_pusht.path),
               "--which", "plan_real,cem_stage,margin,cost_range_ratio", "--in-process", "--format", "json", *SMALL])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["plan_real", "plan_real.pose", "plan_real.block", "cem_stage", "cem_stage.pose",
                         "cem_stage.block", "cost_range_ratio", "margin", "margin.pose", "margin.block"]
    assert [out[k]["real_cost"] for k in ("plan_real", "plan_real.pose", "plan_real.block", "cost_range_ratio")] == [
        "paper", "pose", "block", None]
    for name in ("plan_real", "plan_real.pose", "plan_real.block"):
        assert set(out[name]["metrics"]) == {"plan_real_spearman", "plan_real_spearman_agent_only"}
        assert out[name]["diagnostic"] == "plan_real"
        assert out[name]["pairs"] == out["plan_real"]["pairs"]
    # PushT's oracle plans on the pose cost: against it the oracle is perfectly aligned
    assert out["plan_real.pose"]["metrics"]["plan_real_spearman"] == {"value": pytest.approx(1.0), "n": 3}
    assert out["margin.pose"]["metrics"]["margin_kappa"]["value"] == pytest.approx(1.0)
    assert out["margin.pose"]["metrics"]["margin_p"]["value"] == 1.0


def test_checkpoint_through_ray_table(ray_session, tiny_tworoom, tworoom_checkpoint, capsys):
    rc = main(["diagnose", "--checkpoint", tworoom_checkpoint, "--task", "tworoom", "--dataset",
               str(tiny_tworoom.path), "--which", "plan_real,cost_range_ratio,disp_action_spearman",
               "--workers", "1", *SMALL])
    assert rc == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["diagnostic", "real_cost", "metric", "value", "n"]
    metrics = {line.split()[2]: line.split() for line in lines[1:]}
    assert metrics["plan_real_spearman"][1] == "paper" and metrics["cost_range_ratio"][1] == "-"
    assert set(metrics) == {"plan_real_spearman", "cost_range_ratio", "disp_action_spearman"}
    # An untrained model's action conditioning is zero-initialised (AdaLN-zero): its latent costs may not
    # vary at all, and such pairs are undefined and counted. Either way the 3 pairs are accounted for.
    defined, undefined = map(int, re.search(r" defined (\d+), undefined (\d+)",
                                            " ".join(metrics["plan_real_spearman"])).groups())
    assert defined + undefined == 3 and metrics["plan_real_spearman"][4] == str(defined)
