"""The order in which a sweep starts its ready jobs: longest critical path first.

A job's critical path is its own estimated seconds plus the longest chain of jobs that wait on it. Starting
ready jobs in that order keeps a long job with nothing after it (the PushT oracle's evaluation) from
starting last and running alone at the end while the other cores idle, and starts the trainings whose
evaluations and diagnoses follow before a short job that ends a chain. Results do not depend on the
order: every job is seeded by its own configuration.
"""

from __future__ import annotations

from collections.abc import Mapping

from orchestrator.job_graph import JobGraph


def critical_path_seconds(graph: JobGraph, seconds: Mapping[str, float]) -> dict[str, float]:
    """Job id -> its seconds plus the most seconds along any chain of its dependants (``graph.jobs`` is in
    dependency order, so one pass from the end sees every dependant before the job it depends on)."""
    after: dict[str, float] = {j.id: 0.0 for j in graph.jobs}
    path: dict[str, float] = {}
    for job in reversed(graph.jobs):
        path[job.id] = float(seconds.get(job.id, 0.0)) + after[job.id]
        for dep in job.deps:
            after[dep] = max(after[dep], path[job.id])
    return path


def start_order(graph: JobGraph, seconds: Mapping[str, float]) -> list[str]:
    """The graph's job ids, longest critical path first; ties keep the graph's order."""
    path = critical_path_seconds(graph, seconds)
    return sorted((j.id for j in graph.jobs), key=lambda i: -path[i])
