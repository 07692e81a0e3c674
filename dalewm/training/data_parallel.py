"""The processes of one data-parallel training on one node, started by the caller of ``fit``.

Lightning's "ddp" strategy (DistributedDataParallel, NCCL on GPUs, gloo on the CPU) runs in every
process; which launcher starts them is the choice made here. Lightning's own "ddp" launcher re-executes
the command line (``sys.argv``), which inside a Ray task is Ray's worker and inside pytest the test
run; "ddp_spawn" pickles the whole Trainer (callbacks, closures, data loaders) into its children and
hands back only rank 0's weights, so the caller's callbacks (a Ray task's progress reports to the
orchestrator) would run in a child that cannot reach Ray, and ``fork`` is unsafe in a multi-threaded
Ray worker with CUDA. So ``run_processes`` spawns fresh interpreters with torch.multiprocessing, gives
each the environment of an externally launched process (``LOCAL_RANK``, ``MASTER_ADDR``,
``MASTER_PORT``: Lightning then creates no processes of its own), and carries rank 0's events (epoch
rows, progress records) and any process's exception back to the caller, which handles them in its
own process. When one process fails, the others are stopped (torch's ProcessContext) and that
exception is raised in the caller.
"""

from __future__ import annotations

import os
import pickle
import queue
import socket
import time
from collections.abc import Callable

import torch.multiprocessing as mp

Emit = Callable[[str, object], None]


def free_port() -> int:
    """A TCP port of localhost that is free now (the rendezvous of the process group)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _process_main(rank: int, target: Callable, args: tuple, world: int, port: int, events) -> None:
    os.environ.update({"MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port), "WORLD_SIZE": str(world),
                       "NODE_RANK": "0", "LOCAL_RANK": str(rank)})
    try:
        target(rank, world, lambda kind, payload: events.put((kind, payload)), *args)
    except BaseException as exc:
        try:
            pickle.dumps(exc)
            events.put(("error", exc))
        except Exception:
            events.put(("error", RuntimeError(f"training process {rank}: {type(exc).__name__}: {exc}")))
        raise


def run_processes(target: Callable, args: tuple, world: int, on_event: Callable[[str, object], None]) -> None:
    """Run ``target(rank, world, emit, *args)`` in ``world`` spawned processes; ``emit(kind, payload)``
    there calls ``on_event(kind, payload)`` here. Returns when all finished; raises a process's error."""
    events = mp.get_context("spawn").Queue()
    errors: list[BaseException] = []

    def drain() -> None:
        while True:
            try:
                kind, payload = events.get_nowait()
            except queue.Empty:
                return
            if kind == "error":
                errors.append(payload)
            else:
                on_event(kind, payload)

    context = mp.start_processes(_process_main, args=(target, args, world, free_port(), events), nprocs=world,
                                 join=False, start_method="spawn")
    try:
        while not context.join(timeout=0.2):
            drain()
    except (mp.ProcessRaisedException, mp.ProcessExitedException) as exc:
        deadline = time.monotonic() + 5.0   # the failed process put its error on the queue as it exited
        while not errors and time.monotonic() < deadline:
            drain()
            time.sleep(0.05)
        if errors:
            raise errors[0] from exc
        raise
    finally:
        for process in context.processes:
            if process.is_alive():
                process.terminate()
                process.join(5)
    drain()
    if errors:
        raise errors[0]
