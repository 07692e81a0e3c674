"""Grids of solvers: sweep validation and expansion (one job per solver, a single-solver sweep's jobs those
of its one-entry grid), the CEM-stage diagnostics' solver (and its older stored form), solver labels as a
query coordinate, ``compare`` per solver and against a baseline solver, the report's solver table, and the
shipped planners sweeps."""

from __future__ import annotations

import json
import zlib
from pathlib import Path

import numpy as np
import pytest

from dalewm.diagnostics.config import DiagnosticsConfig
from dalewm.errors import InputError
from dalewm.planning.cem import CEMConfig
from dalewm.planning.icem import ICEMConfig
from dalewm.planning.mppi import MPPIConfig
from dalewm.results import PerUnit, StageResult
from dalewm.model.objective import VARIANTS
from orchestrator.job_graph import diagnose_configs, expand, is_reference_job, solver_labels
from orchestrator.query import (compare, compare_solvers, filter_rows, format_compare, load_rows, parse_where,
                                unit_samples)
from orchestrator.report import write_report
from orchestrator.stats import MCNEMAR, compare_table
from orchestrator.store import ResultStore
from orchestrator.sweep import load_sweep, parse_sweep
from tests.orchestrator.synthetic import plan_real_stage, reference_stage, success_stage, train_stage, write_jobs
from tests.orchestrator.test_sweep import BASE

SWEEPS = Path(__file__).resolve().parents[2] / "sweeps"

CEM = {"samples": 16, "iterations": 2, "elites": 4}
GRID = [CEM, {"kind": "icem", **CEM, "samples": 20}, {"kind": "mppi", **CEM}, {"kind": "gradient", "restarts": 4},
        {**CEM, "goal_start": True}]
GRID_SWEEP = {**BASE, "variants": {"lewm": {}, "dalewm": {}}, "train": {"seeds": [0], "epochs": 1},
              "evaluate": {"episodes": 2, "seeds": [0], "solver": GRID},
              "diagnostics": {"run": ["plan_real", "cem_stage"], "plan_real_pairs": 3, "candidates": 8, "cem_pairs": 3}}


def _parse(data) -> object:
    return parse_sweep(data, "t.yaml")


def test_a_single_solver_and_a_one_entry_grid_make_the_same_jobs():
    one = expand(_parse(BASE))
    listed = expand(_parse({**BASE, "evaluate": {**BASE["evaluate"], "solver": [BASE["evaluate"]["solver"]]}}))
    assert [(j.id, j.label) for j in one.jobs] == [(j.id, j.label) for j in listed.jobs]
    for job in one.of_kind("evaluate"):  # one solver: no solver in the label, only the planners name one
        assert job.label.endswith("evaluate")
        assert (job.config.solver is None) == (job.config.reference in ("greedy", "random"))
    for job in one.of_kind("diagnose"):  # the evaluation's CEM is the CEM-stage solver, with no label
        assert job.config.diagnostics.solver == CEMConfig(**BASE["evaluate"]["solver"])
        assert job.label.endswith("diagnose")


