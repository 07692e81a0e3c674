"""Interactive commands answer at once: ``--help``, ``status``, ``query`` and ``compare`` import only what
they use, never torch, Lightning or Ray (configs, schemas and the solver registry read without them), and
the registry pairs each solver's config with its function. Each command runs in a fresh interpreter, which then lists
the heavy modules it loaded."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.orchestrator.synthetic import fill

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("torch", "lightning", "ray", "matplotlib", "mujoco", "pymunk")
CHILD = r"""
import contextlib, io, json, sys
from orchestrator import cli
try:
    with contextlib.redirect_stdout(io.StringIO()):
        code = cli.main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
print(json.dumps({"code": code, "heavy": sorted(m for m in sys.modules if m.split(".")[0] in %r)}))
""" % (HEAVY,)


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return fill(tmp_path_factory.mktemp("cli") / "store")[0].root


@pytest.mark.parametrize("argv", [["--help"], ["status"], ["query", "--metric", "online_success"],
                                  ["compare", "--baseline", "lewm", "--metric", "online_success"]])
def test_interactive_commands_load_no_torch_lightning_or_ray(argv, store):
    if argv != ["--help"]:
        argv = [*argv, "--store", str(store)]
    proc = subprocess.run([sys.executable, "-c", CHILD, *argv], cwd=str(ROOT), capture_output=True, text=True,
                          timeout=120)
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["code"] in (0, None), proc.stderr[-2000:]
    assert out["heavy"] == [], f"orchestrator {' '.join(argv[:1])} imported {out['heavy']}"


def test_the_solver_registry_names_each_config_and_function_by_its_kind():
    """One registry: each kind's config carries that kind, its function is the solver of that name, and the
    sampling solvers (what cem_stage ranks) are those whose config is a population's."""
    from dalewm.planning import solvers
    from dalewm.planning.solver_configs import PopulationSettings

    for kind, solver in solvers.SOLVERS.items():
        assert solver.config.model_fields["kind"].default == kind
        assert solver.function.__name__ in (kind, f"{kind}_control")
    assert list(solvers.configs(sampling=True)) == ["cem", "icem", "mppi"]
    assert all(issubclass(c, PopulationSettings) for c in solvers.configs(sampling=True).values())
    assert [k for k, s in solvers.SOLVERS.items() if s.differentiable] == ["gradient"]
