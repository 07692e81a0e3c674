"""sweeps/smoke.yaml end to end in local mode on the shared 2-CPU Ray session: collect, train, evaluate,
diagnose, aggregate and report; then a re-run reuses everything, and the query commands read the store."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import xarray as xr

from orchestrator.cli import main
from orchestrator.store import ResultStore

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def smoke_store(ray_session, tmp_path_factory):
    store = tmp_path_factory.mktemp("smoke") / "store"
    rc = main(["sweep", str(REPO / "sweeps" / "smoke.yaml"), "--store", str(store)])
    assert rc == 0
    return store


def test_every_job_is_done_and_every_array_opens_with_xarray(smoke_store):
    store = ResultStore(smoke_store)
    records = store.records()
    (sweep,) = store.sweeps()
    assert {j["id"] for j in sweep["jobs"]} == set(records)
    assert all(r["state"] == "done" for r in records.values()), [r["error"] for r in records.values() if r["error"]]
    kinds = {r["kind"] for r in records.values()}
    assert kinds == {"collect", "train", "evaluate", "diagnose", "aggregate"}
    for job_id, rec in records.items():
        for stage in rec["stages"]:
            ds = xr.open_zarr(str(smoke_store), group=store.stage_path(job_id, stage), consolidated=False)
            assert len(ds.variables) > 0
    tasks = {r["config"]["task"] for r in records.values() if r["kind"] == "evaluate"}
    assert tasks == {"tworoom", "reacher"}
    # the references: one evaluation per (dataset, reference), on the variants' episodes
    refs = sorted((r["config"]["task"], r["config"]["reference"]) for r in records.values()
                  if r["kind"] == "evaluate" and r["config"].get("reference") is not None)
    assert refs == sorted((t, n) for t in ("tworoom", "reacher") for n in ("oracle", "greedy", "random"))
    for task in ("tworoom", "reacher"):
        pairs = {json.dumps(store.stage(job_id, "evaluate").arrays["pairs"][1].tolist())
                 for job_id, r in records.items() if r["kind"] == "evaluate" and r["config"]["task"] == task}
        assert len(pairs) == 1  # every variant, epoch and reference ran the same episodes


def test_every_job_with_model_work_records_the_matmul_path_its_workers_ran(smoke_store):
    from dalewm import numerics

    records = ResultStore(smoke_store).records().values()
    model_jobs = [r for r in records if r["kind"] in ("train", "diagnose")
                  or (r["kind"] == "evaluate" and r["config"].get("reference") is None)]
    assert model_jobs
    # the Ray workers (trainer, model servers) chose their path as this process did, before torch loaded
    assert {r["provenance"]["numerics"] for r in model_jobs} == {numerics.path()}
    # jobs without model work (collection, the report, the model-free references) record none
    assert all(r["provenance"]["numerics"] is None for r in records if r["kind"] in ("collect", "aggregate")
               or r["config"].get("reference") in ("greedy", "random"))


def test_a_resumed_sweep_on_another_matmul_path_says_so(smoke_store):
    from dalewm import numerics
    from orchestrator.commands.sweep import mixed_numerics
    from orchestrator.job_graph import expand
    from orchestrator.sweep import load_sweep

    graph = expand(load_sweep(REPO / "sweeps" / "smoke.yaml"))
    records = ResultStore(smoke_store).records()
    assert mixed_numerics(graph, records, numerics.path()) is None
    other = numerics.DEFAULT if numerics.path() == numerics.OVERRIDE else numerics.OVERRIDE
    ran = sum(1 for r in records.values() if (r["provenance"] or {}).get("numerics"))
    warning = mixed_numerics(graph, records, other)
    assert f"finished jobs ran {ran} on {numerics.path()!r}, this run uses {other!r}" in warning
    assert "DALEWM_FAST_MATMUL" in warning and len(warning.splitlines()) == 1


def test_the_report_is_written_with_tables_and_figures(smoke_store):
    report = smoke_store / "reports" / "smoke" / "report.md"
    text = report.read_text()
    assert "### Online success (%)" in text and "reacher" in text and "tworoom" in text
    success = text.split("### Online success (%)")[1].split("\n### ")[0]
    rows = [ln for ln in success.splitlines() if ln.startswith("| ")]
    names = [ln.split(" | ")[0][2:] for ln in rows]
    assert names[:3] == ["variant", "lewm", "dalewm"]  # the references beside the variants, labelled
    assert names[3:6] == ["oracle (reference: ceiling)", "greedy (reference: floor)", "random (reference: floor)"]
    assert all(ln.count("(n=6)") == 2 for ln in rows[3:6])  # 3 episodes x 2 evaluation seeds on both tasks
    assert "Plan-Real Spearman (tworoom)" in text and "### Figures" in text
    # the noisy oracle at sigma 0 and 4 px beside the models: rank diagnostics respond, probes cannot
    calibration = text.split("### Calibration: the noisy oracle (tworoom)")[1].split("\n### ")[0]
    assert "| diagnostic | σ=0 | σ=4 | lewm | dalewm | responds to σ |" in calibration
    assert "| plan_real_spearman | +1.000 |" in calibration
    assert "| probe_r2_state | +1.000 | +1.000 |" in calibration and "no (identical)" in calibration
    assert "### State probe per output (tworoom)" in text and "perfect single-frame encoder (ceiling)" in text
    assert (smoke_store / "reports" / "smoke" / "smoke_learning_curves.png").is_file()
    # the unit rows behind the tables, as CSV beside the report: what the paired tests pair
    import pandas as pd

    from orchestrator.query import unit_rows

    units = pd.read_csv(smoke_store / "reports" / "smoke" / "units.csv")
    assert len(units) == sum(1 for _ in unit_rows(ResultStore(smoke_store))) and "[units.csv](units.csv)" in text
    assert set(units["arm"]) >= {"lewm", "dalewm", "noisy_oracle(sigma=4)", "greedy"}


def test_a_rerun_reuses_every_finished_job(smoke_store, capsys):
    before = {k: v["finished"] for k, v in ResultStore(smoke_store).records().items()}
    assert main(["sweep", str(REPO / "sweeps" / "smoke.yaml"), "--store", str(smoke_store)]) == 0
    out = capsys.readouterr()
    assert "0 jobs run" in out.out and "mixes matmul paths" not in out.err
    assert {k: v["finished"] for k, v in ResultStore(smoke_store).records().items()} == before


def test_status_query_and_compare_read_the_store(smoke_store, capsys, tmp_path):
    assert main(["status", "--store", str(smoke_store)]) == 0
    assert "smoke" in capsys.readouterr().out
    assert main(["query", "--store", str(smoke_store), "--metric", "online_success", "--format", "json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["eval_seed"] for r in rows} == {0, 1} and {r["epoch"] for r in rows} == {1, 2, None}
    refs = [r for r in rows if r["epoch"] is None]
    assert sorted({r["variant"] for r in refs}) == ["greedy", "oracle", "random"]
    assert all(r["train_seed"] is None for r in refs) and len(refs) == 3 * 2 * 2  # references x tasks x seeds
    assert main(["compare", "--store", str(smoke_store), "--baseline", "lewm", "--metric", "plan_real_spearman",
                 "--format", "csv"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("sweep,task,epoch,metric,real_cost,variant") and len(lines) > 1
    assert main(["report", "--store", str(smoke_store), "--out", str(tmp_path / "r")]) == 0
    assert (tmp_path / "r" / "report.md").is_file()


def test_a_moved_store_resumed_from_elsewhere_reruns_nothing_and_answers_the_same(smoke_store, capsys, tmp_path,
                                                                                  monkeypatch):
    """Records keep paths relative to the store's root: a copy in another directory, resumed through a
    relative --store from another working directory, reuses every job and gives the same query."""
    import shutil

    records = ResultStore(smoke_store).records()
    for rec in records.values():
        for path in json.dumps(rec["outputs"]).split('"'):
            assert not path.startswith("/"), (rec["label"], rec["outputs"])
    assert main(["query", "--store", str(smoke_store), "--format", "csv"]) == 0
    before = capsys.readouterr().out
    moved = tmp_path / "elsewhere" / "copy"
    shutil.copytree(smoke_store, moved)
    (tmp_path / "cwd").mkdir()
    monkeypatch.chdir(tmp_path / "cwd")
    assert main(["sweep", str(REPO / "sweeps" / "smoke.yaml"), "--store", "../elsewhere/copy"]) == 0
    out = capsys.readouterr().out
    assert "0 jobs run" in out and f"report: {moved.resolve()}/reports/smoke/report.md" in out
    assert {k: v["finished"] for k, v in ResultStore(moved).records().items()} == \
        {k: v["finished"] for k, v in records.items()}
    assert main(["query", "--store", "../elsewhere/copy", "--format", "csv"]) == 0
    assert capsys.readouterr().out == before