def test_a_grid_evaluates_each_model_with_every_solver_that_can_plan_it():
    graph = expand(_parse(GRID_SWEEP))
    assert len({j.id for j in graph.jobs}) == len(graph.jobs)
    trains = {j.id: j.config.objective.variant for j in graph.of_kind("train")}
    evaluated: dict[str, list[str]] = {}
    for job in graph.of_kind("evaluate"):
        owner = job.config.reference or trains[job.config.train]
        evaluated.setdefault(owner, []).append(job.label.rsplit("evaluate", 1)[1].strip())
    assert evaluated == {"lewm": ["cem", "icem", "mppi", "gradient"],
                         "dalewm": ["cem", "icem", "mppi", "gradient", "cem(goal_start)"],   # its goal-action head
                         "oracle": ["cem", "icem", "mppi"],        # no gradient, no goal head
                         "greedy": [""], "random": [""]}
    # one diagnose job per sampling solver; the first also runs the diagnostics that use no solver
    for train_id, variant in trains.items():
        jobs = [j for j in graph.of_kind("diagnose") if j.config.train == train_id]
        kinds = [j.config.diagnostics.solver.kind for j in jobs]
        assert kinds == (["cem", "icem", "mppi"] + (["cem"] if variant == "dalewm" else []))
        assert [j.config.run for j in jobs] == [["plan_real", "cem_stage"]] + [["cem_stage"]] * (len(jobs) - 1)
        assert jobs[0].config.diagnostics.solver == CEMConfig(**CEM)  # the evaluation's CEM, planning once per pair
        assert jobs[1].config.diagnostics.solver == ICEMConfig(**{**CEM, "samples": 20})
        if variant == "dalewm":
            assert jobs[-1].config.diagnostics.solver.goal_start
    # the CEM entry's jobs are those of a sweep with that CEM alone (minus what only the grid adds)
    alone = expand(_parse({**GRID_SWEEP, "evaluate": {**GRID_SWEEP["evaluate"], "solver": CEM}}))
    assert {j.id for j in alone.jobs if j.kind != "aggregate"} <= {j.id for j in graph.jobs}


@pytest.mark.parametrize("evaluate, field, reason", [
    ({"solver": []}, "evaluate.solver", "an empty list"),
    ({"solver": [CEM, CEM]}, "evaluate.solver", "entry 1 repeats entry 0"),
    ({"solver": [CEM, {"kind": "mppi", "temperature": 0}]}, "evaluate.solver[1].mppi", "temperature"),
    ({"solver": [CEM, {"kind": "annealing"}]}, "evaluate.solver[1]", "annealing"),
    ({"solver": [{**CEM, "goal_start": True}]}, "evaluate.solver", "the oracle has no goal-action head"),
    ({"solver": [{"kind": "gradient"}, {**CEM, "goal_start": True}]}, "evaluate.solver", "differentiable"),
    ({"solver": [{**CEM, "goal_start": True}], "references": ["greedy"]}, "evaluate.solver",
     "no solver plans variant lewm"),
])
def test_bad_solver_grids_are_one_error_naming_the_entry(evaluate, field, reason):
    with pytest.raises(InputError) as info:
        _parse({**GRID_SWEEP, "evaluate": {"episodes": 2, "seeds": [0], **evaluate}})
    assert info.value.field == field and reason in info.value.reason, info.value
    assert "\n" not in str(info.value)


def test_a_grid_entry_that_plans_nothing_and_a_diagnostics_solver_that_cannot_plan_are_refused():
    with pytest.raises(InputError, match=r"evaluate.solver\[1\]: plans nothing in this sweep: goal_start"):
        _parse({**GRID_SWEEP, "variants": {"lewm": {}},
                "evaluate": {"episodes": 2, "seeds": [0], "solver": [CEM, {**CEM, "goal_start": True}]}})
    with pytest.raises(InputError, match="diagnostics.solver: cannot plan variant lewm"):
        _parse({**GRID_SWEEP, "diagnostics": {**GRID_SWEEP["diagnostics"],
                                              "solver": {"kind": "icem", "goal_start": True}}})
    with pytest.raises(InputError, match="diagnostics.solver: unknown kind 'gradient'"):   # it samples nothing
        _parse({**GRID_SWEEP, "diagnostics": {**GRID_SWEEP["diagnostics"], "solver": {"kind": "gradient"}}})
    with pytest.raises(InputError, match="diagnostics.var_scale: unknown key"):   # sizes are the solver's own
        _parse({**GRID_SWEEP, "diagnostics": {**GRID_SWEEP["diagnostics"], "var_scale": 2.0}})


