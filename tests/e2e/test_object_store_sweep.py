"""A sweep whose store is a bucket (s3:// on a local S3-compatible server), on a three-node
``ray.cluster_utils.Cluster`` where no two processes share a cache: the orchestrator, the head, the training
node and the model server's node each have their own ``DALEWM_CACHE``, so every dataset and checkpoint a
job opens on another node travels through the bucket. The numbers equal those of the same sweep into a
directory, a second orchestrator with an empty working copy reruns nothing, and a reader elsewhere gets the
same query."""

from __future__ import annotations

import os
import subprocess
import sys

import fsspec
import pytest
import yaml

from tests.e2e.sweep_runs import REPO, assert_same_numbers, finish, start_sweep
from tests.e2e.test_multi_node import NODE_MEMORY, SERVER_NODE, SWEEP, TRAIN_NODE


@pytest.fixture(scope="module")
def bucket_cluster(s3_server, tmp_path_factory):
    """Head, training node and model-server node, each with its own cache and the S3 server's credentials."""
    from ray.cluster_utils import Cluster

    root = tmp_path_factory.mktemp("caches")
    env = lambda name: {**s3_server, "DALEWM_CACHE": str(root / name)}  # noqa: E731
    c = Cluster(initialize_head=True, connect=False,
                head_node_args={"num_cpus": 2, "env_vars": env("head"), **NODE_MEMORY})
    c.add_node(**TRAIN_NODE, env_vars=env("train"))
    c.add_node(**SERVER_NODE, env_vars=env("server"))
    c.wait_for_nodes()
    yield c, root
    c.shutdown()


def _orchestrator(args: list[str], cache, s3_server) -> subprocess.CompletedProcess:
    env = {**os.environ, **s3_server, "DALEWM_CACHE": str(cache), "RAY_USAGE_STATS_ENABLED": "0"}
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], cwd=REPO, env=env, text=True,
                          capture_output=True, timeout=300)


def test_a_sweep_into_a_bucket_across_nodes_gives_the_numbers_of_a_directory_store(bucket_cluster, s3_server,
                                                                                   tmp_path):
    c, caches = bucket_cluster
    sweep_file = tmp_path / "nodes.yaml"
    sweep_file.write_text(yaml.safe_dump(SWEEP))
    fs = fsspec.filesystem("s3", skip_instance_cache=True, endpoint_url=s3_server["AWS_ENDPOINT_URL"],
                           key=s3_server["AWS_ACCESS_KEY_ID"], secret=s3_server["AWS_SECRET_ACCESS_KEY"])
    fs.mkdir("sweeps-bucket")
    url = "s3://sweeps-bucket/nodes"

    directory = tmp_path / "directory"
    rc, out = finish(start_sweep(sweep_file, directory, "--address", c.address), timeout=900)
    assert rc == 0, out[-3000:]

    env = {**s3_server, "DALEWM_CACHE": str(tmp_path / "orchestrator")}
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "sweep", str(sweep_file), "--store", url,
                             "--address", c.address], cwd=REPO, env={**os.environ, **env, "PYTHONUNBUFFERED": "1"},
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True, text=True)
    rc, out = finish(proc, timeout=900)
    assert rc == 0, out[-3000:]
    assert f"store: {url} (" in out

    working_copy = tmp_path / "orchestrator" / "s3" / "sweeps-bucket" / "nodes"
    assert assert_same_numbers(directory, working_copy) > 0
    ckpts = fs.glob("sweeps-bucket/nodes/checkpoints/*/epoch_*.ckpt")
    assert ckpts and fs.exists("sweeps-bucket/nodes/checkpoints/" + ckpts[0].split("/")[3] + "/train_result.json")
    # trained on the training node and uploaded from there; the model server's node fetched what it planned with
    for node in ("train", "server"):
        assert list((caches / node / "s3" / "sweeps-bucket" / "nodes" / "checkpoints").glob("*/epoch_*.ckpt")), node

    again = _orchestrator(["sweep", str(sweep_file), "--store", url, "--address", c.address],
                          tmp_path / "fresh-orchestrator", s3_server)
    assert again.returncode == 0 and "0 jobs run" in again.stdout, again.stdout + again.stderr[-3000:]

    here = _orchestrator(["query", "--store", str(directory), "--format", "csv"], tmp_path / "unused", s3_server)
    there = _orchestrator(["query", "--store", url, "--format", "csv"], tmp_path / "reader", s3_server)
    assert here.returncode == there.returncode == 0 and there.stdout == here.stdout
