"""tests/e2e/solver_grid.yaml end to end on the shared 2-CPU Ray session: a two-solver grid (CEM, iCEM)
evaluates every checkpoint and the oracle with both, diagnoses CEM-stage Spearman with both, and the
report's solver table and ``compare --baseline-solver`` pair the solvers on the same episodes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from orchestrator.cli import main
from orchestrator.job_graph import expand
from orchestrator.store import ResultStore
from orchestrator.sweep import parse_sweep

GRID = Path(__file__).resolve().parent / "solver_grid.yaml"


@pytest.fixture(scope="module")
def grid_store(ray_session, tmp_path_factory):
    store = tmp_path_factory.mktemp("grid") / "store"
    assert main(["sweep", str(GRID), "--store", str(store)]) == 0
    return store


def test_every_model_is_planned_and_diagnosed_by_each_solver(grid_store, capsys):
    store = ResultStore(grid_store)
    records = store.records()
    assert all(r["state"] == "done" for r in records.values()), [r["error"] for r in records.values() if r["error"]]
    assert main(["query", "--store", str(grid_store), "--format", "json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    success = {(r["variant"], r["solver"]) for r in rows if r["metric"] == "online_success"}
    assert success == {(v, s) for v in ("lewm", "dalewm", "oracle") for s in ("cem", "icem")} | {("greedy", None)}
    stage = {(r["variant"], r["solver"]) for r in rows if r["metric"] == "cem_stage_spearman_mid"}
    assert stage == {(v, s) for v in ("lewm", "dalewm") for s in ("cem", "icem")}
    assert {r["solver"] for r in rows if r["metric"] == "plan_real_spearman"} == {None}
    for job_id, rec in records.items():
        if rec["kind"] == "diagnose":
            attrs = store.stage(job_id, "cem_stage").attrs
            assert attrs["stage_iterations"] == {"random": 0, "mid": 1, "elite": 2}
            assert attrs["solver"]["kind"] == rec["label"].rsplit(" ", 1)[1]
    # the grid's CEM jobs are exactly those of the same sweep with that CEM alone
    data = yaml.safe_load(GRID.read_text())
    alone = expand(parse_sweep({**data, "evaluate": {**data["evaluate"], "solver": data["evaluate"]["solver"][0]}},
                               "alone.yaml"))
    assert {j.id for j in alone.jobs if j.kind != "aggregate"} <= set(records)


def test_the_report_has_the_solver_table(grid_store):
    text = (grid_store / "reports" / "solver_grid" / "report.md").read_text()
    section = text.split("### Online success per solver (%)")[1].split("\n### ")[0]
    assert "| task | variant | cem | icem |" in section and "candidates scored per plan: cem 48, icem 48" in section
    rows = [ln for ln in section.splitlines() if ln.startswith("| tworoom |")]
    assert [ln.split(" | ")[1] for ln in rows[:3]] == ["lewm", "dalewm", "oracle (reference: ceiling)"]
    assert sum(1 for ln in rows if "| icem | " in ln and "n=4" in ln) == 3   # each paired with cem on 4 episodes
    assert "CEM-stage Spearman per solver" in section
    timing = section.split("Evaluation seconds per plan")[1].split("CEM-stage Spearman per solver")[0]
    timed = [ln for ln in timing.splitlines() if ln.startswith("| tworoom |")]
    assert [ln.split(" | ")[1] for ln in timed] == ["lewm", "dalewm", "oracle (reference: ceiling)"]
    assert all(ln.count(" plans)") == 2 for ln in timed)   # both solvers timed from the jobs' plans


def test_compare_takes_a_solver_as_the_baseline(grid_store, capsys):
    assert main(["compare", "--store", str(grid_store), "--baseline-solver", "cem", "--metric", "online_success",
                 "--format", "csv"]) == 0
    lines = capsys.readouterr().out.splitlines()
    header = lines[0].split(",")
    cells = [dict(zip(header, ln.split(","))) for ln in lines[1:]]
    assert sorted((c["variant"], c["solver"], c["baseline"], c["n"]) for c in cells) == [
        (v, "icem", "cem", "4") for v in ("dalewm", "lewm", "oracle")]
    assert main(["compare", "--store", str(grid_store), "--baseline-solver", "mppi"]) == 2
    assert "solvers there: cem, icem" in capsys.readouterr().err
    assert main(["compare", "--store", str(grid_store), "--baseline", "lewm", "--metric", "online_success",
                 "--format", "json"]) == 0
    variants = json.loads(capsys.readouterr().out)
    assert sorted((d["variant"], d["solver"]) for d in variants) == [("dalewm", "cem"), ("dalewm", "icem")]