def test_the_cem_stage_plans_with_each_sampling_solver_of_the_grid_or_the_named_one():
    configs = diagnose_configs(_parse(GRID_SWEEP), VARIANTS["lewm"])
    assert [c.solver for c in configs] == [CEMConfig(**CEM), ICEMConfig(**{**CEM, "samples": 20}), MPPIConfig(**CEM)]
    own = _parse({**GRID_SWEEP, "diagnostics": {**GRID_SWEEP["diagnostics"], "solver": {"kind": "mppi", **CEM}}})
    (only,) = diagnose_configs(own, VARIANTS["dalewm"])
    assert only.solver == MPPIConfig(**CEM)
    no_stage = _parse({**GRID_SWEEP, "diagnostics": {**GRID_SWEEP["diagnostics"], "run": ["plan_real"]}})
    (first,) = diagnose_configs(no_stage, VARIANTS["dalewm"])
    assert first.solver == CEMConfig(**CEM) and first.horizon == 5   # plan_real's candidates: its horizon
    # one plan per pair: the diagnostics' solver executes its whole horizon whatever the evaluation's stride
    stride = _parse({**GRID_SWEEP, "evaluate": {"episodes": 2, "seeds": [0], "solver": {**CEM, "receding_horizon": 2}}})
    assert diagnose_configs(stride, VARIANTS["lewm"])[0].solver == CEMConfig(**CEM)


def test_the_stored_diagnostics_hold_one_solver_and_older_stores_read_as_their_cem():
    from orchestrator.query import _stage_solver_dict

    icem = DiagnosticsConfig(solver=ICEMConfig(samples=80, iterations=6, elites=8))
    assert icem.to_dict()["solver"]["kind"] == "icem" and icem.resolved_mid_iteration == 3
    assert DiagnosticsConfig.model_validate(icem.to_dict()) == icem
    assert DiagnosticsConfig().to_dict()["solver"] == CEMConfig().to_dict()
    assert not {"samples", "iterations", "elites", "var_scale", "horizon"} & set(DiagnosticsConfig().to_dict())
    with pytest.raises(ValueError, match=r"mid_iteration must be in \[0, 6\)"):
        DiagnosticsConfig(solver=ICEMConfig(samples=80, iterations=6, elites=8), mid_iteration=6)
    # a store written before: flat CEM sizes, and a solver only where it was not that CEM
    current = DiagnosticsConfig(solver=CEMConfig(samples=32, iterations=4, elites=6, horizon=3, receding_horizon=3))
    older = {k: v for k, v in current.to_dict().items() if k != "solver"}
    older.update(samples=32, iterations=4, elites=6, var_scale=1.0, horizon=3)
    assert _stage_solver_dict(older) == _stage_solver_dict(current.to_dict()) == current.solver.to_dict()
    older_icem = {**older, "samples": 300, "iterations": 30, "elites": 30, "horizon": 5,
                  "solver": icem.solver.to_dict()}
    assert _stage_solver_dict(older_icem) == icem.solver.to_dict()
    assert _stage_solver_dict({"solver": {"kind": "annealing"}}) is None   # another version's: no solver column


def test_solver_labels_name_what_tells_the_solvers_apart():
    configs = [CEMConfig(), CEMConfig(goal_start=True), CEMConfig(samples=100, iterations=90), ICEMConfig(),
               MPPIConfig(temperature=0.5)]
    labels = list(solver_labels([c.to_dict() for c in configs]).values())
    assert labels == ["cem(samples=300,iterations=30)", "cem(goal_start,samples=300,iterations=30)",
                      "cem(samples=100,iterations=90)", "icem", "mppi"]
    assert list(solver_labels([CEMConfig().to_dict(), CEMConfig(goal_start=True).to_dict()]).values()) == \
        ["cem", "cem(goal_start)"]
    assert list(solver_labels([CEMConfig().to_dict()]).values()) == ["cem"]  # a single-solver sweep: as before


