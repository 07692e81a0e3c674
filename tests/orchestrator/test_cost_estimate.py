"""The cost estimate of ``orchestrator sweep --dry-run``, the paper's sweep files (sweeps/paper/) and the
report's task order."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import pytest
import yaml

from orchestrator import cost_estimate as ce
from orchestrator.cli import main
from orchestrator.job_graph import JobKind, baseline_diagnostics, expand
from orchestrator.sweep import load_sweep, parse_sweep

REPO = Path(__file__).resolve().parents[2]
PAPER = sorted((REPO / "sweeps" / "paper").glob("*.yaml"))
ONE_EPOCH = [p for p in PAPER if "learning-curve" not in p.name]

# a small sweep on the GPU path (nothing runs: only its jobs are costed)
GPU_SWEEP = {
    "name": "cost", "task": "pusht", "preset": "paper",
    "dataset": {"episodes": 400},
    "variants": {"lewm": {}, "dalewm": {}},
    "train": {"seeds": [0, 1], "epochs": 1},
    "evaluate": {"episodes": 10, "seeds": [0, 1]},
    "diagnostics": {"run": ["plan_real", "cem_stage"], "plan_real_pairs": 10, "cem_pairs": 5},
    "resources": {"gpus_per_train": 1, "model_server_gpus": 0.5},
}


def cost(data: dict, **changes) -> ce.Estimate:
    sweep = copy.deepcopy(data)
    for path, value in changes.items():
        section, _, key = path.partition("__")
        if key:
            sweep[section] = {**sweep.get(section, {}), key: value}
        else:
            sweep[section] = value
    return ce.estimate([expand(parse_sweep(sweep, "cost.yaml"))])


def hours(est: ce.Estimate, kind: str) -> tuple[float, float]:
    return est.hours(kind)


# -- the declared figures ----------------------------------------------------------------------------------

def test_every_figure_names_its_source_and_basis():
    assert ce.FIGURES
    for name, f in ce.FIGURES.items():
        assert f.value > 0 and f.unit and f.source, name
        assert f.basis in ("measured", "data sheet", "assumption"), name
        if f.basis == "measured":   # a benchmark file or a command of this repository, and the figure
            named = re.search(r"bench/\w+\.py|python -m dalewm\.|orchestrator (evaluate|sweep) ", f.source)
            assert named, (name, f.source)
        if f.basis == "data sheet":
            assert "data sheet" in f.source, (name, f.source)
        if f.basis == "assumption":   # says that it is not measured and which benchmark figure replaces it
            assert "no GPU has run this code" in f.source and "gpu_check" in f.source, (name, f.source)


def test_the_figures_cover_every_preset_and_task():
    from dalewm.envs import TASK_NAMES
    from dalewm.model.config import PRESETS

    for preset in PRESETS:
        assert ce.train_flop_per_clip(preset) > 0 and ce.plan_flop_per_candidate(preset, 5) > 0
        assert ce.cpu_train_clips_per_s(preset) > 0 and ce.cpu_candidates_per_s(preset) > 0
        for task in TASK_NAMES:
            assert ce.frame_seconds(task, PRESETS[preset].resolution) > 0
    for task in TASK_NAMES:
        assert ce.figure(f"sim_steps_per_s[{task}]") > 0


def test_an_expert_that_stops_early_has_a_measured_episode_length_and_the_others_run_to_the_limit():
    from dalewm.data.collect import CollectConfig
    from dalewm.data.experts import POLICIES, make_policy

    for task, policy in POLICIES:
        stops = hasattr(make_policy(task, policy), "done")
        cfg = CollectConfig(task=task, policy=policy, episodes=2, resolution=32)
        assert (ce.episode_steps(cfg) < cfg.resolved_max_steps()) == stops, (task, policy)


# -- it scales with the sweep's settings ------------------------------------------------------------------

def test_doubling_the_training_seeds_doubles_training_and_checkpoint_hours():
    one, two = cost(GPU_SWEEP), cost(GPU_SWEEP, train__seeds=[0, 1, 2, 3])
    assert two.kinds["train"].jobs == 2 * one.kinds["train"].jobs
    assert hours(two, "train")[0] == pytest.approx(2 * hours(one, "train")[0])
    assert hours(two, "diagnose")[0] == pytest.approx(2 * hours(one, "diagnose")[0])
    assert hours(two, "collect") == hours(one, "collect")
    # the references are evaluated once per dataset: only the checkpoints' evaluations double
    assert hours(two, "evaluate")[0] == pytest.approx(2 * hours(one, "evaluate")[0])
    assert hours(two, "evaluate")[1] < 2 * hours(one, "evaluate")[1]


def test_training_hours_follow_epochs_steps_and_the_dataset():
    base = hours(cost(GPU_SWEEP), "train")[0]
    assert base > 0
    assert hours(cost(GPU_SWEEP, train__epochs=3), "train")[0] == pytest.approx(3 * base)
    capped = cost(GPU_SWEEP, train__max_steps_per_epoch=10, train__max_val_steps=0, train__bn_recalibration_batches=0)
    flop = ce.train_flop_per_clip("paper")
    assert hours(capped, "train")[0] * 3600 == pytest.approx(4 * 10 * 128 * flop / ce.gpu_train_flops())
    no_bn = {**GPU_SWEEP, "train": {**GPU_SWEEP["train"], "bn_recalibration_batches": 0}}   # a fixed 32 batches
    assert hours(cost(no_bn, dataset={"episodes": 800}), "train")[0] == \
        pytest.approx(2 * hours(cost(no_bn), "train")[0], rel=0.01)


def test_evaluation_hours_follow_episodes_seeds_and_samples_x_iterations():
    base = hours(cost(GPU_SWEEP), "evaluate")
    assert base[0] > 0 and base[1] > 0
    assert hours(cost(GPU_SWEEP, evaluate__episodes=20), "evaluate")[0] == pytest.approx(2 * base[0])
    assert hours(cost(GPU_SWEEP, evaluate__seeds=[0, 1, 2, 3]), "evaluate")[0] == pytest.approx(2 * base[0])
    solver = {"kind": "cem", "samples": 600, "iterations": 30, "elites": 30, "horizon": 5, "receding_horizon": 5}
    gpu = hours(cost(GPU_SWEEP, evaluate__solver=solver), "evaluate")[0]
    assert gpu == pytest.approx(2 * base[0], rel=0.01)   # candidates double; the frames encoded do not
    solver["iterations"] = 15
    assert hours(cost(GPU_SWEEP, evaluate__solver=solver), "evaluate")[0] == pytest.approx(base[0], rel=0.01)
    plans = cost(GPU_SWEEP).kinds["evaluate"].work["plans"]
    # 4 checkpoints and the oracle x 2 seeds x 10 episodes, each plans twice within 50 raw steps (stride 25)
    assert plans == 5 * 2 * 10 * 2


def test_diagnostic_hours_follow_the_pairs():
    base = hours(cost(GPU_SWEEP), "diagnose")
    assert base[0] > 0 and base[1] > 0
    doubled = cost(GPU_SWEEP, diagnostics={**GPU_SWEEP["diagnostics"], "plan_real_pairs": 20, "cem_pairs": 10})
    assert hours(doubled, "diagnose")[0] == pytest.approx(2 * base[0])
    assert hours(doubled, "diagnose")[1] == pytest.approx(2 * base[1])


def test_without_gpus_everything_is_cpu_time():
    cpu = cost(GPU_SWEEP, resources={"gpus_per_train": 0, "model_server_gpus": 0})
    assert cpu.gpu_hours == 0 and not cpu.gpu_model_work
    assert all(hours(cpu, k)[1] > 0 for k in ("collect", "train", "evaluate", "diagnose"))
    assert "GPU-hours: one NVIDIA" not in ce.render(cpu)


def test_a_job_several_sweeps_share_is_counted_once():
    graph = expand(parse_sweep(GPU_SWEEP, "cost.yaml"))
    once, twice = ce.estimate([graph]), ce.estimate([graph, graph])
    assert (once.gpu_hours, once.cpu_hours) == (twice.gpu_hours, twice.cpu_hours)
    assert sum(k.jobs for k in twice.kinds.values()) == len(graph.jobs)


# -- the paper's sweep files -------------------------------------------------------------------------------

def _sections(path: Path) -> dict:
    return yaml.safe_load(path.read_text())


def test_the_paper_set_is_five_files_with_the_papers_protocol():
    assert [p.name for p in PAPER] == ["1-sigreg.yaml", "2-pusht-variants.yaml", "3-cross-env.yaml",
                                       "4-learning-curve.yaml", "5-beta.yaml"]
    for path in PAPER:
        sweep = load_sweep(path)
        assert sweep.preset == "paper" and sweep.train.seeds == [0, 1, 2], path.name
        ev, cem = sweep.evaluate, sweep.evaluate.solver
        assert (ev.episodes, ev.seeds, ev.budget) == (50, [0, 1, 2], 50), path.name
        assert (cem.kind, cem.samples, cem.iterations, cem.elites, cem.horizon, cem.receding_horizon,
                cem.var_scale) == ("cem", 300, 30, 30, 5, 5, 1.0), path.name
        assert sweep.resources.gpus_per_train == 1 and sweep.resources.model_server_gpus > 0, path.name
        if path in ONE_EPOCH:
            assert sweep.train.epochs == 1 and sweep.train.schedule_epochs is None, path.name
            d = baseline_diagnostics(sweep)
            assert (d.plan_real_pairs, d.candidates, d.cem_pairs, d.stage_candidates, d.disp_max_transitions) == \
                (30, 64, 15, 64, 38400)
            assert d.solver.candidates_per_plan == 300 * 30 and d.resolved_mid_iteration == 15
            assert len(sweep.diagnostics.run) == 7, path.name
        else:
            assert (sweep.train.epochs, sweep.train.schedule_epochs, sweep.train.checkpoints) == (10, 100, "all")


def test_the_paper_set_trains_every_arm_the_papers_tables_need():
    arms = {}
    for path in PAPER:
        for job in expand(load_sweep(path)).of_kind(JobKind.TRAIN):
            c = job.config
            arms.setdefault((c.epochs, c.task), set()).add(c.objective.label)
    five = {"lewm", "no_sigreg", "inverse_only", "all_heads", "dalewm"}
    betas = {"dalewm(beta=0.03)", "dalewm(beta=0.3)"}
    assert arms[(1, "pusht")] == five | betas                      # Tables 1-4, appendices B, C, E, F
    assert arms[(1, "tworoom")] == {"lewm", "no_sigreg"}           # Table 1
    assert arms[(1, "reacher")] >= {"lewm", "no_sigreg", "inverse_only", "dalewm", "dalewm(beta=0.3)"}  # 1, 4, G
    assert arms[(1, "cube")] == {"lewm", "no_sigreg", "inverse_only", "dalewm"}      # Table 4
    for task in ("pusht", "tworoom", "reacher", "cube"):            # fig:training-dynamics, Table 5
        assert arms[(10, task)] == {"lewm", "dalewm"}


def test_the_one_epoch_files_share_their_settings_so_shared_jobs_run_once():
    common = ("preset", "dataset", "train", "evaluate", "diagnostics", "resources", "baseline")
    first = _sections(ONE_EPOCH[0])
    for path in ONE_EPOCH[1:]:
        data = _sections(path)
        assert {k: data.get(k) for k in common} == {k: first.get(k) for k in common}, path.name
    lc = _sections(REPO / "sweeps" / "paper" / "4-learning-curve.yaml")
    assert all(lc[k] == first[k] for k in ("preset", "dataset", "evaluate", "resources"))
    graphs = {p.name: expand(load_sweep(p)) for p in PAPER}
    ids = {name: {(j.kind, j.label.split(" ")[0] if j.kind == JobKind.COLLECT else j.label): j.id for j in g.jobs}
           for name, g in graphs.items()}
    datasets = {name: {k: v for k, v in m.items() if k[0] == JobKind.COLLECT} for name, m in ids.items()}
    pusht = {v for m in datasets.values() for k, v in m.items() if k[1] == "pusht"}
    assert len(pusht) == 1   # one PushT dataset for all five files
    # PushT LeWM, seed 0: one training, evaluation and diagnosis in files 1, 2, 3 and 5
    one_epoch = [m for name, m in ids.items() if "learning-curve" not in name]
    for label in ("pusht lewm s0", "pusht lewm s0 e1 evaluate", "pusht lewm s0 e1 diagnose"):
        found = [m[key] for m in one_epoch for key in m if key[1] == label]
        assert len(found) == 4 and len(set(found)) == 1, label
    # the oracle of each dataset is one job shared by every file with that task
    oracle = {m[k] for m in ids.values() for k in m if k[1] == "pusht oracle (reference) evaluate"}
    assert len(oracle) == 1


def test_dry_run_on_every_paper_file_prints_the_jobs_and_the_estimate_and_writes_nothing(tmp_path, capsys,
                                                                                        monkeypatch):
    monkeypatch.chdir(tmp_path)
    store = tmp_path / "store"
    for path in PAPER:
        assert main(["sweep", str(path), "--store", str(store), "--dry-run"]) == 0
        captured = capsys.readouterr()
        out, err = captured.out.splitlines(), captured.err.splitlines()
        graph = expand(load_sweep(path))
        assert out[0].split() == ["kind", "job", "id", "state", "label"]    # stdout: the job table, as before
        assert out[-1] == f"{len(graph.jobs)} jobs, {len(graph.jobs)} to run"
        assert sum(1 for line in out if line.startswith("train ")) == len(graph.of_kind(JobKind.TRAIN))
        kinds = {line.split()[0]: line.split() for line in err if line.split() and line.split()[0] in
                 ("collect", "train", "evaluate", "diagnose", "aggregate", "total")
                 and len(line.split()) >= 4 and line.split()[1].isdigit()}
        assert set(kinds) == {"collect", "train", "evaluate", "diagnose", "aggregate", "total"}, path.name
        assert int(kinds["total"][1]) == len(graph.jobs)
        est = ce.estimate([graph])
        assert float(kinds["total"][2].replace(",", "")) == pytest.approx(est.gpu_hours, abs=0.006)
        assert float(kinds["total"][3].replace(",", "")) == pytest.approx(est.cpu_hours, abs=0.006)
        assert est.gpu_hours > 0 and est.cpu_hours > 0
        text = "\n".join(err)
        assert "assumptions, not measurements" in text and "ms per CEM 300 x 30 plan" in text
    assert not store.exists() and list(tmp_path.iterdir()) == []


def test_the_estimate_of_the_paper_set_counts_shared_jobs_once(capsys):
    assert ce.main([str(p) for p in PAPER]) == 0
    out = capsys.readouterr().out
    graphs = [expand(load_sweep(p)) for p in PAPER]
    unique = {j.id for g in graphs for j in g.jobs}
    assert f"{len(unique)} distinct jobs in all" in out
    total = next(line for line in out.splitlines() if line.startswith("total")).split()
    assert int(total[1]) == len(unique) < sum(len(g.jobs) for g in graphs)
    assert float(total[2].replace(",", "")) == pytest.approx(ce.estimate(graphs).gpu_hours, abs=0.006)


def test_bad_input_to_the_estimate_exits_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**GPU_SWEEP, "variants": {"magic": {}}}))
    for argv, expect in (([str(bad)], "variants.magic"), ([str(tmp_path / "none.yaml")], "no such sweep file"),
                         ([], "SWEEP.yaml"), ([str(PAPER[0]), "--bogus"], "--bogus")):
        assert ce.main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and expect in err, err


# -- the report follows the paper's task order -------------------------------------------------------------

def test_report_tables_list_tasks_in_the_papers_order(tmp_path):
    from orchestrator.report import task_order, write_report
    from tests.orchestrator.synthetic import SWEEP, fill

    assert sorted(["cube", "reacher", "tworoom", "pusht"], key=task_order) == ["pusht", "tworoom", "reacher", "cube"]
    sweep = {**SWEEP, "name": "order", "task": None, "tasks": ["cube", "pusht"], "train": {"seeds": [0], "epochs": 1},
             "dataset": {"episodes": 80, "max_steps": 40}, "variants": {"lewm": {}, "no_sigreg": {}}}
    store, _ = fill(tmp_path / "s", sweep=sweep)
    text = write_report(store, tmp_path / "r").read_text()
    def cells(line: str) -> list[str]:
        return [c.strip() for c in line.strip().strip("|").split("|")]

    success = text.split("### Online success (%)")[1].split("\n### ")[0]
    header = next(line for line in success.splitlines() if line.startswith("| variant"))
    assert cells(header) == ["variant", "pusht", "cube"]
    sigreg = text.split("### SIGReg effect")[1].split("\n### ")[0]
    rows = [cells(line)[0] for line in sigreg.splitlines() if line.startswith("| ") and "---" not in line]
    assert rows == ["task", "pusht", "cube"]
