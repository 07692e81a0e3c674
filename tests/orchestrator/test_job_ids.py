"""Job identity holds resolved values: a training job's id hashes the world model its preset resolves to
(and the learning rate, batch size and weight decay it trains with), not the preset's name alone, so an
edited preset gives new ids to exactly the jobs it changes."""

from __future__ import annotations

import dataclasses

import pytest

from dalewm.model.config import PRESETS
from orchestrator.job_graph import JobGraph, JobKind, TrainJob, expand, is_reference_job
from orchestrator.sweep import parse_sweep

BASE = {"name": "t", "task": "tworoom", "dataset": {"episodes": 80, "max_steps": 40},
        "variants": {"lewm": {}, "dalewm": {}}, "train": {"seeds": [0, 1], "epochs": 2, "checkpoints": "all"},
        "evaluate": {"episodes": 2, "seeds": [0], "references": ["oracle", "random"],
                     "solver": {"samples": 16, "iterations": 2, "elites": 4}},
        "diagnostics": {"run": ["plan_real", "cem_stage"], "plan_real_pairs": 3, "candidates": 8, "cem_pairs": 3,
                        "calibration": {"tworoom": [0, 4]}}}


def graphs(**train) -> dict[str, JobGraph]:
    """One sweep per preset, ``train`` merged into the training section."""
    return {preset: expand(parse_sweep({**BASE, "name": preset, "preset": preset,
                                        "train": {**BASE["train"], **train}}, "t.yaml"))
            for preset in ("tiny", "small")}


def ids(graph: JobGraph) -> dict[str, str]:
    labels = [j.label for j in graph.jobs]
    assert len(set(labels)) == len(labels)  # labels name the jobs one to one, so ids can be compared by label
    return {j.label: j.id for j in graph.jobs}


def trained(graph: JobGraph, job) -> bool:
    """Whether ``job`` is a training job or consumes one (directly or through the jobs it consumes)."""
    by = graph.by_id()
    return job.kind == JobKind.TRAIN or any(trained(graph, by[d]) for d in job.deps)


def test_editing_a_preset_changes_the_ids_of_its_trainings_and_their_dependants_only(monkeypatch):
    before = graphs()
    monkeypatch.setitem(PRESETS, "tiny", dataclasses.replace(PRESETS["tiny"], pos_init="trunc_normal"))
    after = graphs()
    assert ids(after["small"]) == ids(before["small"])  # the other preset's jobs keep their ids
    old, new = ids(before["tiny"]), ids(after["tiny"])
    assert old.keys() == new.keys()
    graph = after["tiny"]
    changed = {j.label for j in graph.jobs if trained(graph, j)}
    kinds = {j.kind for j in graph.jobs if j.label in changed}
    assert kinds == {JobKind.TRAIN, JobKind.EVALUATE, JobKind.DIAGNOSE, JobKind.AGGREGATE}
    assert {label for label in old if old[label] != new[label]} == changed
    kept = [j for j in graph.jobs if j.label not in changed]
    assert {j.kind for j in kept} == {JobKind.COLLECT, JobKind.EVALUATE, JobKind.DIAGNOSE}
    assert all(j.kind == JobKind.COLLECT or is_reference_job(j) for j in kept)  # data and references keep theirs


def test_a_preset_value_the_sweep_sets_itself_leaves_the_ids_alone(monkeypatch):
    own, left = graphs(lr=3e-4)["tiny"], graphs()["tiny"]
    monkeypatch.setitem(PRESETS, "tiny", dataclasses.replace(PRESETS["tiny"], lr=PRESETS["tiny"].lr * 2))
    assert ids(graphs(lr=3e-4)["tiny"]) == ids(own)   # the sweep's own lr is what trains
    edited = graphs()["tiny"]                          # the preset's lr is what trains
    assert {j.id for j in edited.of_kind(JobKind.TRAIN)}.isdisjoint(j.id for j in left.of_kind(JobKind.TRAIN))


@pytest.mark.parametrize("field, value", [("lr", 5e-3), ("batch_size", 16), ("weight_decay", 0.05)])
def test_a_training_job_holds_the_optimiser_settings_it_trains_with_as_numbers(monkeypatch, field, value):
    before = graphs()["tiny"].of_kind(JobKind.TRAIN)
    config: TrainJob = before[0].config
    assert getattr(config, field) == getattr(PRESETS["tiny"], field) == getattr(config.model, field)
    assert config.model == PRESETS["tiny"] and config.preset == "tiny"
    assert config.train_config("D", "O").world_model_config() == config.model   # what the worker trains
    monkeypatch.setitem(PRESETS, "tiny", dataclasses.replace(PRESETS["tiny"], **{field: value}))
    after = graphs()["tiny"].of_kind(JobKind.TRAIN)
    assert getattr(after[0].config, field) == value
    assert {j.id for j in after}.isdisjoint(j.id for j in before)
    own = graphs(**{field: value})["tiny"].of_kind(JobKind.TRAIN)   # the sweep asking for the same value
    assert [j.id for j in own] == [j.id for j in after]