@pytest.mark.parametrize("task", ["tworoom", "pusht"])
def test_the_planner_sweeps_reuse_the_cpu_sweeps_jobs_at_matched_budgets(task):
    planners, cpu = load_sweep(SWEEPS / f"planners_{task}.yaml"), load_sweep(SWEEPS / f"{task}_cpu.yaml")
    graph, base = expand(planners), expand(cpu)
    base_ids = {j.id for j in base.jobs}
    assert {j.id for j in graph.jobs if j.kind in ("collect", "train")} == \
        {j.id for j in base.jobs if j.kind in ("collect", "train")}        # the same checkpoints
    cem = [j for j in graph.jobs if j.kind in ("evaluate", "diagnose") and j.label.endswith((" cem", "evaluate"))]
    assert cem and {j.id for j in cem} <= base_ids                          # the CEM's results reused
    budgets = {s.kind + ("+goal" if s.goal_start else ""): s.candidates_per_plan for s in planners.solvers}
    assert set(budgets) == {"cem", "icem", "mppi", "gradient", "cem+goal"}
    assert max(budgets.values()) - min(budgets.values()) <= 0.001 * max(budgets.values())
    assert len({(s.horizon, s.receding_horizon) for s in planners.solvers}) == 1
    oracle = [j.config.solver.kind for j in graph.of_kind("evaluate") if j.config.reference == "oracle"]
    assert oracle == ["cem", "icem", "mppi"]
    goal = [j for j in graph.of_kind("evaluate") if j.config.solver is not None and j.config.solver.goal_start]
    assert goal and all(j.label.split()[1] == "dalewm" for j in goal)


# -- a synthetic store of a two-solver grid -------------------------------------------------------------------

TWO = {**BASE, "name": "grid", "variants": {"lewm": {}, "dalewm": {}}, "train": {"seeds": [0, 1, 2], "epochs": 1},
       "evaluate": {"episodes": 6, "seeds": [0], "references": ["oracle", "greedy"],
                    "solver": [CEM, {"kind": "mppi", **CEM}]},
       "diagnostics": {"run": ["plan_real", "cem_stage"], "plan_real_pairs": 5, "candidates": 8, "cem_pairs": 5}}
SOLVER_EFFECT = {"cem": 0.0, "mppi": 0.25}
PAIRS = np.array([[0, 1, 25], [0, 3, 27], [1, 0, 24], [1, 2, 26], [2, 5, 29]])


def _rng(*salt) -> np.random.Generator:
    return np.random.default_rng([zlib.crc32(repr(salt).encode())])


def _success(job, p: float, *salt) -> StageResult:
    """Success at rate ``p``; a solved episode succeeds at raw step 3 (inside its first plan), an unsolved one
    runs to the budget (50 raw steps: two plans of 5 blocks of 5 steps)."""
    r = success_stage(job, _rng(*salt), p)
    r.add_array("steps_to_success", ("eval_seed", "episode"), np.where(r.arrays["success"][1] > 0, 3, -1))
    return r


def _cem_stage(kind: str, train) -> StageResult:
    r = StageResult("cem_stage", attrs={"diagnostic": "cem_stage", "real_cost": "paper", "stages": ["random", "mid",
                                                                                                    "elite"]})
    rho = np.clip(_rng(kind, train.config.objective.variant, train.config.seed).normal(0.2 + SOLVER_EFFECT[kind], 0.1,
                                                                             (len(PAIRS), 3)), -1, 1)
    r.add_array("pairs", ("pair", "pair_field"), PAIRS)
    r.add_array("spearman", ("pair", "stage"), rho)
    r.add_array("real_distinct", ("pair", "stage"), np.full((len(PAIRS), 3), 8))
    for j, stage in enumerate(("random", "mid", "elite")):
        r.add_metric(f"cem_stage_spearman_{stage}", rho[:, j].mean(), len(PAIRS), PerUnit("spearman", {"stage": stage}))
    return r


