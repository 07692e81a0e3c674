"""The read model: a store's sweeps and records read once as typed jobs, and the frame's columns taken from
the typed configurations (the loss weights from the training objective's fields)."""

from __future__ import annotations

import json

import pytest

from dalewm.model.objective import VARIANTS
from orchestrator import open_store
from orchestrator.cli import main
from orchestrator.job_graph import CONFIG_TYPES, JobKind
from orchestrator.query import COLUMNS
from orchestrator.read_model import WEIGHT_COLUMNS, read
from orchestrator.store import ResultStore
from tests.orchestrator.synthetic import SWEEP, fill

HEADS = {**SWEEP, "variants": {"lewm": {}, "all_heads": {}}, "train": {"seeds": [0], "epochs": 1, "checkpoints": "all"}}
FRAME_COLUMNS = ["sweep", "task", "variant", "arm", "alpha", "beta", "lambda_sig", "reward_weight", "value_weight",
                 "train_seed", "epoch", "solver", "eval_seed", "metric", "real_cost", "value", "n", "undefined", "stage",
                 "preset", "job"]


@pytest.fixture(scope="module")
def heads(tmp_path_factory):
    """LeWM and all_heads (every loss weight non-zero: reward 0.05, value 0.01), one training seed."""
    return fill(tmp_path_factory.mktemp("heads") / "s", sweep=HEADS)


def test_the_frame_has_every_column_filled_from_the_typed_configs(heads):
    store, graph = heads
    frame = open_store(store.root).frame()
    assert list(frame.columns) == FRAME_COLUMNS == list(COLUMNS)
    evaluation = next(j for j in graph.of_kind(JobKind.EVALUATE) if not j.config.is_reference
                      and graph.by_id()[j.config.train].config.objective.variant == "all_heads")
    success = store.stage(evaluation.id, "evaluate").arrays["success"][1]
    row = frame[(frame["job"] == evaluation.id) & (frame["eval_seed"] == 0)].to_dict("records")
    assert row == [{"sweep": "synth", "task": "pusht", "variant": "all_heads", "arm": "all_heads", "alpha": 0.1,
                    "beta": 0.1, "lambda_sig": 0.09, "reward_weight": 0.05, "value_weight": 0.01, "train_seed": 0,
                    "epoch": 1, "solver": "cem", "eval_seed": 0, "metric": "online_success", "real_cost": None,
                    "value": pytest.approx(100.0 * success[0].mean()), "n": 4, "undefined": 0, "stage": "evaluate",
                    "preset": "tiny", "job": evaluation.id}]
    oracle = frame[frame["variant"] == "oracle"].to_dict("records")[0]
    assert {c: oracle[c] for c in ("arm", *WEIGHT_COLUMNS.values(), "train_seed", "epoch")} == {
        "arm": "oracle", **dict.fromkeys(WEIGHT_COLUMNS.values()), "train_seed": None, "epoch": None}
    assert list(open_store(store.root).frame(units=True).columns) == [*FRAME_COLUMNS, "unit"]


def test_the_weight_columns_are_the_training_objectives_fields(heads):
    store, graph = heads
    objective = graph.of_kind(JobKind.TRAIN)[0].config.objective
    assert set(WEIGHT_COLUMNS) == set(type(objective).model_fields) - {"variant"}
    assert WEIGHT_COLUMNS == {"lambda_sig": "lambda_sig", "alpha": "alpha", "beta": "beta",
                              "reward": "reward_weight", "value": "value_weight"}
    assert len(set(COLUMNS)) == len(COLUMNS)   # no weight takes a row column's name (``value``)


def test_the_reward_and_value_weights_of_all_heads_are_queryable_and_never_the_metric_value(heads, capsys):
    store, _ = heads
    weights = VARIANTS["all_heads"].weights
    assert (weights["reward"], weights["value"]) == (0.05, 0.01)
    for where in ("reward_weight=0.05", "value_weight=0.01"):
        assert main(["query", "--store", str(store.root), "--where", where, "--format", "json"]) == 0
        rows = json.loads(capsys.readouterr().out)
        assert rows and {r["variant"] for r in rows} == {"all_heads"}
    assert len(open_store(store.root).frame("online_success", reward_weight=0.05)) == 2   # its evaluation seeds
    loss = open_store(store.root).frame("loss_total", value_weight=0.01).to_dict("records")
    assert [(r["variant"], r["value"]) for r in loss] == [("all_heads", pytest.approx(1.0 + 0.1))]   # the loss
    assert set(open_store(store.root).frame("online_success", variant="lewm")["value_weight"]) == {0.0}
    assert main(["query", "--store", str(store.root), "--where", "reward=0.05"]) == 2
    assert "--where: reward: unknown key" in capsys.readouterr().err


def test_the_read_model_types_every_job_and_the_report_reads_the_store_once(heads, tmp_path, monkeypatch):
    from orchestrator.report import write_report

    store, graph = heads
    model = read(store)
    (stored,) = model.sweeps
    assert [j.id for j in stored.jobs] == [j.id for j in graph.jobs]
    for job in stored.jobs:
        assert isinstance(job.kind, JobKind) and isinstance(job.config, CONFIG_TYPES[job.kind])
        assert job.config == graph.by_id()[job.id].config and job.done and job.record["id"] == job.id
    assert read(model) is model
    calls = {"records": 0, "sweeps": 0}
    for name in calls:
        def counted(self, *a, _name=name, _orig=getattr(ResultStore, name), **k):
            calls[_name] += 1
            return _orig(self, *a, **k)
        monkeypatch.setattr(ResultStore, name, counted)
    write_report(ResultStore(store.root), tmp_path / "r")
    assert calls == {"records": 1, "sweeps": 1}
