"""Sweep files: validation (one InputError naming file, field and reason), expansion and job identity."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest
import yaml

from dalewm.errors import InputError
from dalewm.planning.references import REFERENCES
from orchestrator.job_graph import expand, is_reference_job
from dalewm.model.objective import VARIANT_NAMES, Objective
from orchestrator.sweep import load_sweep, parse_sweep

SWEEPS = Path(__file__).resolve().parents[2] / "sweeps"

BASE = {
    "name": "t", "task": "pusht", "preset": "tiny",
    "dataset": {"episodes": 80, "max_steps": 40},
    "variants": {"lewm": {}, "dalewm": {"beta": [0.03, 0.3]}},
    "train": {"seeds": [0, 1], "epochs": 2, "checkpoints": "all"},
    "evaluate": {"episodes": 2, "seeds": [0], "solver": {"samples": 16, "iterations": 2, "elites": 4}},
    "diagnostics": {"run": ["plan_real"], "plan_real_pairs": 3, "candidates": 8},
}


def parsed(**changes):
    data = {**BASE, **changes}
    return parse_sweep(data, "t.yaml")


def refused(data, field_part: str):
    with pytest.raises(InputError) as info:
        parse_sweep(data, "t.yaml")
    assert info.value.where == "t.yaml"
    assert field_part in info.value.field, info.value
    return info.value


SHIPPED = ["beta", "variants", "cross_env", "learning_curve", "alpha", "smoke", "tworoom_cpu", "pusht_cpu",
           "planners_tworoom", "planners_pusht", "calibration_cpu", "tworoom_cpu5"]


def test_the_list_of_shipped_sweep_files_is_complete():
    assert sorted(p.stem for p in SWEEPS.glob("*.yaml")) == sorted(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_sweep_file_expands(name):
    sweep = load_sweep(SWEEPS / f"{name}.yaml")
    graph = expand(sweep)
    kinds = Counter(j.kind for j in graph.jobs)
    assert kinds["collect"] == len(sweep.task_list) and kinds["aggregate"] == 1
    assert len({j.id for j in graph.jobs}) == len(graph.jobs)


def test_beta_sweep_has_the_issue_shape():
    sweep = load_sweep(SWEEPS / "beta.yaml")
    graph = expand(sweep)
    trains = graph.of_kind("train")
    assert len(trains) == (1 + 3) * 3
    assert sorted({j.config.objective.beta for j in trains if j.config.objective.variant == "dalewm"}) == [0.03, 0.1, 0.3]
    ev = graph.of_kind("evaluate")[0].config
    # a grid point is one Objective, carried whole from the job to the run's TrainConfig (and so to the loss)
    job = next(j.config for j in trains if j.config.objective == Objective.of("dalewm", beta=0.3))
    assert job.train_config("data", "out").objective is job.objective
    assert job.to_dict()["objective"] == {"variant": "dalewm", "lambda_sig": 0.09, "alpha": 0.1, "beta": 0.3,
                                          "reward": 0.0, "value": 0.0}
    assert (ev.episodes, ev.seeds, ev.solver.samples) == (50, [0, 1, 2], 300)
    assert graph.of_kind("diagnose")[0].config.run == ["plan_real", "cem_stage"]


def test_expansion_orders_jobs_after_their_inputs_and_crosses_grids():
    graph = expand(parsed())
    seen = set()
    for job in graph.jobs:
        assert set(job.deps) <= seen
        seen.add(job.id)
    kinds = Counter(j.kind for j in graph.jobs)
    # 3 arms x 2 seeds x 2 checkpoints, plus the 3 references once for the dataset
    assert kinds == {"collect": 1, "train": 3 * 2, "evaluate": 3 * 2 * 2 + 3, "diagnose": 3 * 2 * 2, "aggregate": 1}
    lewm = [j for j in graph.of_kind("train") if j.config.objective.variant == "lewm"][0].config
    assert (lewm.objective.lambda_sig, lewm.objective.alpha, lewm.objective.beta) == (0.09, 0.0, 0.0)
    assert graph.resolutions == {"pusht": 32}  # the tiny preset's resolution


def test_identity_is_stable_and_changes_with_configuration_only():
    a, b = expand(parsed()), expand(parsed())
    assert [j.id for j in a.jobs] == [j.id for j in b.jobs]
    renamed = expand(parsed(name="other", resources={"sim_workers": 5}))
    assert [j.id for j in renamed.jobs if j.kind != "aggregate"] == [j.id for j in a.jobs if j.kind != "aggregate"]
    more = expand(parsed(train={"seeds": [0, 1], "epochs": 3, "checkpoints": [1, 2]}))
    assert not {j.id for j in more.jobs if j.kind != "collect" and not is_reference_job(j)} & {j.id for j in a.jobs}
    assert more.of_kind("collect")[0].id == a.of_kind("collect")[0].id  # same data, reused
    assert {j.id for j in more.jobs if is_reference_job(j)} <= {j.id for j in a.jobs}  # references reused too
    explicit = expand(parsed(variants={"lewm": {}, "dalewm": {"beta": [0.03, 0.3], "alpha": 0.1}}))
    assert [j.id for j in explicit.jobs if j.kind != "aggregate"] == [j.id for j in a.jobs if j.kind != "aggregate"]


def test_collection_takes_its_own_worker_count_clamped_to_the_cluster():
    from orchestrator.job_kinds import Resources
    from orchestrator.scheduler import Demand

    def demands(resources, cpus):
        graph = expand(parsed(resources=resources))
        r = Resources(graph, Demand(cpus, 0.0))
        return r.demand(graph.of_kind("collect")[0]).cpus, r.demand(graph.of_kind("diagnose")[0]).cpus

    assert demands({"sim_workers": 1}, 2) == (1, 1)                       # default: sim_workers
    assert demands({"sim_workers": 1, "collect_workers": 2}, 2) == (2, 1)
    assert demands({"sim_workers": 1, "collect_workers": 8}, 2) == (2, 1)  # never more than the cluster has
    graph = expand(parsed(resources={"collect_workers": 4}))
    assert [j.id for j in graph.jobs] == [j.id for j in expand(parsed()).jobs]  # not part of any identity


def test_a_data_parallel_training_asks_for_a_gpu_or_cores_per_process_and_one_device_keeps_the_ids():
    from orchestrator.job_kinds import Resources
    from orchestrator.scheduler import Demand

    train = BASE["train"]
    one, two = expand(parsed()), expand(parsed(train={**train, "devices": 2}))
    ids = lambda g: [j.id for j in g.jobs if j.kind == "train"]  # noqa: E731
    assert ids(expand(parsed(train={**train, "devices": 1}))) == ids(one)   # the default is left out of ids
    assert not set(ids(two)) & set(ids(one)) and two.of_kind("train")[0].config.devices == 2

    def demand(section, cpus, gpus, **resources):
        graph = expand(parsed(resources=resources, train=section))
        d = Resources(graph, Demand(cpus, gpus)).demand(graph.of_kind("train")[0])
        return d.cpus, d.gpus

    assert demand({**train, "devices": 2}, 8, 4) == (2, 2.0)                 # one GPU per process
    assert demand({**train, "devices": 2}, 8, 0) == (2, 0.0)                 # CPU: a core per process
    assert demand({**train, "devices": 2}, 8, 4, train_cpus=3) == (6, 2.0)
    assert demand({**train, "devices": 4}, 2, 1) == (2, 1.0)                 # clamped to the cluster
    assert demand(train, 8, 4) == (1, 1.0)
    refused({**BASE, "train": {**train, "devices": 0}}, "devices")
    refused({**BASE, "train": {**train, "batch_size": 30, "devices": 4}}, "batch_size")


def test_references_run_once_per_dataset_with_ids_that_ignore_the_variants():
    graph = expand(parse_sweep({**BASE, "tasks": ["pusht", "tworoom"], "task": None,
                                "dataset": {"episodes": 80, "max_steps": 40}}, "t.yaml"))
    refs = [j for j in graph.of_kind("evaluate") if is_reference_job(j)]
    collects = {j.config.task: j.id for j in graph.of_kind("collect")}
    assert sorted((j.config.task, j.config.reference) for j in refs) == sorted(
        (t, r) for t in ("pusht", "tworoom") for r in ("oracle", "greedy", "random"))
    for j in refs:
        assert j.deps == (collects[j.config.task],) and j.config.train is None and j.config.epoch is None
        assert (j.config.solver is not None) == (j.config.reference == "oracle")  # only the oracle plans
        variant_jobs = [v for v in graph.of_kind("evaluate") if not is_reference_job(v)
                        and v.config.task == j.config.task]
        assert (j.config.episodes, j.config.seeds, j.config.budget) == (
            variant_jobs[0].config.episodes, variant_jobs[0].config.seeds, variant_jobs[0].config.budget)
    assert set(graph.of_kind("aggregate")[0].deps) >= {j.id for j in refs}
    # the references' ids depend on the dataset and the evaluation alone: not on variants, seeds or epochs
    other = expand(parse_sweep({**BASE, "tasks": ["pusht", "tworoom"], "task": None,
                                "dataset": {"episodes": 80, "max_steps": 40}, "variants": {"lewm": {}},
                                "train": {"seeds": [5], "epochs": 3}}, "t.yaml"))
    assert {j.id for j in other.of_kind("evaluate") if is_reference_job(j)} == {j.id for j in refs}
    # an evaluation change makes new reference jobs; an empty list turns them off; variant jobs keep their ids
    fewer = expand(parsed(evaluate={**BASE["evaluate"], "references": ["greedy"]}))
    assert [j.config.reference for j in fewer.of_kind("evaluate") if is_reference_job(j)] == ["greedy"]
    off = expand(parsed(evaluate={**BASE["evaluate"], "references": []}))
    assert not [j for j in off.of_kind("evaluate") if is_reference_job(j)]
    assert {j.id for j in off.jobs if j.kind != "aggregate"} == {
        j.id for j in expand(parsed()).jobs if j.kind != "aggregate" and not is_reference_job(j)}
    longer = expand(parsed(evaluate={**BASE["evaluate"], "budget": 60}))
    assert not {j.id for j in longer.of_kind("evaluate")} & {j.id for j in expand(parsed()).of_kind("evaluate")}
    assert not set(REFERENCES) & set(VARIANT_NAMES)  # a reference's name never reads as a variant's


def test_the_noisy_oracle_calibration_is_one_diagnose_job_per_task_and_sigma():
    base = expand(parsed())
    graph = expand(parsed(diagnostics={**BASE["diagnostics"], "calibration": [0, 2, 8]}))
    new = [j for j in graph.jobs if j.id not in {b.id for b in base.jobs}]
    calibration = [j for j in new if j.kind == "diagnose"]
    assert [j.config.sigma for j in calibration] == [0.0, 2.0, 8.0]
    assert {j.kind for j in new} == {"diagnose", "aggregate"}  # every other job keeps its id
    collect = graph.of_kind("collect")[0]
    model_diagnosis = next(j for j in graph.of_kind("diagnose") if not is_reference_job(j))
    for j in calibration:
        assert is_reference_job(j) and j.config.reference == "noisy_oracle" and j.deps == (collect.id,)
        assert j.config.train is None and j.config.epoch is None and j.config.run == ["plan_real"]
        assert j.config.diagnostics == model_diagnosis.config.diagnostics  # the models' pairs and candidates
    assert set(graph.of_kind("aggregate")[0].deps) >= {j.id for j in calibration}
    per_task = expand(parse_sweep({**BASE, "tasks": ["pusht", "tworoom"], "task": None,
                                   "diagnostics": {**BASE["diagnostics"], "calibration": {"tworoom": [1]}}}, "t.yaml"))
    assert [(j.config.task, j.config.sigma) for j in per_task.of_kind("diagnose") if is_reference_job(j)] == [
        ("tworoom", 1.0)]
    refused({**BASE, "diagnostics": {**BASE["diagnostics"], "calibration": [1, 1]}}, "diagnostics")
    refused({**BASE, "diagnostics": {**BASE["diagnostics"], "calibration": [-1]}}, "diagnostics.calibration")
    refused({**BASE, "diagnostics": {"run": [], "calibration": [1]}}, "diagnostics")


def test_a_sweep_without_variants_measures_references_and_calibration_on_the_experiments_datasets():
    calibration = load_sweep(SWEEPS / "calibration_cpu.yaml")
    graph = expand(calibration)
    assert Counter(j.kind for j in graph.jobs) == {"collect": 2, "evaluate": 6, "diagnose": 10, "aggregate": 1}
    # the same collection as the CPU experiments: the same datasets, episodes and reference jobs
    for name in ("pusht_cpu", "tworoom_cpu"):
        experiment = expand(load_sweep(SWEEPS / f"{name}.yaml"))
        shared = {j.id for j in experiment.jobs if j.kind == "collect" or is_reference_job(j)}
        assert shared <= {j.id for j in graph.jobs}
        pairs = next(j for j in experiment.of_kind("diagnose")).config.diagnostics
        for j in graph.of_kind("diagnose"):
            if j.config.task == experiment.sweep.task_list[0]:
                assert (j.config.diagnostics.plan_real_pairs, j.config.diagnostics.cem_pairs,
                        j.config.diagnostics.seed) == (pairs.plan_real_pairs, pairs.cem_pairs, pairs.seed)
    nothing = {**BASE, "variants": {}, "evaluate": {**BASE["evaluate"], "references": []}}
    refused(nothing, "variants")


def test_unknown_or_repeated_references_are_refused():
    err = refused({**BASE, "evaluate": {**BASE["evaluate"], "references": ["oracle", "expert"]}},
                  "evaluate.references[1]")
    assert "unknown reference 'expert'" in str(err) and "'oracle', 'greedy' or 'random'" in str(err)
    refused({**BASE, "evaluate": {**BASE["evaluate"], "references": ["greedy", "greedy"]}}, "evaluate.references")
    refused({**BASE, "evaluate": {**BASE["evaluate"], "references": "greedy"}}, "evaluate.references")
    assert parsed().evaluate.references == ["oracle", "greedy", "random"]  # the default


def test_preset_override_replaces_the_preset_and_its_resolution():
    sweep = parse_sweep({**BASE, "preset": "paper", "dataset": {"episodes": 80, "resolution": 224}}, "t.yaml",
                        preset_override="tiny")
    assert sweep.preset == "tiny" and expand(sweep).resolutions["pusht"] == 32


@pytest.mark.parametrize("change, field", [
    ({"bogus": 1}, "bogus"),
    ({"task": "mars"}, "task"),
    ({"variants": {"lewm": {}, "dalewm_xl": {}}}, "variants.dalewm_xl"),
    ({"variants": {"lewm": {"beta": 0.1}}}, "variants.lewm.beta"),
    ({"variants": {"lewm": {}, "dalewm": {"beta": [-0.1]}}}, "variants.dalewm.beta"),
    ({"train": {"seeds": [0], "epochs": -1}}, "train.epochs"),
    ({"train": {"seeds": [0], "epochs": 2, "checkpoints": [3]}}, "train.checkpoints"),
    ({"evaluate": {"episodes": -5}}, "evaluate.episodes"),
    ({"evaluate": {"solver": {"samples": 4, "elites": 8}}}, "evaluate.solver"),
    ({"dataset": {"episodes": "many"}}, "dataset.episodes"),
    ({"diagnostics": {"run": ["plan_real", "astrology"]}}, "diagnostics.run[1]"),
    ({"diagnostics": {"run": ["plan_real"], "candidates": 1}}, "diagnostics"),
    ({"diagnostics": {"run": [], "nonsense": 3}}, "diagnostics.nonsense"),
    ({"baseline": "no_sigreg"}, "baseline"),
    ({"preset": "huge"}, "preset"),
    ({"resources": {"sim_workers": 0}}, "resources.sim_workers"),
    ({"resources": {"collect_workers": 0}}, "resources.collect_workers"),
    ({"analysis": {"primary": ["online_succes"]}}, "analysis.primary[0]"),
    ({"analysis": {"primary": []}}, "analysis.primary"),
    ({"analysis": {"primary": ["online_success", "online_success"]}}, "analysis"),
    ({"analysis": {"alpha": 1.5}}, "analysis.alpha"),
])
def test_bad_input_is_one_error_naming_the_field(change, field):
    err = refused({**BASE, **change}, field)
    assert "\n" not in str(err) and str(err).startswith("t.yaml: ")


def test_datasets_too_small_for_independent_units_are_refused():
    # 80 episodes hold out 8 trajectories: 3 seeds x 3 episodes need 9, 9 pairs need 9
    with pytest.raises(InputError, match=r"evaluate.episodes: 3 episodes .* need 9 held-out trajectories .* hold out 8"):
        parse_sweep({**BASE, "evaluate": {"episodes": 3, "seeds": [0, 1, 2]}}, "t.yaml")
    with pytest.raises(InputError, match="diagnostics.plan_real_pairs: 9 plan_real pairs need 9"):
        parse_sweep({**BASE, "diagnostics": {"run": ["margin"], "plan_real_pairs": 9}}, "t.yaml")
    with pytest.raises(InputError, match="diagnostics.cem_pairs: 5 cem_stage pairs need 10"):
        parse_sweep({**BASE, "diagnostics": {"run": ["cem_stage"], "cem_pairs": 5, "seed": 1}}, "t.yaml")
    parse_sweep({**BASE, "evaluate": {"episodes": 4, "seeds": [0, 1]},
                 "diagnostics": {"run": ["plan_real", "cem_stage"], "plan_real_pairs": 8, "cem_pairs": 8}}, "t.yaml")


def test_malformed_yaml_and_missing_files(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nvariants: [lewm\n")
    with pytest.raises(InputError, match="malformed YAML at line"):
        load_sweep(bad)
    with pytest.raises(InputError, match="no such sweep file"):
        load_sweep(tmp_path / "absent.yaml")
    listing = tmp_path / "list.yaml"
    listing.write_text(yaml.safe_dump([1, 2]))
    with pytest.raises(InputError, match="mapping"):
        load_sweep(listing)


def test_a_task_without_implementation_is_refused(monkeypatch):
    import orchestrator.sweep as sweep_mod

    monkeypatch.setattr(sweep_mod, "_implemented_tasks",
                        lambda: {"pusht": "has no implementation in this checkout (module x is missing)"})
    err = refused(BASE, "task")
    assert "no implementation" in err.reason


def test_a_sweep_chooses_its_solver_and_bad_solver_settings_are_refused():
    """``evaluate.solver: {kind: ..., ...}`` picks the planner (no kind: the paper's CEM); an unknown
    solver, a value outside its range and the gradient solver with the oracle reference are refused."""
    from dalewm.planning.mppi import MPPIConfig

    graph = expand(parse_sweep({**BASE, "evaluate": {"episodes": 2, "seeds": [0], "references": ["greedy"],
                                                     "solver": {"kind": "mppi", "temperature": 0.5}}}, "t.yaml"))
    evals = [j for j in graph.of_kind("evaluate") if not j.config.is_reference]
    assert evals and all(j.config.solver == MPPIConfig(temperature=0.5) for j in evals)
    (ref,) = [j for j in graph.of_kind("evaluate") if j.config.is_reference]
    assert ref.config.solver is None and ref.config.warm_start is False  # a controller plans nothing
    for solver, part in (({"kind": "annealing"}, "evaluate.solver"),
                         ({"kind": "mppi", "temperature": 0}, "evaluate.solver.mppi"),
                         ({"kind": "gradient", "lr": -1}, "evaluate.solver.gradient"),
                         ({"kind": "icem", "noise_beta": 5}, "evaluate.solver.icem"),
                         ({"kind": "gradient"}, "evaluate")):
        with pytest.raises(InputError) as info:
            parse_sweep({**BASE, "evaluate": {"solver": solver}}, "t.yaml")  # references default to all three
        assert part in info.value.field, info.value


def test_training_settings_the_preset_does_not_fit_are_refused_in_the_sweep_file():
    error = refused({**BASE, "train": {**BASE["train"], "devices": 3}}, "train.devices")
    assert "tiny preset's batch of 32" in error.reason   # the preset's batch, resolved before the job graph
    assert parsed(train={**BASE["train"], "devices": 3, "batch_size": 30}).train.devices == 3
    assert parsed(train={**BASE["train"], "devices": 2}).train.devices == 2