def fill_grid(store_dir) -> ResultStore:
    """Every job of ``TWO`` done: success and CEM-stage Spearman shifted by solver (``SOLVER_EFFECT``)."""
    def stages_of(job, by):
        if job.kind == "train":
            return [train_stage(job)]
        if job.kind == "evaluate" and job.config.reference == "greedy":
            return [reference_stage(job)]
        if job.kind == "evaluate":
            kind = job.config.solver.kind
            owner = job.config.reference or by[job.config.train].config.objective.variant
            seed = -1 if job.config.reference else by[job.config.train].config.seed
            return [_success(job, 0.4 + SOLVER_EFFECT[kind] + 0.1 * (owner == "dalewm"), kind, owner, seed)]
        if job.kind == "diagnose":
            t = by[job.config.train]
            kind = job.config.diagnostics.solver.kind
            return ([plan_real_stage(job, t)] if "plan_real" in job.config.run else []) + [_cem_stage(kind, t)]
        return []

    return write_jobs(store_dir, TWO, "grid.yaml", stages_of)[0]


@pytest.fixture(scope="module")
def grid_store(tmp_path_factory):
    return fill_grid(tmp_path_factory.mktemp("grid") / "s")


def test_rows_carry_the_solver_of_evaluations_and_of_cem_stage_only(grid_store):
    rows = load_rows(grid_store)
    success = filter_rows(rows, "online_success")
    assert {(r["variant"], r["solver"]) for r in success} == {
        (v, s) for v in ("lewm", "dalewm", "oracle") for s in ("cem", "mppi")} | {("greedy", None)}
    assert {r["solver"] for r in filter_rows(rows, "cem_stage_spearman_mid")} == {"cem", "mppi"}
    assert {r["solver"] for r in filter_rows(rows, "plan_real_spearman")} == {None}
    assert len(filter_rows(rows, "online_success", parse_where(["solver=mppi", "variant=lewm"]))) == 3


def test_compare_pairs_variants_per_solver(grid_store):
    rows = [r for r in compare(grid_store, "lewm", "online_success")]
    assert sorted((r.solver, r.comparison.variant) for r in rows) == [("cem", "dalewm"), ("mppi", "dalewm")]
    assert all(r.comparison.seeds == 3 and r.comparison.n == 3 * 6 for r in rows)
    assert {r.to_dict()["solver"] for r in rows} == {"cem", "mppi"}


def test_compare_solvers_pairs_the_same_episodes_and_checkpoint_against_the_baseline_solver(grid_store):
    rows = compare_solvers(grid_store, "cem", "online_success")
    assert sorted((r.arm, r.comparison.variant, r.comparison.baseline) for r in rows) == [
        ("dalewm", "mppi", "cem"), ("lewm", "mppi", "cem"), ("oracle", "mppi", "cem")]
    samples = unit_samples(grid_store, "online_success")
    for row in rows:
        arms = samples[("grid", "pusht", row.epoch, "online_success")][row.arm]
        by = {s: {tuple(k for k in key if k[0] != "solver"): v for key, v in arms.items() if ("solver", s) in key}
              for s in ("cem", "mppi")}
        expected = compare_table(by, "cem", units="episodes")[0]
        assert row.comparison.diff == pytest.approx(expected.diff) and row.comparison.n == expected.n
        assert row.comparison.p_t == pytest.approx(expected.p_t)
        assert row.to_dict()["variant"] == row.arm and row.to_dict()["solver"] == "mppi"
    lewm = next(r for r in rows if r.arm == "lewm").comparison
    assert (lewm.test, lewm.seeds, lewm.n) == ("across seeds", 3, 3 * 6)
    oracle = next(r for r in rows if r.arm == "oracle").comparison
    assert (oracle.test, oracle.n) == (MCNEMAR, 6)   # no training seed: success on the same episodes, McNemar
    text = format_compare(rows, "table")
    assert "solver" in text.splitlines()[0] and "x 1 solver (mppi)" in text and "against cem" in text
    stage = compare_solvers(grid_store, "cem", "cem_stage_spearman_mid")
    assert {r.arm for r in stage} == {"lewm", "dalewm"} and all(r.comparison.n == 3 * 5 for r in stage)
    assert all(r.comparison.diff == pytest.approx(SOLVER_EFFECT["mppi"], abs=0.15) for r in stage)
    assert not compare_solvers(grid_store, "cem", "plan_real_spearman")    # it uses no solver


