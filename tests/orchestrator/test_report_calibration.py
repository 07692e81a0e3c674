"""The calibration table's response flag: does a diagnostic move between the smallest and largest sigma?"""

from __future__ import annotations

import numpy as np

from orchestrator.report_calibration import response


def _units(values) -> dict:
    return {(("pair", i),): float(v) for i, v in enumerate(values)}


def test_a_diagnostic_that_falls_with_sigma_responds_and_one_that_stays_does_not():
    rng = np.random.default_rng(0)
    exact = rng.uniform(0.9, 1.0, 30)
    assert response(_units(exact), _units(exact - 0.3 + rng.normal(0, 0.05, 30))).startswith("yes (p=")
    assert response(_units(exact), _units(exact)) == "no (identical)"
    assert response(_units(exact), _units(exact + rng.normal(0, 0.05, 30))).startswith("no (p=")


def test_units_are_paired_by_key_and_undefined_units_left_out():
    low = _units([1.0, 1.0, float("nan"), 1.0])
    high = {k: v - 0.5 for k, v in _units([1.0, 1.0, 1.0, 1.0]).items()}
    assert response(low, high) == "yes (constant shift)"   # a shift with no spread: no t, but it moved
    assert response(low, {}) == "-"
    assert response(_units([1.0]), _units([0.5])) == "yes (one unit)"


def test_a_sweep_that_trains_nothing_reports_its_references_and_calibration(tmp_path):
    """variants: {} with references and a calibration: the report shows the references' success and the
    noisy oracle by sigma, and flags the diagnostic that moves with it."""
    from dalewm.diagnostics.real_cost import real_cost_stage
    from dalewm.results import PerUnit
    from orchestrator.report import write_report
    from tests.orchestrator.synthetic import PAIRS, SWEEP, reference_stage, write_jobs

    sweep = {**SWEEP, "variants": {}, "train": None, "diagnostics": {**SWEEP["diagnostics"], "calibration": [0, 4]}}
    sweep = {k: v for k, v in sweep.items() if v is not None}

    def stages_of(job, by):
        if job.kind == "evaluate":
            return [reference_stage(job)]
        if job.kind == "diagnose":
            rho = np.linspace(1.0, 0.8, len(PAIRS)) - 0.05 * job.config.sigma * np.arange(1, len(PAIRS) + 1) / 5
            r = real_cost_stage("plan_real")
            r.add_array("pairs", ("pair", "pair_field"), PAIRS)
            r.add_array("spearman", ("pair",), rho)
            r.add_array("real_distinct", ("pair",), np.full(len(PAIRS), 8))
            r.add_metric("plan_real_spearman", rho.mean(), len(rho), PerUnit("spearman"))
            return [r]
        return []

    store, graph = write_jobs(tmp_path / "s", sweep, "refs.yaml", stages_of)
    assert not graph.of_kind("train")
    text = write_report(store, tmp_path / "r").read_text()
    assert "No trained variant (references and calibration only)" in text
    success = text.split("### Online success (%)")[1].split("\n### ")[0]
    assert "oracle (reference: ceiling)" in success and "greedy (reference: floor)" in success
    calibration = text.split("### Calibration: the noisy oracle (pusht)")[1].split("\n### ")[0]
    assert "| diagnostic | σ=0 | σ=4 | responds to σ |" in calibration
    row = next(line for line in calibration.splitlines() if line.startswith("| plan_real_spearman |"))
    assert row.split(" | ")[-1].startswith("yes (p=")
