"""The result store: one Zarr 3 hierarchy per store directory, written by the orchestrator alone.

Layout (see ``LAYOUT`` for the README text)::

    STORE/zarr.json                      root group; attrs.format = STORE_FORMAT ("dalewm-results/2")
    STORE/jobs/<job id>/zarr.json        one group per finished or failed job: attrs = the job record
    STORE/jobs/<job id>/<stage>/...      one group per StageResult: arrays with dimension_names,
                                         attrs.metrics {name: {value, n}}, attrs.result_attrs
    STORE/sweeps/<name>__<sweep id>/     one group per sweep definition: attrs = name, jobs, runs
    STORE/datasets/<collect job id>/     the collected dataset (its own Zarr group)
    STORE/checkpoints/<train job id>/    the training job's checkpoints (epoch_NNN.ckpt, NNN the epoch from 001)
    STORE/reports/<sweep name>/          the aggregate job's Markdown report and figures
    STORE/status.json                    the running orchestrator's live state (atomically replaced)

A job's group is assembled in ``STORE/.staging`` and renamed into ``jobs/`` only when every array and
attribute is written, so a reader sees a record whole or not at all; records are buffered and written in
blocks by one writer thread of the orchestrator. Nothing is consolidated: readers open groups with ``use_consolidated=False``.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import socket
import threading
import time
import uuid
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import zarr

from dalewm.errors import InputError
from dalewm.results import Metric, StageResult
if TYPE_CHECKING:
    from orchestrator.job_graph import JobGraph

# Part of every job id: a new store format never reuses old results. 2: job configurations are the
# typed configs of orchestrator.job_graph (training settings gained weight_decay and logger).
STORE_FORMAT = "dalewm-results/2"


class JobState(StrEnum):
    """A job's state: in the store (done, failed) or in a running scheduler (the others)."""

    PENDING = "pending"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"
    SKIPPED = "skipped"
    BLOCKED = "blocked"


DONE, FAILED = JobState.DONE, JobState.FAILED