def test_the_report_shows_the_solver_table_and_keeps_its_other_tables_on_the_primary_solver(grid_store, tmp_path):
    text = write_report(grid_store, tmp_path / "r").read_text()
    section = text.split("### Online success per solver (%)")[1].split("\n### ")[0]
    header = next(ln for ln in section.splitlines() if ln.startswith("| task | variant |"))
    assert header == "| task | variant | cem | mppi |"
    names = [ln.split(" | ")[1] for ln in section.splitlines() if ln.startswith("| pusht |")]
    assert names[:3] == ["lewm", "dalewm", "oracle (reference: ceiling)"] and "greedy (reference: floor)" not in names
    paired = [ln for ln in section.splitlines() if ln.startswith("| pusht |") and "| mppi | " in ln]
    assert len(paired) == 3 and all("p=" in ln for ln in paired)
    assert "candidates scored per plan: cem 32, mppi 32" in section and "Paired against `cem`" in section
    assert "Holm: across this table's tests of each task (pusht: 3)" in section
    assert "| task | variant | cem | mppi |" in section.split("CEM-stage Spearman per solver")[1]
    success = text.split("### Online success (%)")[1].split("\n### ")[0]
    lewm = next(ln for ln in success.splitlines() if ln.startswith("| lewm |"))
    cem = [r for r in load_rows(grid_store) if r["metric"] == "online_success" and r["variant"] == "lewm"
           and r["solver"] == "cem"]
    assert f"{np.mean([r['value'] for r in cem]):.1f}" in lewm               # the primary solver's success
    assert "are under `cem`" in text.split("### Primary endpoints")[1]


def test_episode_plans_counts_the_plans_an_episode_made_before_success_or_the_budget():
    from orchestrator.plan_times import episode_plans

    # 25 raw steps per plan (5 blocks of 5): success at 10 -> 1, 25 -> 1, 26 -> 2, never -> budget 50 -> 2
    assert episode_plans(np.array([[10, -1], [26, 25]]), budget=50, solver=CEMConfig(receding_horizon=5)) == 6
    assert episode_plans(np.array([[1, -1]]), budget=60, solver=CEMConfig(receding_horizon=2)) == 1 + 6


def test_the_solver_table_shows_seconds_per_plan_from_the_jobs_time_and_plans(grid_store, tmp_path):
    from orchestrator.plan_times import plan_times

    assert (CEMConfig(**CEM).receding_horizon, MPPIConfig(**CEM).receding_horizon) == (5, 5)
    assert parse_sweep(TWO, "t.yaml").evaluate.budget == 50
    times = plan_times(grid_store)
    assert {k[2:] for k in times} == {(a, s) for a in ("lewm", "dalewm", "oracle") for s in ("cem", "mppi")}
    for (sweep, task, arm, solver), t in times.items():
        rows = [r for r in load_rows(grid_store) if r["metric"] == "online_success" and r["variant"] == arm
                and r["solver"] == solver]
        solved = sum(r["value"] / 100.0 * r["n"] for r in rows)
        episodes = sum(r["n"] for r in rows)
        assert t.jobs == len(rows) == (1 if arm == "oracle" else 3)
        assert t.plans == round(solved * 1 + (episodes - solved) * 2)      # 1 plan when solved, else 2
        assert t.per_plan == pytest.approx(0.1 * t.jobs / t.plans)          # the synthetic jobs took 0.1 s
    text = write_report(grid_store, tmp_path / "r").read_text()
    section = text.split("Evaluation seconds per plan")[1].split("CEM-stage Spearman per solver")[0]
    lewm = times[("grid", "pusht", "lewm", "mppi")]
    cell = f"{lewm.per_plan:.2f} s ({32 / lewm.per_plan:,.0f}/s; {lewm.plans} plans)"
    assert any(ln.startswith("| pusht | lewm |") and ln.rstrip(" |").endswith(cell) for ln in section.splitlines())
    assert "| pusht | oracle (reference: ceiling) |" in section and "greedy" not in section


