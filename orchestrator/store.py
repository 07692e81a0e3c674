"""The result store: one Zarr 3 hierarchy per store directory, written by the orchestrator alone.

Layout (see ``LAYOUT`` for the README text)::

    STORE/zarr.json                      root group; attrs.format = STORE_FORMAT ("dalewm-results/4")
    STORE/jobs/<job id>/zarr.json        one group per finished or failed job: attrs = the job record
    STORE/jobs/<job id>/<stage>/...      one group per StageResult: arrays with dimension_names,
                                         attrs.metrics {name: {value, n[, per_unit]}}, attrs.result_attrs
    STORE/sweeps/<name>__<sweep id>/     one group per sweep definition: attrs = name, jobs, runs
    STORE/datasets/<collect job id>/     the collected dataset (its own Zarr group)
    STORE/checkpoints/<train job id>/    the training job's checkpoints (epoch_NNN.ckpt, NNN the epoch from 001)
    STORE/reports/<sweep name>/          the aggregate job's Markdown report and figures
    STORE/status.json                    the running orchestrator's live state (atomically replaced)
    STORE/.writer.lock, .writer.json     the writer's lock and its holder record (``orchestrator.store_lock``)

A job's group is assembled in ``STORE/.staging`` and renamed into ``jobs/`` only when every array and
attribute is written, so a reader sees a record whole or not at all; records are buffered and written in
blocks by the store's one writer thread (``orchestrator.record_writer``). Nothing is consolidated: readers
open groups with ``use_consolidated=False``. One process writes a store at a time, the holder of its
``StoreLock``; whatever it finds in ``.staging`` or half-collected in ``datasets`` when it takes the lock
is a dead writer's (``remove_leftovers``).
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import socket
import time
import uuid
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import zarr
import zarr.errors

from dalewm.errors import InputError
from dalewm.results import Metric, StageResult
from orchestrator.record_writer import RecordWriter
from orchestrator.store_lock import PREFIX as LOCK_PREFIX
if TYPE_CHECKING:
    from orchestrator.job_graph import JobGraph

# Part of every job id: a new store format never reuses old results. 2: job configurations are the
# typed configs of orchestrator.job_graph (training settings gained weight_decay and logger). 3: every
# metric with per-unit values names them (``per_unit``), so readers need no table of metric names. 4: an
# evaluation names its solver (``solver: {kind, ...}`` instead of ``cem``) and whether it warm-starts.
STORE_FORMAT = "dalewm-results/4"


class JobState(StrEnum):
    """A job's state: in the store (done, failed) or in a running scheduler (the others)."""

    PENDING = "pending"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"
    SKIPPED = "skipped"
    BLOCKED = "blocked"
    WAITING = "waiting"   # ready, but what it needs is not free on the cluster now


DONE, FAILED = JobState.DONE, JobState.FAILED