def jsonable(obj):
    """Attributes as plain JSON (numpy scalars and arrays become numbers and lists; NaN becomes null)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if np.isfinite(f) else None
    if isinstance(obj, Path):
        return str(obj)
    if obj is None or isinstance(obj, (int, str)):
        return obj
    return str(obj)


def now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime()) + f".{int(time.time() * 1000) % 1000:03d}Z"


def provenance(device: str | None = None) -> dict:
    """Where and with what a result was computed."""
    from importlib import metadata

    from dalewm.version import code_version, git_commit

    versions = {}
    for pkg in ("torch", "numpy", "scipy", "zarr", "ray", "lightning", "pymunk", "mujoco", "dm-control"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    return {"git_commit": git_commit(), "code_version": code_version(), "packages": versions,
            "python": platform.python_version(), "host": socket.gethostname(), "device": device or "cpu"}


@dataclass
class JobRecord:
    """What the store keeps about one job besides its arrays."""

    id: str
    kind: str
    label: str
    config: dict
    deps: list[str]
    state: str                 # done | failed
    started: str
    finished: str
    duration_s: float
    error: str | None = None
    provenance: dict | None = None
    outputs: dict | None = None   # dataset path, checkpoint paths by epoch, report path

    def attrs(self, stages: list[StageResult]) -> dict:
        return jsonable({
            "record": "job", "format": STORE_FORMAT, "id": self.id, "kind": self.kind, "label": self.label,
            "config": self.config, "deps": self.deps, "state": self.state, "started": self.started,
            "finished": self.finished, "duration_s": self.duration_s, "error": self.error,
            "provenance": self.provenance or {}, "outputs": self.outputs or {},
            "stages": [s.stage for s in stages],
            "metrics": {s.stage: {k: {"value": m.value, "n": m.n} for k, m in s.metrics.items()} for s in stages},
            "real_costs": {s.stage: s.attrs["real_cost"] for s in stages if s.attrs.get("real_cost")},
        })


def _write_stage(group: zarr.Group, result: StageResult) -> None:
    sizes: dict[str, int] = {}
    for name, (dims, values) in result.arrays.items():
        for d, n in zip(dims, values.shape):
            if sizes.setdefault(d, n) != n:
                raise ValueError(f"stage {result.stage}: dimension {d!r} has sizes {sizes[d]} and {n}")
    sub = group.create_group(result.stage)
    sub.attrs.update(jsonable({
        "stage": result.stage,
        "metrics": {k: {"value": m.value, "n": m.n} for k, m in result.metrics.items()},
        "result_attrs": result.attrs,
    }))
    for name, (dims, values) in result.arrays.items():
        arr = np.asarray(values)
        if arr.dtype.kind in "OU":
            arr = arr.astype(str)
            dtype = str
        elif arr.dtype.kind == "b":
            arr, dtype = arr.astype(np.int8), np.int8
        else:
            dtype = arr.dtype
        chunks = tuple(max(1, n) for n in arr.shape)
        fill = np.nan if arr.dtype.kind == "f" else ("" if dtype is str else 0)
        z = sub.create_array(name, shape=arr.shape, dtype=dtype, chunks=chunks, dimension_names=tuple(dims),
                             fill_value=fill)
        if arr.size:
            z[...] = arr


class ResultStore:
    """A store directory. ``writable=True`` creates it if needed and refuses what cannot be written."""

    def __init__(self, root: str | os.PathLike, *, writable: bool = False, where: str = "--store"):
        self.root = Path(root)
        self.where = where
        self._buffer: list[tuple[JobRecord, list[StageResult]]] = []
        self._cond = threading.Condition()
        self._writer: threading.Thread | None = None
        self._writing = 0
        self._stop = False
        self._writer_error: BaseException | None = None
        self.write_s = 0.0      # time spent writing records (for the overhead figures)
        meta = self.root / "zarr.json"
        if meta.exists():
            try:
                attrs = json.loads(meta.read_text()).get("attributes", {})
            except (OSError, ValueError) as exc:
                raise InputError(str(self.root), "format", f"not a readable result store ({exc.__class__.__name__})") from None
            fmt = attrs.get("format")
            if fmt != STORE_FORMAT:
                raise InputError(str(self.root), "format",
                                 f"written by an incompatible version (format {fmt!r}; this code reads {STORE_FORMAT!r})")
        elif not writable:
            raise InputError(str(self.root), where, "no result store here (run a sweep first)")
        elif self.root.exists() and (not self.root.is_dir() or any(self.root.iterdir())):
            raise InputError(str(self.root), where, "exists and is not a result store (nor an empty directory)")
        if writable:
            probe = self.root if self.root.exists() else _existing_parent(self.root)
            if not probe.is_dir():
                raise InputError(str(self.root), where, f"cannot be created ({probe} is not a directory)")
            if not os.access(probe, os.W_OK | os.X_OK):
                raise InputError(str(self.root), where, f"not writable ({probe} denies writing)")

    # -- creation ------------------------------------------------------------------------------------
    def create(self) -> None:
        """Create the root group (idempotent); called only once a sweep is known to be runnable."""
        if (self.root / "zarr.json").exists():
            return
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            root = zarr.open_group(str(self.root), mode="a")
            root.attrs.update({"format": STORE_FORMAT, "created": now()})
            for name in ("jobs", "sweeps"):
                root.require_group(name)
        except OSError as exc:
            raise InputError(str(self.root), self.where, f"cannot create the store ({exc.strerror})") from None

    # -- paths ---------------------------------------------------------------------------------------
    def dataset_dir(self, job_id: str) -> Path:
        return self.root / "datasets" / job_id

    def checkpoint_dir(self, job_id: str) -> Path:
        return self.root / "checkpoints" / job_id

    def report_dir(self, sweep_name: str) -> Path:
        return self.root / "reports" / sweep_name

    # -- job records ---------------------------------------------------------------------------------
    def add(self, record: JobRecord, stages: list[StageResult]) -> None:
        """Buffer a finished (or failed) job; the writer thread (or ``flush``) writes it."""
        with self._cond:
            self._buffer.append((record, list(stages)))
            self._cond.notify_all()

    def pending_writes(self) -> int:
        with self._cond:
            return len(self._buffer) + self._writing

    def start_writer(self, block_wait_s: float = 0.5) -> None:
        """Write buffered records from one background thread (still the only writer), in blocks of
        whatever arrived within ``block_wait_s`` of the first, so the scheduler never waits on Zarr."""
        if self._writer is not None:
            return
        self._stop = False
        self._writer = threading.Thread(target=self._write_loop, args=(block_wait_s,), name="store-writer",
                                        daemon=True)
        self._writer.start()

    def stop_writer(self) -> None:
        """Write what is buffered, then end the writer thread."""
        if self._writer is None:
            return
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        self._writer.join()
        self._writer = None
        self._raise_writer_error()

    def _write_loop(self, block_wait_s: float) -> None:
        while True:
            with self._cond:
                while not self._buffer and not self._stop:
                    self._cond.wait()
                if not self._buffer and self._stop:
                    return
            time.sleep(0 if self._stop else block_wait_s)  # let a block gather
            with self._cond:
                block, self._buffer = self._buffer, []
                self._writing = len(block)
            try:
                self._write_block(block)
            except BaseException as exc:  # noqa: BLE001 - re-raised in the scheduler's thread by flush()
                self._writer_error = exc
            finally:
                with self._cond:
                    self._writing = 0
                    self._cond.notify_all()

    def _write_block(self, block) -> None:
        t = time.perf_counter()
        for record, stages in block:
            self._commit(record, stages)
        self.write_s += time.perf_counter() - t

    def _raise_writer_error(self) -> None:
        if self._writer_error is not None:
            exc, self._writer_error = self._writer_error, None
            raise exc

    def flush(self) -> int:
        """Return once every buffered record is written (each assembled in staging, then renamed into
        ``jobs/``); without a writer thread the records are written here."""
        if self._writer is not None:
            with self._cond:
                n = len(self._buffer) + self._writing
                self._cond.notify_all()
                while self._buffer or self._writing:
                    self._cond.wait()
            self._raise_writer_error()
            return n
        with self._cond:
            block = list(self._buffer)
        written = 0
        for record, stages in block:
            self._write_block([(record, stages)])
            with self._cond:
                self._buffer.pop(0)
            written += 1
        return written

    def _commit(self, record: JobRecord, stages: list[StageResult]) -> None:
        staging_root = self.root / ".staging"
        staging_root.mkdir(exist_ok=True)
        staging = staging_root / f"{record.id}-{uuid.uuid4().hex[:8]}"
        try:
            group = zarr.open_group(str(staging), mode="w")
            for stage in stages:
                _write_stage(group, stage)
            group.attrs.update(record.attrs(stages))  # the group's metadata last
            target = self.root / "jobs" / record.id
            if target.exists():
                trash = staging_root / f"{record.id}-old-{uuid.uuid4().hex[:8]}"
                os.rename(target, trash)
                os.rename(staging, target)
                shutil.rmtree(trash, ignore_errors=True)
            else:
                os.rename(staging, target)
        finally:
            shutil.rmtree(staging, ignore_errors=True)

    def records(self) -> dict[str, dict]:
        """Every committed job record (attrs only), by job id."""
        jobs = self.root / "jobs"
        out = {}
        if not jobs.is_dir():
            return out
        for entry in sorted(jobs.iterdir()):
            meta = entry / "zarr.json"
            if entry.name.startswith(".") or not meta.exists():
                continue
            attrs = json.loads(meta.read_text()).get("attributes", {})
            if attrs.get("record") == "job":
                out[attrs["id"]] = attrs
        return out

    def record(self, job_id: str) -> dict | None:
        meta = self.root / "jobs" / job_id / "zarr.json"
        if not meta.exists():
            return None
        attrs = json.loads(meta.read_text()).get("attributes", {})
        return attrs if attrs.get("record") == "job" else None

    def stage(self, job_id: str, stage: str) -> StageResult:
        """A stored StageResult read back (arrays in memory)."""
        group = zarr.open_group(str(self.root / "jobs" / job_id / stage), mode="r", use_consolidated=False)
        attrs = dict(group.attrs)
        result = StageResult(stage=attrs["stage"], attrs=attrs.get("result_attrs", {}))
        for name, m in attrs.get("metrics", {}).items():
            result.metrics[name] = Metric(float("nan") if m["value"] is None else float(m["value"]), int(m["n"]))
        for name, arr in sorted(group.arrays(), key=lambda kv: kv[0]):  # zarr lists members in no fixed order
            result.arrays[name] = (tuple(arr.metadata.dimension_names or ()), np.asarray(arr[...]))
        return result

    def stage_path(self, job_id: str, stage: str) -> str:
        """The group path inside the store, for ``xarray.open_zarr(store.root, group=...)``."""
        return f"jobs/{job_id}/{stage}"

    # -- sweeps --------------------------------------------------------------------------------------
    def sweep_key(self, graph: JobGraph) -> str:
        return f"{graph.sweep.name}__{graph.sweep_id()}"

    def write_sweep(self, graph: JobGraph, definition: dict, source: str) -> str:
        """Record the sweep's definition and job list (before any job runs, so status sees pending jobs)."""
        key = self.sweep_key(graph)
        path = self.root / "sweeps" / key
        runs = []
        if (path / "zarr.json").exists():
            runs = json.loads((path / "zarr.json").read_text()).get("attributes", {}).get("runs", [])
        group = zarr.open_group(str(path), mode="a")
        runs.append({"started": now(), "pid": os.getpid()})
        group.attrs.update(jsonable({
            "record": "sweep", "format": STORE_FORMAT, "name": graph.sweep.name, "sweep_id": graph.sweep_id(),
            "source": source, "definition": definition, "baseline": graph.sweep.baseline,
            "jobs": [j.to_dict() for j in graph.jobs], "runs": runs, "updated": now(),
        }))
        return key

    def finish_sweep_run(self, key: str, exit_code: int, counts: dict) -> None:
        path = self.root / "sweeps" / key
        group = zarr.open_group(str(path), mode="a")
        runs = list(group.attrs.get("runs", []))
        if runs:
            runs[-1] = {**runs[-1], "finished": now(), "exit_code": exit_code, "counts": counts}
        group.attrs.update({"runs": jsonable(runs), "updated": now()})

    def sweeps(self, latest_only: bool = True) -> list[dict]:
        """Sweep records, newest definition per name first unless ``latest_only=False``."""
        base = self.root / "sweeps"
        found = []
        if base.is_dir():
            for entry in base.iterdir():
                meta = entry / "zarr.json"
                if entry.name.startswith(".") or not meta.exists():
                    continue
                attrs = json.loads(meta.read_text()).get("attributes", {})
                if attrs.get("record") == "sweep":
                    found.append(attrs)
        found.sort(key=lambda a: a.get("updated", ""), reverse=True)
        if not latest_only:
            return found
        seen, out = set(), []
        for s in found:
            if s["name"] not in seen:
                seen.add(s["name"])
                out.append(s)
        return sorted(out, key=lambda a: a["name"])

    # -- live status ---------------------------------------------------------------------------------
    def write_status(self, status: dict) -> None:
        tmp = self.root / f".status-{os.getpid()}.json"
        tmp.write_text(json.dumps(jsonable(status)))
        os.replace(tmp, self.root / "status.json")

    def read_status(self) -> dict | None:
        path = self.root / "status.json"
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError):
            return None


def _existing_parent(path: Path) -> Path:
    p = path.absolute()
    while not p.exists():
        p = p.parent
    return p


LAYOUT = __doc__
