"""A job's live progress, sent through Ray: the task that does the work puts records, the orchestrator reads
the latest. No file is shared between the node that works and the node that shows the status."""

from __future__ import annotations

import ray
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy


@ray.remote(num_cpus=0, max_restarts=0)
class ProgressBoard:
    """Holds the newest progress record of one job (e.g. {epoch, epochs, step, steps, loss})."""

    def __init__(self):
        self._latest: dict | None = None

    def put(self, record: dict) -> None:
        self._latest = dict(record)

    def latest(self) -> dict | None:
        return self._latest


def start_progress_board():
    """A board on the caller's node (it lives and dies with the caller, wherever the work runs)."""
    here = ray.get_runtime_context().get_node_id()
    return ProgressBoard.options(scheduling_strategy=NodeAffinitySchedulingStrategy(here, soft=True)).remote()


def latest_progress(board, timeout_s: float = 2.0) -> dict | None:
    """The board's newest record, or None when there is none yet (or the board cannot answer)."""
    try:
        return ray.get(board.latest.remote(), timeout=timeout_s)
    except (ray.exceptions.RayError, TimeoutError):
        return None
