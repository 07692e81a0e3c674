"""Starting or joining Ray: an embedded local runtime limited to N CPUs, or an existing cluster."""

from __future__ import annotations

import os

from dalewm.errors import InputError

OBJECT_STORE_BYTES = 512 * 1024 * 1024
STARTS = 3  # tries to start the embedded runtime (Ray gives its raylet a fixed 30 s to register)
# Every worker process of this driver's job chooses its matmul path first thing (dalewm/numerics.py): Ray
# rebuilds actor classes and remote functions by value, which imports torch before any of our modules.
JOB_RUNTIME_ENV = {"worker_process_setup_hook": "dalewm.numerics.activate"}
_started_session: str | None = None  # the session directory of the embedded runtime this process started


def embedded_session() -> str | None:
    """The session directory of the embedded Ray runtime this process started (None: it joined a cluster,
    or started none), for ``workers.ray_leftovers`` to record."""
    import ray

    return _started_session if ray.is_initialized() else None


def init_ray(num_cpus: int | None = None, address: str | None = None, num_gpus: int | None = None):
    """Start (or reuse) Ray. ``address`` joins a cluster; otherwise an embedded runtime is started.

    An already initialised runtime is reused as it is, so a test session shares one start.
    """
    global _started_session
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    import ray

    if address:
        check_address(address)
    if ray.is_initialized():
        return ray
    if address:
        # the address answered as gRPC: join quietly (Ray's core otherwise logs every retry to stderr)
        os.environ.setdefault("RAY_BACKEND_LOG_LEVEL", "error")
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=True,
                     logging_level="ERROR", runtime_env=JOB_RUNTIME_ENV)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise InputError("--address", address, f"cannot join a Ray cluster there ({exc.__class__.__name__})") from exc
        return ray
    cpus = num_cpus if num_cpus is not None else os.cpu_count() or 1
    if cpus < 1:
        raise InputError("--num-cpus", str(cpus), "must be at least 1")
    for attempt in range(STARTS):
        try:
            # address="local": always a new runtime, never a cluster that happens to run on this machine
            context = ray.init(address="local", num_cpus=cpus,
                               num_gpus=num_gpus if num_gpus is not None else _local_gpus(), include_dashboard=False,
                               object_store_memory=OBJECT_STORE_BYTES, logging_level="ERROR", log_to_driver=True,
                               configure_logging=True, runtime_env=JOB_RUNTIME_ENV)
            _started_session = context.address_info.get("session_dir")
            return ray
        except Exception as exc:  # noqa: BLE001 - only Ray's start-up timeout is retried
            if "timed out during startup" not in str(exc) or attempt == STARTS - 1:
                raise
            # Ray waits a fixed 30 s for its raylet to register; on a loaded machine it can take longer
            ray.shutdown()
    return ray


# An HTTP/2 client's connection preface and an empty SETTINGS frame (RFC 9113, section 3.4). Ray's GCS
# and its client server are gRPC servers, which answer with a SETTINGS frame of their own.
_HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"
_SETTINGS = 0x04


def check_address(address: str, timeout_s: float = 2.0) -> None:
    """Refuse an address where no Ray cluster answers, in a few seconds: ray.init on a closed port
    retries for minutes, and on a port where something else listens (a web server) it logs a warning
    every few seconds and never gives up. Connects, speaks the first bytes of gRPC's HTTP/2 and wants
    an HTTP/2 SETTINGS frame back (skipped under Ray's TLS, where the handshake comes first)."""
    import socket

    if address == "auto":
        return
    target = address.split("://", 1)[-1]
    host, sep, port = target.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise InputError("--address", address, "expected HOST:PORT (or ray://HOST:PORT, or auto)")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s) as sock:
            if os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
                return
            sock.sendall(_HTTP2_PREFACE)
            head = b""
            while len(head) < 9:
                chunk = sock.recv(9 - len(head))
                if not chunk:
                    break
                head += chunk
    except socket.timeout:
        raise InputError("--address", address, f"no Ray cluster answers there (nothing answered within "
                                               f"{timeout_s:g} s)") from None
    except OSError as exc:
        raise InputError("--address", address, f"no Ray cluster answers there ({exc.strerror or exc})") from None
    if len(head) < 9 or head[3] != _SETTINGS:
        raise InputError("--address", address, "something answers there, but not a Ray cluster (no gRPC server)")


def describe_cluster(address: str | None = None) -> str:
    """One line on the Ray runtime this process uses: which cluster, its nodes and what is free now."""
    import ray

    ctx = ray.get_runtime_context()
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    total, free = ray.cluster_resources(), ray.available_resources()
    amounts = [f"{free.get(k, 0.0):g} of {total[k]:g} {k}" for k in ("CPU", "GPU") if total.get(k)]
    custom = sorted(k for k in total if k not in ("CPU", "GPU", "memory", "object_store_memory")
                    and not k.startswith(("node:", "accelerator_type:")))
    amounts += [f"{free.get(k, 0.0):g} of {total[k]:g} {k}" for k in custom]
    where = (f"joined the Ray cluster at {address} (GCS {ctx.gcs_address})" if address
             else f"using an embedded Ray runtime on this machine (GCS {ctx.gcs_address})")
    return f"{where}: {len(nodes)} node{'s' if len(nodes) != 1 else ''}, free now {', '.join(amounts) or 'nothing'}"


def _local_gpus() -> int:
    try:
        import torch

        return torch.cuda.device_count()
    except Exception:  # noqa: BLE001 - a broken CUDA install means no GPU for scheduling
        return 0


def shutdown_ray() -> None:
    global _started_session
    import ray

    if ray.is_initialized():
        ray.shutdown()
    _started_session = None
