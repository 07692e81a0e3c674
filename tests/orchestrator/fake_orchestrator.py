"""The real ``orchestrator`` command line with Ray and the science replaced by fake jobs: tests of the
store's one-writer rules run whole orchestrators, in this process or in processes of their own, in seconds.

``install(setattr)`` swaps the fakes in (``monkeypatch.setattr`` in a test); ``python -m
tests.orchestrator.fake_orchestrator ARGS...`` runs ``orchestrator ARGS...`` with them. Every job appends
``<pid> <job id>`` to ``$FAKE_LOG`` and stores one small stage computed from its id. With ``$FAKE_GATE``
set, the collect job first starts its dataset in the store (a DatasetWriter's partial directory, as the
real collect job does in the orchestrator's process) and waits until that path exists.
"""

from __future__ import annotations

import os
import sys
import time
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np

# collect, two trainings, their evaluations and diagnoses, three references and the aggregate: 11 jobs
SWEEP = {
    "name": "onewriter", "task": "tworoom", "preset": "tiny",
    "dataset": {"episodes": 30, "max_steps": 30},
    "variants": {"lewm": {}, "dalewm": {}},
    "train": {"seeds": [0], "epochs": 1},
    "evaluate": {"episodes": 2, "seeds": [0], "solver": {"samples": 16, "iterations": 2, "elites": 4}},
    "diagnostics": {"run": ["plan_real"], "plan_real_pairs": 3, "candidates": 8},
    "resources": {"sim_workers": 1, "gpus_per_train": 0, "model_server_gpus": 0},
}


class FakeRay:
    """What ``orchestrator sweep`` asks of Ray when no job uses it."""

    @staticmethod
    def cluster_resources() -> dict:
        return {"CPU": 2.0}

    @staticmethod
    def available_resources() -> dict:  # the fake jobs hold nothing
        return {"CPU": 2.0}


def fake_run(job, ctx, resources):
    from dalewm.results import StageResult
    from orchestrator.scheduler import Outcome

    log = os.environ.get("FAKE_LOG")
    if log:
        with open(log, "a") as f:
            f.write(f"{os.getpid()} {job.id}\n")
    gate = os.environ.get("FAKE_GATE")
    if gate and job.kind == "collect":
        from dalewm.data.dataset import DatasetWriter

        writer = DatasetWriter(ctx.store.dataset_dir(job.id), overwrite=True)
        while not Path(gate).exists():
            time.sleep(0.05)
        writer.abort()
    values = np.random.default_rng(zlib.crc32(job.id.encode())).random(4)
    stage = StageResult("fake")
    stage.add_array("value", ("unit",), values)
    stage.add_metric("fake_value", float(values.mean()), len(values))
    return Outcome([stage], {"fake": job.id})


def install(set_attr=setattr) -> None:
    import workers.runtime
    from orchestrator import job_kinds

    set_attr(workers.runtime, "init_ray", lambda **kwargs: FakeRay())
    set_attr(workers.runtime, "describe_cluster", lambda address=None: "a fake Ray runtime (no jobs use it)")
    set_attr(job_kinds, "KINDS", {kind: replace(spec, run=fake_run, reusable=lambda job, record: True)
                                  for kind, spec in job_kinds.KINDS.items()})


if __name__ == "__main__":
    install()
    from orchestrator.cli import main

    raise SystemExit(main(sys.argv[1:]))
