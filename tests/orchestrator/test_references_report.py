"""The references (oracle, greedy, random) in the store's rows, in compare and in the report: one result per
dataset, shown beside the variants as labelled reference rows, never paired with them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dalewm.planning.references import REFERENCES
from orchestrator.cli import main
from orchestrator.query import compare, filter_rows, load_rows, parse_where
from orchestrator.report import write_report
from orchestrator.job_graph import is_reference_job
from tests.orchestrator.synthetic import fill


@pytest.fixture()
def synth(tmp_path):
    return fill(tmp_path / "s")


def _reference_success(store, graph) -> dict[str, np.ndarray]:
    """reference -> its stored success array (eval_seed, episode), read back from the store."""
    out = {}
    for job in graph.of_kind("evaluate"):
        if is_reference_job(job):
            out[job.config.reference] = np.asarray(store.stage(job.id, "evaluate").arrays["success"][1], dtype=float)
    return out


def test_reference_rows_carry_the_name_as_variant_and_no_training_seed_or_epoch(synth):
    store, graph = synth
    stored = _reference_success(store, graph)
    assert sorted(stored) == sorted(REFERENCES)
    for name, success in stored.items():
        rows = filter_rows(load_rows(store), "online_success", parse_where([f"variant={name}"]))
        assert [r["eval_seed"] for r in rows] == [0, 1]
        assert all(r["arm"] == name and r["train_seed"] is None and r["epoch"] is None and r["beta"] is None
                   for r in rows)
        assert [r["value"] for r in rows] == pytest.approx((100.0 * success.mean(axis=1)).tolist())
        assert all(r["n"] == success.shape[1] for r in rows)


def test_compare_never_pairs_a_reference(synth):
    store, _ = synth
    rows = compare(store, "lewm")
    assert rows and all(r.comparison is not None for r in rows), [r.error for r in rows if r.error]
    assert not {r.comparison.variant for r in rows} & set(REFERENCES)
    assert all(r.epoch is not None for r in rows)


def test_the_report_shows_the_references_beside_the_variants_as_floors_and_ceiling(synth, tmp_path):
    store, graph = synth
    text = write_report(store, tmp_path / "r").read_text()
    success = text.split("### Online success (%)")[1].split("\n### ")[0]
    labels = {"oracle": "oracle (reference: ceiling)", "greedy": "greedy (reference: floor)",
              "random": "random (reference: floor)"}
    table = [ln for ln in success.splitlines() if ln.startswith("| ")]
    names = [ln.split(" | ")[0][2:] for ln in table]
    assert names[:5] == ["variant", "lewm", "dalewm(beta=0.03)", "dalewm(beta=0.3)", labels["oracle"]]
    assert names[5:7] == [labels["greedy"], labels["random"]]
    for name, success_array in _reference_success(store, graph).items():
        line = table[names.index(labels[name])]
        rates = 100.0 * success_array.mean(axis=1)   # std over evaluation seeds, n = episodes
        assert f"{rates.mean():.1f} ± {rates.std(ddof=1):.1f} (n={success_array.size})" in line, line
    assert "in no paired test" in success
    # nowhere else but success by difficulty (the oracle on the episodes the floors solve or not): the other
    # tables list trained arms only
    difficulty = text.split("### Online success by difficulty (%)")[1].split("\n### ")[0]
    assert labels["oracle"] in difficulty and labels["greedy"] not in difficulty
    rest = text.replace(success, "").replace(difficulty, "")
    assert not any(label in rest for label in labels.values())
    assert not any(ln.startswith(f"| {name} ") for name in REFERENCES for ln in rest.splitlines())
    assert "Comparisons refused" not in text


def test_query_shows_the_references(synth, capsys):
    store, _ = synth
    assert main(["query", "--store", str(store.root), "--metric", "online_success", "--where", "train_seed=none",
                 "--format", "json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert sorted({r["variant"] for r in rows}) == sorted(REFERENCES) and len(rows) == 3 * 2
