"""A sweep on a real multi-node Ray cluster (``ray.cluster_utils.Cluster``: a head and two worker nodes with
different CPU counts, each with a custom resource), through ``--address`` as on a real cluster.

Custom resources place the work: training needs ``trainer`` (only node T has it), the model server
``accelerator`` (only node A, which has no CPU, as a GPU node whose CPUs are not offered), and the
simulation workers need CPUs, which only the head has beside T's one. The undisturbed run and a run
in which the training node and then the model server's node are removed (and replaced by fresh nodes,
as an autoscaler would) store the same numbers, bit for bit.
"""

from __future__ import annotations

import shutil
import time

import pytest
import yaml

from tests.e2e.sweep_runs import FAST_NODE_DEATH, assert_same_numbers, finish, live_status, start_sweep, wait_for

SWEEP = {
    "name": "nodes", "task": "tworoom", "preset": "tiny",
    "dataset": {"episodes": 40, "max_steps": 50},
    "variants": {"lewm": {}},
    "train": {"seeds": [0], "epochs": 2, "max_steps_per_epoch": 40, "max_val_steps": 1},
    "evaluate": {"episodes": 2, "seeds": [0, 1], "budget": 30, "references": [],
                 "solver": {"samples": 16, "iterations": 2, "elites": 4}},
    "diagnostics": {"run": ["plan_real"], "plan_real_pairs": 3, "candidates": 8},
    "resources": {"sim_workers": 2, "gpus_per_train": 0, "model_server_gpus": 0,
                  "train_resources": {"trainer": 1}, "model_server_resources": {"accelerator": 1}},
}
NODE_MEMORY = {"object_store_memory": 100 * 1024 * 1024}
TRAIN_NODE = {"num_cpus": 1, "resources": {"trainer": 1}, **NODE_MEMORY}
SERVER_NODE = {"num_cpus": 0, "resources": {"accelerator": 1}, **NODE_MEMORY}


@pytest.fixture(scope="module")
def cluster():
    from ray.cluster_utils import Cluster

    c = Cluster(initialize_head=True, connect=False,
                head_node_args={"num_cpus": 2, "_system_config": FAST_NODE_DEATH, **NODE_MEMORY})
    nodes = {"train": c.add_node(**TRAIN_NODE), "server": c.add_node(**SERVER_NODE)}
    c.wait_for_nodes()
    yield c, nodes
    c.shutdown()


def _running(store, kind: str, started: str):
    """A running job of ``kind`` whose progress starts with ``started``."""
    return next((r for r in live_status(store).get("running", {}).values()
                 if r["kind"] == kind and str(r.get("progress", "")).startswith(started)), None)


def test_a_sweep_across_nodes_survives_losing_the_training_node_and_the_model_servers_node(cluster, tmp_path):
    c, nodes = cluster
    sweep_file = tmp_path / "nodes.yaml"
    sweep_file.write_text(yaml.safe_dump(SWEEP))
    calm, rough = tmp_path / "calm", tmp_path / "rough"

    rc, out = finish(start_sweep(sweep_file, calm, "--address", c.address))
    assert rc == 0, out
    assert f"joined the Ray cluster at {c.address}" in out and "3 nodes" in out
    from orchestrator.store import ResultStore

    records = ResultStore(calm).records()
    (train,) = [r for r in records.values() if r["kind"] == "train"]
    train_node = ResultStore(calm).stage(train["id"], "train").attrs["node_id"]
    assert train_node == nodes["train"].node_id  # the only node with the trainer resource

    # the disturbed run reuses the collected dataset (a copied store) and redoes everything after it
    shutil.copytree(calm, rough)
    for rec in records.values():
        if rec["kind"] != "collect":
            shutil.rmtree(rough / "jobs" / rec["id"])
    shutil.rmtree(rough / "checkpoints")
    proc = start_sweep(sweep_file, rough, "--address", c.address)
    wait_for(lambda: _running(rough, "train", "epoch 1/2 step"), proc, 300, "training under way")
    c.remove_node(nodes["train"], allow_graceful=False)
    nodes["train"] = c.add_node(**TRAIN_NODE)
    wait_for(lambda: _running(rough, "evaluate", ""), proc, 600, "an evaluation under way")
    time.sleep(3.0)  # its model server loaded and planning
    c.remove_node(nodes["server"], allow_graceful=False)
    nodes["server"] = c.add_node(**SERVER_NODE)
    rc, out = finish(proc, timeout=900)
    assert rc == 0, out
    assert assert_same_numbers(calm, rough) >= 4  # dataset, train, evaluate and plan_real stages
    again = ResultStore(rough)
    (train,) = [r for r in again.records().values() if r["kind"] == "train"]
    assert again.stage(train["id"], "train").attrs["node_id"] == nodes["train"].node_id  # the replacement
