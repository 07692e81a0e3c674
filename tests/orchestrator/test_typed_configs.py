"""One declaration per parameter: the sweep schema, the job graph, the workers and the CLI carry dalewm's
typed configs, so a field is declared once and travels from a sweep file to the code that uses it."""

from __future__ import annotations

import json
import re
from pathlib import Path

import jsonschema
import pytest
import torch
import yaml

from dalewm.training.config import TrainConfig, TrainSettings
from orchestrator.cli import main
from orchestrator.job_graph import CONFIG_TYPES, JobKind, expand, job_config
from orchestrator.job_kinds import KINDS
from orchestrator.sweep import load_sweep, parse_sweep

ROOT = Path(__file__).resolve().parents[2]
SWEEPS = sorted((ROOT / "sweeps").rglob("*.yaml"))   # sweeps/paper/ too
BASE = {"name": "t", "task": "tworoom", "preset": "tiny", "dataset": {"episodes": 300, "max_steps": 40},
        "variants": {"lewm": {}, "dalewm": {"beta": [0.1, 0.3]}}, "train": {"epochs": 2, "checkpoints": "all"},
        "evaluate": {"episodes": 2, "seeds": [0, 1], "solver": {"samples": 16, "iterations": 2, "elites": 4}},
        "diagnostics": {"run": ["plan_real"], "plan_real_pairs": 3}}


def test_the_printed_json_schema_validates_every_shipped_sweep_file_and_refuses_an_unknown_key(capsys):
    assert main(["sweep", "--schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert SWEEPS
    for path in SWEEPS:
        jsonschema.validate(yaml.safe_load(path.read_text()), schema)
        load_sweep(path)  # and the loader agrees
    bad = yaml.safe_load(SWEEPS[0].read_text())
    bad["train"] = {**(bad.get("train") or {}), "epochz": 3}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)
    # the schema documents each field with its docstring in dalewm
    train = schema["$defs"]["TrainSection"]["properties"]
    assert train["max_steps_per_epoch"]["description"] == TrainSettings.model_fields["max_steps_per_epoch"].description


def test_every_job_carries_its_kinds_typed_config_and_depends_only_on_the_kinds_it_consumes():
    graph = expand(parse_sweep(BASE, "t.yaml"))
    by = graph.by_id()
    assert {j.kind for j in graph.jobs} == set(JobKind)
    for job in graph.jobs:
        spec = KINDS[job.kind]
        assert isinstance(job.config, spec.config) and spec.config is CONFIG_TYPES[job.kind]
        assert {by[d].kind for d in job.deps} <= set(spec.consumes), job.label
        # a record's stored config reads back as the same typed object
        assert job_config(str(job.kind), json.loads(json.dumps(job.to_dict()))["config"]) == job.config


def test_a_training_field_travels_from_the_sweep_file_to_the_training_config():
    graph = expand(parse_sweep({**BASE, "train": {**BASE["train"], "weight_decay": 0.05, "lr": 3e-4}}, "t.yaml"))
    trains = graph.of_kind(JobKind.TRAIN)
    cfg = trains[0].config.train_config("D", "O")
    assert isinstance(cfg, TrainConfig) and (cfg.dataset, cfg.out, cfg.epochs) == ("D", "O", 2)
    model = cfg.world_model_config()
    assert (model.weight_decay, model.lr) == (0.05, 3e-4)
    plain = expand(parse_sweep(BASE, "t.yaml")).of_kind(JobKind.TRAIN)
    assert {j.id for j in trains}.isdisjoint(j.id for j in plain)  # a changed setting is a new job
    assert plain[0].config.train_config("D", "O").world_model_config().weight_decay == 1e-3  # the preset's


def test_the_train_flags_are_the_configs_fields_and_weight_decay_reaches_the_optimiser(tiny_tworoom, tmp_path,
                                                                                       monkeypatch):
    seen = []
    original = torch.optim.AdamW.__init__

    def spy(self, params, *args, **kwargs):
        seen.append(kwargs.get("weight_decay"))
        original(self, params, *args, **kwargs)

    monkeypatch.setattr(torch.optim.AdamW, "__init__", spy)
    out = tmp_path / "run"
    assert main(["train", "--dataset", str(tiny_tworoom.path), "--variant", "lewm", "--out", str(out),
                 "--preset", "tiny", "--threads", "1", "--max-steps-per-epoch", "1", "--max-val-steps", "0",
                 "--weight-decay", "0.07", "--no-progress"]) == 0
    assert seen == [0.07]
    saved = json.loads((out / "train_config.json").read_text())
    assert saved["config"]["weight_decay"] == 0.07 and saved["resolved"]["model"]["weight_decay"] == 0.07


def test_a_training_field_is_spelt_in_at_most_two_files_of_the_orchestrator_and_workers():
    files = sorted((ROOT / "orchestrator").rglob("*.py")) + sorted((ROOT / "workers").rglob("*.py"))
    for name in ("max_steps_per_epoch", "weight_decay", "bn_recalibration_batches", "schedule_epochs"):
        spelt = [p.relative_to(ROOT) for p in files if re.search(rf"\b{name}\b", p.read_text())]
        assert len(spelt) <= 2, (name, spelt)
