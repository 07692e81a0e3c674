"""A tiny sweep under a seeded schedule of kills (the orchestrator, simulation workers, the model server,
training tasks, a worker node of the test cluster) ends with the store of an undisturbed run: the
same jobs, each recorded once, every metric and array bit for bit.

``make test`` runs 5 kills; ``make chaos`` runs ``CHAOS_KILLS`` (20 there), prints the kills by kind and
requires every kind among them.
"""

from __future__ import annotations

import os
import sys

import pytest
import yaml

from tests.chaos.chaos import KINDS, ChaosRun
from tests.e2e.sweep_runs import FAST_NODE_DEATH, assert_same_numbers, finish, start_sweep

KILLS = int(os.environ.get("CHAOS_KILLS", "5"))
SEED = int(os.environ.get("CHAOS_SEED", "0"))
SWEEP = {
    "name": "chaos", "task": "tworoom", "preset": "tiny",
    "dataset": {"episodes": 40, "max_steps": 50},
    "variants": {"lewm": {}, "dalewm": {}},
    # a training seed per 7 kills keeps the sweep long enough for the schedule (9 jobs for 5 kills, 21 for 20)
    # resumable states every 5 steps: a training task killed mid-epoch continues where its state was saved
    "train": {"seeds": list(range(-(-KILLS // 7))), "epochs": 2, "max_steps_per_epoch": 20, "max_val_steps": 1,
              "resume_every_steps": 5},
    "evaluate": {"episodes": 2, "seeds": [0, 1], "budget": 30, "references": ["random"],
                 "solver": {"samples": 16, "iterations": 2, "elites": 4}},
    "diagnostics": {"run": ["plan_real"], "plan_real_pairs": 3, "candidates": 8},
    "resources": {"sim_workers": 2, "gpus_per_train": 0, "model_server_gpus": 0, "job_retries": 3},
}
MEMORY = {"object_store_memory": 100 * 1024 * 1024}
WORKER_NODE = {"num_cpus": 2, **MEMORY}


@pytest.fixture(scope="module")
def cluster():
    from ray.cluster_utils import Cluster

    c = Cluster(initialize_head=True, connect=False,
                head_node_args={"num_cpus": 1, "_system_config": FAST_NODE_DEATH, **MEMORY})
    c.add_node(**WORKER_NODE)
    c.wait_for_nodes()
    yield c
    c.shutdown()


def test_the_store_after_kills_equals_the_undisturbed_store(cluster, tmp_path):
    from orchestrator.store import ResultStore

    sweep_file = tmp_path / "chaos.yaml"
    sweep_file.write_text(yaml.safe_dump(SWEEP))
    calm, rough = tmp_path / "calm", tmp_path / "rough"
    rc, out = finish(start_sweep(sweep_file, calm, "--address", cluster.address), timeout=1500)
    assert rc == 0, out

    chaos = ChaosRun(cluster, WORKER_NODE, sweep_file, rough, kills=KILLS, seed=SEED)
    kills = chaos.run()
    resumed = sum(out.count("(resumed at step") for out in chaos.outputs)   # live lines of resumed trainings
    summary = (f"chaos: {sum(kills.values())} kills ({', '.join(f'{k} {n}' for k, n in sorted(kills.items()))}), "
               f"{len(chaos.outputs)} orchestrator runs, {resumed} progress lines of resumed trainings")
    sys.stderr.write(summary + "\n" + "\n".join(f"  {t:7.1f}s {k:<12} {d}" for t, k, d in chaos.log) + "\n")
    assert sum(kills.values()) >= KILLS
    if KILLS >= 2 * len(KINDS):  # a long schedule reaches every kind, the one-phase ones included
        assert set(kills) == set(KINDS), summary

    stages = assert_same_numbers(calm, rough)
    store = ResultStore(rough)
    (sweep,) = store.sweeps()
    records = store.records()
    assert sorted(records) == sorted(j["id"] for j in sweep["jobs"])  # every job once, none lost, none extra
    assert all(r["state"] == "done" for r in records.values())
    assert sorted(p.name for p in (rough / "jobs").iterdir() if p.is_dir()) == sorted(records)
    assert not list((rough / ".staging").glob("*"))
    # every orchestrator run that reached its jobs (its live view printed) left its history entry; one
    # killed while it was still joining Ray or taking the lock had nothing to record yet
    reached = sum(1 for out in chaos.outputs if "[chaos] " in out)
    assert reached <= len(sweep["runs"]) <= len(chaos.outputs)
    sys.stderr.write(f"chaos: {len(records)} records and {stages} stages equal the undisturbed run's; "
                     f"{len(sweep['runs'])} of {len(chaos.outputs)} orchestrator runs reached the store\n")
