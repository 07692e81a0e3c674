"""CEM-stage Spearman with every sampling solver: the diagnostics' one solver config (the paper's CEM, iCEM
or MPPI) is ranked along its own path (round 0, mid, last elites)."""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.diagnostics.cem_stage import population, stage_size
from dalewm.diagnostics.config import DiagnosticsConfig
from dalewm.diagnostics.runner import run_local_spec
from dalewm.planning.cem import CEMConfig
from dalewm.planning.icem import ICEMConfig
from dalewm.planning.mppi import MPPIConfig

SIZES = {"cem_pairs": 3, "stage_candidates": 8}


def _oracle(ds) -> dict:
    return {"kind": "oracle", "task": "tworoom", "dataset": str(ds.path)}


@pytest.mark.parametrize("solver", [CEMConfig(samples=24, iterations=4, elites=4),
                                    ICEMConfig(samples=30, iterations=4, elites=4),
                                    MPPIConfig(samples=24, iterations=4, elites=4, temperature=0.5)],
                         ids=["cem", "icem", "mppi"])
def test_every_sampling_solver_is_ranked_along_its_own_path(tiny_tworoom, solver):
    cfg = DiagnosticsConfig(solver=solver, **SIZES)
    k = stage_size(cfg)
    assert k == min(population(solver, 0), population(solver, 2), max(2 * solver.elites, 8))
    res = run_local_spec(["cem_stage"], _oracle(tiny_tworoom), tiny_tworoom, cfg)["cem_stage"]
    assert res.attrs["solver"] == solver.to_dict()
    assert res.attrs["stage_iterations"] == {"random": 0, "mid": 2, "elite": 3}
    assert res.arrays["latent_cost_mid"][1].shape == (3, k)
    assert res.arrays["latent_cost_elite"][1].shape == (3, solver.elites)
    # the oracle's latent cost is the square of the real cost: every stage of every solver ranks as reality
    for stage in ("random", "mid", "elite"):
        assert res.metrics[f"cem_stage_spearman_{stage}"].value == pytest.approx(1.0)


def test_decaying_populations_bound_the_subsample():
    solver = ICEMConfig(samples=40, iterations=6, elites=4, population_decay=2.0)
    cfg = DiagnosticsConfig(solver=solver, stage_candidates=64)
    assert population(solver, 3) < population(solver, 0)
    assert stage_size(cfg) == population(solver, 3) == 2 * 4 + solver.kept_elites
