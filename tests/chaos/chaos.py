"""A seeded schedule of kills against a sweep on a test cluster: the orchestrator, simulation workers,
the model server, training tasks and a worker node, chosen among what is there at each moment.

Processes are found through the raylets of the test cluster alone (a raylet names its cluster's GCS
address on its command line; Ray's workers are its children and carry ``ray::<Actor or task>`` as their
title), so nothing else on the machine is touched.
"""

from __future__ import annotations

import random
import signal
import subprocess
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import psutil

from tests.e2e.sweep_runs import finish, kill_group, start_sweep

# kind -> the process titles of its Ray workers
TITLES = {"sim_worker": ("ray::SimWorker", "ray::_collect_chunk"), "model_server": ("ray::ModelServer",),
          "train_task": ("ray::train_job",)}
KINDS = ("orchestrator", "sim_worker", "model_server", "train_task", "node")
DISRUPTIVE = ("orchestrator", "node")  # kills that stop every running job


def cluster_workers(gcs_address: str) -> dict[str, list[psutil.Process]]:
    """kind -> the live Ray worker processes of that kind on the cluster at ``gcs_address``."""
    found: dict[str, list[psutil.Process]] = {k: [] for k in TITLES}
    for proc in psutil.process_iter(["cmdline"]):
        cmd = proc.info["cmdline"] or []
        if not cmd or not cmd[0].endswith("raylet") or f"--gcs-address={gcs_address}" not in cmd:
            continue
        try:
            children = proc.children()
        except psutil.Error:
            continue
        for child in children:
            try:
                title = (child.cmdline() or [""])[0]
            except psutil.Error:
                continue
            for kind, prefixes in TITLES.items():
                if title.startswith(prefixes):
                    found[kind].append(child)
    return found


@dataclass
class ChaosRun:
    """Runs ``sweep_file`` into ``store`` on ``cluster`` and kills ``kills`` times (seeded) along the way."""

    cluster: object                      # ray.cluster_utils.Cluster
    worker_node_args: dict               # how a replacement worker node is started
    sweep_file: Path
    store: Path
    kills: int
    seed: int = 0
    gap_s: tuple[float, float] = (1.0, 4.0)
    log: list[tuple[float, str, str]] = field(default_factory=list)   # (time, kind, detail)
    outputs: list[str] = field(default_factory=list)                 # every orchestrator run's output

    def _start(self) -> subprocess.Popen:
        return start_sweep(self.sweep_file, self.store, "--address", self.cluster.address)

    def _present(self, proc: subprocess.Popen) -> dict[str, list]:
        workers = cluster_workers(self.cluster.address)
        present = {k: v for k, v in workers.items() if v}
        if proc.poll() is None:
            present["orchestrator"] = [proc]
            present["node"] = [n for n in self.cluster.worker_nodes]
        return present

    def _progress(self) -> int:
        """How many jobs the store holds as done (0 before it exists)."""
        from orchestrator.store import ResultStore

        if not (self.store / "jobs").is_dir():
            return 0
        try:
            return sum(r["state"] == "done" for r in ResultStore(self.store).records().values())
        except (OSError, ValueError):  # a record being renamed into place: the next look counts it
            return 0

    def run(self, timeout_s: float = 1500) -> Counter:
        """Kill until ``kills`` kills happened, then let the sweep finish (re-running the orchestrator
        while it exits early); returns the kills by kind."""
        rng = random.Random(self.seed)
        done: Counter = Counter()
        t0 = time.monotonic()
        order = {k: rng.random() for k in KINDS}
        killed_at: dict[str, int] = {}  # kind (or "disruptive") -> finished jobs when it was last killed
        proc = self._start()
        while sum(done.values()) < self.kills:
            assert time.monotonic() - t0 < timeout_s, f"{sum(done.values())} of {self.kills} kills in {timeout_s} s"
            time.sleep(rng.uniform(*self.gap_s))
            if proc.poll() is not None:  # killed, or exited: run it again (it resumes)
                self.outputs.append(proc.stdout.read())
                if proc.returncode == 0 and "0 jobs run" in self.outputs[-1]:
                    raise AssertionError(f"the sweep finished after {sum(done.values())} of {self.kills} kills: "
                                         "make it longer or the gaps shorter")
                proc = self._start()
                continue
            progress = self._progress()
            # a kind may be killed again only after a job finished since its last kill (the orchestrator
            # and the node, which interrupt everything, share one such turn): the sweep keeps moving
            # through its phases, so the kinds that live in one phase only (a training task, the model
            # server) are there to be killed, yet nothing waits for a kind that is not
            present = {k: v for k, v in self._present(proc).items()
                       if progress > killed_at.get("disruptive" if k in DISRUPTIVE else k, -1)}
            if not present:
                continue
            # of those, the kind killed least so far (seeded tie-break)
            wanted = min(present, key=lambda k: (done[k], order[k]))
            detail = self._kill(wanted, present[wanted], proc, rng)
            if detail is None:
                continue
            done[wanted] += 1
            killed_at["disruptive" if wanted in DISRUPTIVE else wanted] = progress
            order = {k: rng.random() for k in KINDS}
            self.log.append((round(time.monotonic() - t0, 1), wanted, detail))
        for _ in range(4):  # no more kills: run to the end (a job that used up its retries reruns here)
            rc, out = finish(proc, timeout=max(60.0, timeout_s - (time.monotonic() - t0)))
            self.outputs.append(out)
            if rc == 0:
                return done
            proc = self._start()
        raise AssertionError("the sweep did not finish after the kills:\n" + self.outputs[-1])

    def _kill(self, kind: str, targets: list, proc: subprocess.Popen, rng: random.Random) -> str | None:
        if kind == "orchestrator":
            kill_group(proc)
            proc.wait(timeout=60)
            return f"pid {proc.pid}"
        if kind == "node":
            node = rng.choice(targets)
            self.cluster.remove_node(node, allow_graceful=False)
            self.cluster.add_node(**self.worker_node_args)
            return f"node {node.node_id[:8]} replaced"
        target = rng.choice(sorted(targets, key=lambda p: p.pid))
        try:
            title = target.cmdline()[0]
            target.send_signal(signal.SIGKILL)
        except psutil.Error:
            return None  # it ended on its own meanwhile
        return f"{title} pid {target.pid}"
