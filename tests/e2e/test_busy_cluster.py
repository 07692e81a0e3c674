"""Joining a cluster whose CPUs another driver holds: the sweep says which cluster it joined and what is
free, its first job waits (shown as waiting for what it needs in ``status``, never as running) and runs
once the CPUs are released."""

from __future__ import annotations

import threading
import time

import yaml

from orchestrator.cli import main
from tests.e2e.sweep_runs import live_status

SWEEP = {
    "name": "busy", "task": "tworoom", "preset": "tiny",
    "dataset": {"episodes": 12, "max_steps": 30},
    "variants": {"lewm": {}},
    "train": {"seeds": [0], "epochs": 1, "max_steps_per_epoch": 2, "max_val_steps": 1},
    "evaluate": None, "diagnostics": {"run": []},
    "resources": {"sim_workers": 2, "gpus_per_train": 0, "model_server_gpus": 0},
}


def test_a_job_waits_for_cpus_that_others_hold_and_runs_when_they_are_free(ray_session, tmp_path, capsys):
    @ray_session.remote(num_cpus=2)
    class Hog:  # another user's work, holding both CPUs of the session
        def ready(self) -> bool:
            return True

    hog = Hog.remote()
    ray_session.get(hog.ready.remote())
    sweep_file, store = tmp_path / "busy.yaml", tmp_path / "store"
    sweep_file.write_text(yaml.safe_dump(SWEEP))
    result = {}
    run = threading.Thread(target=lambda: result.setdefault("rc", main(["sweep", str(sweep_file), "--store",
                                                                       str(store)])))
    run.start()
    seen = None
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and seen is None:
        status = live_status(store)
        if status.get("waiting"):
            seen = status
        time.sleep(0.2)
    time.sleep(2.0)
    still = live_status(store)
    ray_session.kill(hog)
    run.join(timeout=600)
    assert seen is not None, "the collect job was never shown waiting"
    (waiting,) = seen["waiting"].values()
    assert waiting["kind"] == "collect" and waiting["waiting_for"].startswith("2 CPU (free now: 0 of 2 CPU")
    assert not seen["running"] and not still["running"] and still.get("waiting")  # held back, not started
    assert result["rc"] == 0
    err = capsys.readouterr().err
    assert "using an embedded Ray runtime on this machine" in err and "free now 0 of 2 CPU" in err
