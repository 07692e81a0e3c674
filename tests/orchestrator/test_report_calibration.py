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