def test_compare_cli_takes_a_baseline_solver_and_refuses_unknown_ones(grid_store, capsys):
    from orchestrator import open_store
    from orchestrator.cli import main

    assert main(["compare", "--store", str(grid_store.root), "--baseline-solver", "cem", "--metric",
                 "online_success", "--format", "json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert sorted((d["variant"], d["solver"], d["baseline"]) for d in data) == [
        ("dalewm", "mppi", "cem"), ("lewm", "mppi", "cem"), ("oracle", "mppi", "cem")]
    assert main(["compare", "--store", str(grid_store.root), "--baseline-solver", "icem"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--baseline-solver: icem: no results of this solver" in err
    assert "solvers there: cem, mppi" in err
    assert main(["compare", "--store", str(grid_store.root), "--baseline-solver", "cem", "--metric",
                 "plan_real_spearman"]) == 2
    assert "uses no solver" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:  # one baseline or the other
        main(["compare", "--store", str(grid_store.root), "--baseline", "lewm", "--baseline-solver", "cem"])
    assert info.value.code == 2 and "not allowed with argument" in capsys.readouterr().err
    frame = open_store(grid_store.root).compare(baseline_solver="cem", metric="online_success")
    assert sorted(frame["variant"]) == ["dalewm", "lewm", "oracle"] and set(frame["solver"]) == {"mppi"}
    with pytest.raises(ValueError, match="exactly one"):
        open_store(grid_store.root).compare("lewm", baseline_solver="cem")


def test_compare_takes_one_sweep_of_a_store_that_two_sweeps_share(tmp_path, capsys):
    from orchestrator import open_store
    from orchestrator.cli import main

    store = fill_grid(tmp_path / "s")
    alone = {**TWO, "name": "grid_cem", "evaluate": {**TWO["evaluate"], "solver": CEM}}
    graph = expand(parse_sweep(alone, "cem.yaml"))
    assert {j.id for j in graph.jobs if j.kind != "aggregate"} <= set(store.records())  # every job is done
    store.write_sweep(graph, alone, "cem.yaml")
    both = compare(store, "lewm", "online_success")
    assert sorted((r.sweep, r.solver) for r in both) == [("grid", "cem"), ("grid", "mppi"), ("grid_cem", "cem")]
    assert {r.comparison.family for r in both} == {3}
    one = compare(store, "lewm", "online_success", sweeps=["grid"])
    assert sorted(r.solver for r in one) == ["cem", "mppi"] and {r.comparison.family for r in one} == {2}
    assert "2 sweeps (grid, grid_cem)" in format_compare(both, "table")
    assert main(["compare", "--store", str(store.root), "--baseline-solver", "cem", "--sweep", "grid",
                 "--metric", "online_success", "--format", "json"]) == 0
    assert {d["sweep"] for d in json.loads(capsys.readouterr().out)} == {"grid"}
    frame = open_store(store.root).compare("lewm", "online_success", sweeps=["grid_cem"])
    assert list(frame["sweep"]) == ["grid_cem"] and list(frame["family"]) == [1]
    assert main(["compare", "--store", str(store.root), "--baseline", "lewm", "--sweep", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--sweep: nope: no such sweep in the store; known: grid, grid_cem" in err


def test_references_are_planned_once_per_solver_in_a_grid():
    graph = expand(parse_sweep(dict(TWO), "grid.yaml"))
    refs = [j for j in graph.of_kind("evaluate") if is_reference_job(j)]
    assert sorted((j.config.reference, j.config.solver.kind if j.config.solver else None) for j in refs) == [
        ("greedy", None), ("oracle", "cem"), ("oracle", "mppi")]
