"""Shared fixtures: one Ray runtime per test run, and tiny real datasets collected once per run."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import dalewm  # noqa: E402,F401  - chooses the matmul path (dalewm/numerics.py) before any test imports torch
import pytest  # noqa: E402


@pytest.fixture(scope="session")
def ray_session():
    """The embedded 2-CPU Ray runtime shared by every test that needs Ray (one start per run).

    It declares one logical GPU so that GPU-aware scheduling can be tested on a CPU machine.
    """
    from workers.runtime import init_ray, shutdown_ray

    ray = init_ray(num_cpus=2, num_gpus=1)
    yield ray
    shutdown_ray()


def _collect(tmp_path_factory, task: str, policy: str, episodes: int, resolution: int, max_steps: int | None):
    from dalewm.data.collect import CollectConfig, chunk_indices, collect_range, write_dataset
    from dalewm.data.dataset import open_dataset

    cfg = CollectConfig(task=task, policy=policy, episodes=episodes, resolution=resolution, seed=0,
                        max_steps=max_steps)
    out = tmp_path_factory.mktemp(f"{task}_{policy}") / "data"
    chunks = ((idx, collect_range(cfg, idx)) for idx in chunk_indices(episodes, episodes))
    write_dataset(cfg, out, chunks)
    return open_dataset(out)


@pytest.fixture
def no_ray(monkeypatch):
    """Fails the test if the command starts Ray: bad input must be refused before."""
    import workers.runtime

    def refuse(*a, **k):
        raise AssertionError("Ray was started for bad input")

    monkeypatch.setattr(workers.runtime, "init_ray", refuse)


@pytest.fixture(scope="session")
def tiny_tworoom(tmp_path_factory):
    """300 expert TwoRoom episodes of at most 60 steps at 32 px: 30 held-out trajectories, enough for
    evaluations and pair sets whose units each come from their own trajectory."""
    return _collect(tmp_path_factory, "tworoom", "expert", 300, 32, 60)


@pytest.fixture(scope="session")
def tiny_pusht(tmp_path_factory):
    """60 random-policy PushT episodes of 40 steps at 32 px (cheap; for layout and plumbing tests):
    6 held-out trajectories."""
    return _collect(tmp_path_factory, "pusht", "random", 60, 32, 40)


def perturbed_tiny_lewm(seed: int = 0):
    """The tiny LeWM with perturbed weights, as a planner world model.

    An untrained AdaLN-zero predictor ignores its actions (the gates start at zero), which would make
    every candidate cost the same; perturbing the weights gives a model whose plans depend on actions.
    """
    import torch

    from dalewm.model.config import PRESETS
    from dalewm.model.objective import VARIANTS
    from dalewm.model.latent_world_model import LatentWorldModel
    from dalewm.model.world_model import LeWorldModel

    module = LeWorldModel(PRESETS["tiny"], 2, VARIANTS["lewm"], seed=seed)
    gen = torch.Generator().manual_seed(seed + 100)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=gen))
    return LatentWorldModel(module)


@pytest.fixture(scope="session")
def perturbed_tiny_model():
    """Factory: ``perturbed_tiny_model(seed=0)`` -> a tiny LeWM planner model that responds to actions."""
    return perturbed_tiny_lewm


@pytest.fixture(scope="session")
def s3_server(tmp_path_factory):
    """A local S3-compatible server (moto's server mode) for the object-storage tests: yields the
    environment an AWS client needs to reach it (endpoint, dummy credentials, region)."""
    import socket
    import subprocess
    import sys
    import time

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = tmp_path_factory.mktemp("moto") / "server.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "moto.server", "-p", str(port)], stdout=out, stderr=out)
    env = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing", "AWS_DEFAULT_REGION": "us-east-1",
           "AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}"}
    deadline = time.monotonic() + 60
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            break
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                proc.kill()
                raise RuntimeError(f"moto's S3 server did not start: {log.read_text()[-2000:]}")
            time.sleep(0.2)
    yield env
    proc.terminate()
    proc.wait(timeout=30)


@pytest.fixture
def s3_env(s3_server, monkeypatch, tmp_path):
    """This test's process talks to the S3 server, with its own node cache; returns a fresh bucket's name."""
    import uuid

    for key, value in s3_server.items():
        monkeypatch.setenv(key, value)
    monkeypatch.setenv("DALEWM_CACHE", str(tmp_path / "cache"))
    import fsspec

    fsspec.config.conf.pop("s3", None)
    bucket = f"test-{uuid.uuid4().hex[:12]}"
    fs = fsspec.filesystem("s3", skip_instance_cache=True)
    fs.mkdir(bucket)
    return bucket