# What reading a damaged stored file raises (truncated JSON, a garbage chunk, a missing key)
UNREADABLE = (OSError, ValueError, TypeError, KeyError, RuntimeError)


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
    outputs: dict | None = None   # dataset path, checkpoint paths by epoch, report path (relative to the store root)

    def attrs(self, stages: list[StageResult]) -> dict:
        return jsonable({
            "record": "job", "format": STORE_FORMAT, "id": self.id, "kind": self.kind, "label": self.label,
            "config": self.config, "deps": self.deps, "state": self.state, "started": self.started,
            "finished": self.finished, "duration_s": self.duration_s, "error": self.error,
            "provenance": self.provenance or {}, "outputs": self.outputs or {},
            "stages": [s.stage for s in stages],
            "metrics": {s.stage: {k: m.to_dict() for k, m in s.metrics.items()} for s in stages},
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
        "metrics": {k: m.to_dict() for k, m in result.metrics.items()},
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
        self.root = Path(os.path.abspath(root))  # jobs in other processes and on other nodes get absolute paths
        self.where = where
        self.writer = RecordWriter(self.commit)   # the store's one writer (the orchestrator's)
        if (self.root / "zarr.json").exists():
            try:
                attrs = _attrs(self.root)
            except (OSError, ValueError, zarr.errors.BaseZarrError) as exc:
                raise InputError(str(self.root), "format", f"not a readable result store ({exc.__class__.__name__})") from None
            fmt = attrs.get("format")
            if fmt != STORE_FORMAT:
                raise InputError(str(self.root), "format",
                                 f"written by an incompatible version (format {fmt!r}; this code reads {STORE_FORMAT!r})")
        elif not writable:
            raise InputError(str(self.root), where, "no result store here (run a sweep first)")
        elif self.root.exists() and (not self.root.is_dir() or any(not p.name.startswith(LOCK_PREFIX)
                                                                    for p in self.root.iterdir())):
            raise InputError(str(self.root), where, "exists and is not a result store (nor an empty directory)")
        if writable:
            probe = self.root if self.root.exists() else existing_parent(self.root)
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

    def stored_paths(self, outputs):
        """A job's outputs as its record keeps them: every path under the store relative to the store's
        root, so a store that is moved, copied or mounted elsewhere still finds its files."""
        if isinstance(outputs, dict):
            return {k: self.stored_paths(v) for k, v in outputs.items()}
        if isinstance(outputs, (str, Path)):
            path = Path(os.path.abspath(outputs))
            return path.relative_to(self.root).as_posix() if path.is_relative_to(self.root) else str(outputs)
        return outputs

    def local_paths(self, outputs):
        """A record's outputs as paths on this machine (relative ones resolved against the store's root)."""
        if isinstance(outputs, dict):
            return {k: self.local_paths(v) for k, v in outputs.items()}
        if isinstance(outputs, str):
            return str(self.root / outputs)
        return outputs

    def remove_leftovers(self) -> list[Path]:
        """Remove what writers killed mid-write left: records half-assembled in ``.staging`` (or an old record
        moved aside there), datasets half-collected or moved aside by ``DatasetWriter``
        (``datasets/.<id>.partial-*``, ``.<id>.old-*``) and status files never renamed into place. Only the
        lock holder calls this, before its jobs start: every writer of these is the orchestrator's own
        process (collect jobs write their dataset there, Ray tasks only return episodes), so anything there
        belongs to a writer that is gone. Returns what was removed."""
        found = [*(self.root / ".staging").glob("*"), *(self.root / "datasets").glob(".*.partial-*"),
                 *(self.root / "datasets").glob(".*.old-*"), *self.root.glob(".status-*.json")]
        for path in found:
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
        return found

    # -- job records ---------------------------------------------------------------------------------
    def commit(self, record: JobRecord, stages: list[StageResult]) -> None:
        """Write one job's group: assembled in staging, then renamed into ``jobs/``. Called by ``writer``
        (``store.writer.add(record, stages)`` buffers a record for it)."""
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
        found = [attrs for attrs in _child_attrs(self.root / "jobs") if attrs.get("record") == "job"]
        return {attrs["id"]: attrs for attrs in sorted(found, key=lambda a: a["id"])}

    def record(self, job_id: str) -> dict | None:
        path = self.root / "jobs" / job_id
        if not (path / "zarr.json").exists():
            return None
        try:
            attrs = _attrs(path)
        except UNREADABLE as exc:
            reason = " ".join(str(exc).split())[:200]
            raise InputError(str(path / "zarr.json"), "",
                             f"unreadable job record ({exc.__class__.__name__}: {reason})") from None
        return attrs if attrs.get("record") == "job" else None

    def stage(self, job_id: str, stage: str) -> StageResult:
        """A stored StageResult read back (arrays in memory); a damaged group or chunk is an InputError
        naming its path (a truncated or corrupt store is bad input, not a crash)."""
        path = self.root / "jobs" / job_id / stage
        try:
            group = zarr.open_group(str(path), mode="r", use_consolidated=False)
            attrs = dict(group.attrs)
            result = StageResult(stage=attrs["stage"], attrs=attrs.get("result_attrs", {}))
            result.metrics.update({name: Metric.from_dict(m) for name, m in attrs.get("metrics", {}).items()})
            members = sorted(group.arrays(), key=lambda kv: kv[0])  # zarr lists members in no fixed order
        except UNREADABLE as exc:
            reason = " ".join(str(exc).split())[:200]
            raise InputError(str(path), "",
                             f"unreadable stored result ({exc.__class__.__name__}: {reason})") from None
        for name, arr in members:
            try:
                result.arrays[name] = (tuple(arr.metadata.dimension_names or ()), np.asarray(arr[...]))
            except UNREADABLE as exc:
                reason = " ".join(str(exc).split())[:200]
                raise InputError(str(path / name), "",
                                 f"unreadable stored array ({exc.__class__.__name__}: {reason})") from None
        return result

    def stage_path(self, job_id: str, stage: str) -> str:
        """The group path inside the store, for ``xarray.open_zarr(store.root, group=...)``."""
        return f"jobs/{job_id}/{stage}"

    # -- sweeps --------------------------------------------------------------------------------------
    def sweep_key(self, graph: JobGraph) -> str:
        return f"{graph.sweep.name}__{graph.sweep_id()}"

    def current_sweep_id(self, name: str) -> str | None:
        """The id of the definition that readers show under ``name`` (the newest), if any."""
        return next((s["sweep_id"] for s in self.sweeps() if s["name"] == name), None)

    def write_sweep(self, graph: JobGraph, definition: dict, source: str) -> str:
        """Record the sweep's definition and job list (before any job runs, so status sees pending jobs)."""
        key = self.sweep_key(graph)
        path = self.root / "sweeps" / key
        group = zarr.open_group(str(path), mode="a")
        runs = list(group.attrs.get("runs", []))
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
        found = [attrs for attrs in _child_attrs(self.root / "sweeps") if attrs.get("record") == "sweep"]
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


def _attrs(path: Path) -> dict:
    """A group's attributes, read through zarr. Raises zarr's or json's own error: each caller names
    what it was reading (the store's root, a job record)."""
    return dict(zarr.open_group(str(path), mode="r", use_consolidated=False).attrs)


def _child_attrs(path: Path) -> list[dict]:
    """The attributes of every child group of ``path`` (none when it is not there); zarr reads them
    concurrently, so listing a store of thousands of records stays fast."""
    if not (path / "zarr.json").exists():
        return []
    try:
        group = zarr.open_group(str(path), mode="r", use_consolidated=False)
        return [dict(child.attrs) for name, child in group.groups() if not name.startswith(".")]
    except UNREADABLE as exc:
        # the concurrent listing does not say which child broke: read them one by one to name it
        bad, error = path / "zarr.json", exc
        for child in sorted(path.iterdir()):
            if child.name.startswith(".") or not (child / "zarr.json").is_file():
                continue
            try:
                _attrs(child)
            except UNREADABLE as child_exc:
                bad, error = child / "zarr.json", child_exc
                break
        reason = " ".join(str(error).split())[:200]
        raise InputError(str(bad), "", f"unreadable store entry ({error.__class__.__name__}: {reason})") from None


def existing_parent(path: Path) -> Path:
    """The nearest existing directory at or above ``path`` (what would have to be writable to create it)."""
    p = path.absolute()
    while not p.exists():
        p = p.parent
    return p


LAYOUT = __doc__
