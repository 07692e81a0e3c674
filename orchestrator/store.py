"""The result store: one Zarr 3 hierarchy per store directory, written by the orchestrator alone.

Layout (see ``LAYOUT`` for the text of docs/results-store.md)::

    STORE/zarr.json                      root group; attrs.format = STORE_FORMAT ("dalewm-results/6")
    STORE/jobs/<job id>/zarr.json        one group per finished or failed job: attrs = the job record
    STORE/jobs/<job id>/<stage>/...      one group per StageResult: arrays with dimension_names,
                                         attrs.metrics {name: {value, n[, per_unit]}}, attrs.result_attrs
    STORE/sweeps/<name>__<sweep id>/     one group per sweep definition: attrs = name, jobs, runs
    STORE/datasets/<collect job id>/     the collected dataset (its own Zarr group)
    STORE/checkpoints/<train job id>/    the training job's checkpoints (epoch_NNN.ckpt, NNN the epoch from 001)
    STORE/reports/<sweep name>/          the aggregate job's Markdown report and figures
    STORE/status.json                    the running orchestrator's live state (atomically replaced)
    STORE/.writer.lock, .writer.json     the writer's lock and its holder record (``orchestrator.store_lock``)
    STORE/.writer.ray.json               the writer's embedded Ray runtime, for reaping (``workers.ray_leftovers``)

A store is a directory or an object-storage URL (``s3://bucket/prefix``, ``dalewm.object_storage``). A
remote store is worked on through a local working copy (the node cache's mirror of the URL): opening it
downloads what changed of the records (``jobs``, ``sweeps``, ``reports``, the root and ``status.json``;
datasets and checkpoints are fetched by the jobs that open them, on their own nodes), and its writer
uploads each record, dataset, report and sweep entry as it commits it locally, the group's ``zarr.json``
last, so a reader of the bucket sees a record whole or not at all.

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

from dalewm import object_storage as remote
from dalewm.errors import InputError
from dalewm.results import Metric, StageResult
from orchestrator.record_writer import RecordWriter
from orchestrator.store_format import STORE_FORMAT
from orchestrator.store_lock import PREFIX as LOCK_PREFIX
if TYPE_CHECKING:
    from orchestrator.job_graph import JobGraph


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
STATUS_PUSH_S = 2.0   # a remote store's live status is uploaded at most this often (and at the end)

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


def provenance(device: str | None = None, numerics: str | None = None) -> dict:
    """Where and with what a result was computed; ``numerics``: the matmul path of the process that ran the
    job's model work (``dalewm.numerics``), None for jobs without any."""
    from importlib import metadata

    from dalewm.version import code_version, git_commit

    versions = {}
    for pkg in ("torch", "numpy", "scipy", "zarr", "ray", "lightning", "pymunk", "mujoco", "dm-control"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    return {"git_commit": git_commit(), "code_version": code_version(), "packages": versions,
            "python": platform.python_version(), "host": socket.gethostname(), "device": device or "cpu",
            "numerics": numerics}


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
        self.url: str | None = None   # the object-storage URL of a remote store
        if remote.is_remote(root):
            try:
                self.url = remote.normalize(str(root))
            except ValueError as exc:
                raise InputError(str(root), where, str(exc).split(": ", 1)[-1]) from None
            if remote.protocol(self.url) not in remote.PROTOCOLS:
                raise InputError(str(root), where, f"object storage must be one of {', '.join(p + '://' for p in remote.PROTOCOLS)}")
            self.root = remote.local_path(self.url)   # the working copy
        else:
            self.root = Path(os.path.abspath(root))  # jobs in other processes and on other nodes get absolute paths
        self.where = where
        self.writer = RecordWriter(self.commit)   # the store's one writer (the orchestrator's)
        self._status_pushed = 0.0
        if self.url is not None:
            self.refresh(writable)
        if (self.root / "zarr.json").exists():
            try:
                attrs = _attrs(self.root)
            except (OSError, ValueError, zarr.errors.BaseZarrError) as exc:
                raise InputError(self.location, "format", f"not a readable result store ({exc.__class__.__name__})") from None
            fmt = attrs.get("format")
            if fmt != STORE_FORMAT:
                raise InputError(self.location, "format", f"written by an incompatible version (format {fmt!r}; this "
                                                          f"code reads {STORE_FORMAT!r}): rerun the sweep into a new store")
        elif not writable:
            raise InputError(self.location, where, "no result store here (run a sweep first)")
        elif self.url is not None:
            if any(not k.startswith(LOCK_PREFIX) for k in self._remote(lambda: remote.listing(self.url))):
                raise InputError(self.url, where, "holds objects and is not a result store (nor an empty prefix)")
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
        if self.url is not None:
            self._remote(lambda: [remote.publish(self.root / f"{name}/zarr.json", remote.join(self.url, name, "zarr.json"))
                                for name in ("jobs", "sweeps")] + [
                remote.publish(self.root / "zarr.json", remote.join(self.url, "zarr.json"))])

    # -- object storage ------------------------------------------------------------------------------
    @property
    def location(self) -> str:
        """The store as every node names it: its URL, or its absolute directory."""
        return self.url or str(self.root)

    PULLED = ("jobs", "sweeps", "reports")   # what a remote store's working copy mirrors (besides its root files)
    ROOT_FILES = ("zarr.json", "status.json")

    def refresh(self, writable: bool = False) -> None:
        """Bring a remote store's working copy up to date with the bucket: download the records, sweep entries,
        reports and root files that changed, and drop local ones the bucket no longer has (the bucket is the
        truth; a record committed here but never uploaded is run again). A no-op for a local store."""
        if self.url is None:
            return
        manifest_path = self.root / ".remote-etags.json"
        try:
            known = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
        except (OSError, ValueError):
            known = {}

        def pull():
            if writable:
                remote.filesystem(self.url)[0].ls(self.url.split("://", 1)[1].split("/")[0])  # the bucket answers
            found: dict[str, str] = {}
            for prefix in self.PULLED:
                found.update({f"{prefix}/{k}": tag for k, tag in remote.listing(remote.join(self.url, prefix)).items()})
            fs, key = remote.filesystem(self.url)
            for name in self.ROOT_FILES:
                try:
                    found[name] = str(fs.info(f"{key}/{name}").get("ETag"))
                except FileNotFoundError:
                    pass
            return found

        found = self._remote(pull)
        changed = [k for k, tag in found.items() if known.get(k) != tag or not (self.root / k).exists()]
        self.root.mkdir(parents=True, exist_ok=True)
        self._remote(lambda: remote.download(self.url, changed, self.root))
        for prefix in self.PULLED:
            base = self.root / prefix
            for path in (base.rglob("*") if base.is_dir() else ()):
                rel = path.relative_to(self.root).as_posix()
                if path.is_file() and rel not in found and not rel.startswith(f"{prefix}/.staging"):
                    path.unlink()
            for path in sorted(base.rglob("*") if base.is_dir() else (), key=lambda p: -len(p.parts)):
                if path.is_dir() and not any(path.iterdir()):
                    path.rmdir()   # a removed record's empty directories are no group
        for name in self.ROOT_FILES:
            if name not in found:
                (self.root / name).unlink(missing_ok=True)
        tmp = manifest_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(found))
        os.replace(tmp, manifest_path)

    def _remote(self, action):
        """Run one object-storage call; what the bucket refuses or cannot be reached for is one line."""
        try:
            return action()
        except ImportError:
            raise InputError(self.location, self.where, "object storage needs s3fs (pip install -e '.[s3]')") from None
        except FileNotFoundError as exc:
            raise InputError(self.location, self.where, f"bucket or key not found ({exc})") from None
        except PermissionError as exc:
            raise InputError(self.location, self.where, f"access denied ({exc})") from None
        except Exception as exc:
            if not remote.is_storage_error(exc):
                raise
            reason = " ".join(str(exc).split())[:200]
            raise InputError(self.location, self.where, f"object storage failed ({type(exc).__name__}: {reason})") from None

    def publish_output(self, path: str | os.PathLike, last: tuple[str, ...] = ("zarr.json",)) -> None:
        """Upload a job's finished output under the working copy (a dataset, a report) to the bucket, before
        its record says it is there. A no-op for a local store."""
        if self.url is None:
            return
        rel = Path(os.path.abspath(path)).relative_to(self.root).as_posix()
        self._remote(lambda: remote.publish(path, remote.join(self.url, rel), last=last))

    # -- paths ---------------------------------------------------------------------------------------
    def dataset_dir(self, job_id: str) -> Path:
        return self.root / "datasets" / job_id

    def checkpoint_dir(self, job_id: str) -> str:
        """Where a training job writes: under the store, as every node names it (a remote store's training
        task writes on its own node and uploads the finished run)."""
        return f"{self.location}/checkpoints/{job_id}"

    def report_dir(self, sweep_name: str) -> Path:
        return self.root / "reports" / sweep_name

    def stored_paths(self, outputs):
        """A job's outputs as its record keeps them: every path under the store relative to the store's
        root, so a store that is moved, copied or mounted elsewhere still finds its files."""
        if isinstance(outputs, dict):
            return {k: self.stored_paths(v) for k, v in outputs.items()}
        if isinstance(outputs, str) and self.url is not None and outputs.startswith(self.url + "/"):
            return outputs[len(self.url) + 1:]
        if isinstance(outputs, (str, Path)) and not remote.is_remote(outputs):
            path = Path(os.path.abspath(outputs))
            return path.relative_to(self.root).as_posix() if path.is_relative_to(self.root) else str(outputs)
        return outputs

    def local_paths(self, outputs):
        """A record's outputs as paths on this machine (relative ones resolved against the store's root)."""
        if isinstance(outputs, dict):
            return {k: self.local_paths(v) for k, v in outputs.items()}
        if isinstance(outputs, str):
            if remote.is_remote(outputs) or os.path.isabs(outputs):
                return outputs
            return remote.join(self.url, outputs) if self.url is not None else str(self.root / outputs)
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
        if self.url is not None:
            url = remote.join(self.url, "jobs", record.id)
            self._remote(lambda: (remote.remove(url, first=["zarr.json"]),
                                remote.publish(self.root / "jobs" / record.id, url, last=["zarr.json"])))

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
        self._publish_sweep(key)
        return key

    def _publish_sweep(self, key: str) -> None:
        if self.url is not None:
            self._remote(lambda: remote.publish(self.root / "sweeps" / key, remote.join(self.url, "sweeps", key),
                                              last=["zarr.json"]))

    def finish_sweep_run(self, key: str, exit_code: int, counts: dict) -> None:
        path = self.root / "sweeps" / key
        group = zarr.open_group(str(path), mode="a")
        runs = list(group.attrs.get("runs", []))
        if runs:
            runs[-1] = {**runs[-1], "finished": now(), "exit_code": exit_code, "counts": counts}
        group.attrs.update({"runs": jsonable(runs), "updated": now()})
        self._publish_sweep(key)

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
    def write_status(self, status: dict, final: bool = False) -> None:
        tmp = self.root / f".status-{os.getpid()}.json"
        tmp.write_text(json.dumps(jsonable(status)))
        os.replace(tmp, self.root / "status.json")
        if self.url is not None and (final or time.monotonic() - self._status_pushed >= STATUS_PUSH_S):
            self._status_pushed = time.monotonic()
            try:
                remote.publish(self.root / "status.json", remote.join(self.url, "status.json"))
            except Exception as exc:
                if not remote.is_storage_error(exc):
                    raise   # the live view is best effort: the next tick tries again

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
