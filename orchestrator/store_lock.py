"""One writer per result store: a file lock held for the whole sweep, and a holder record with a heartbeat.

``STORE/.writer.lock`` is locked with ``filelock`` (flock on Unix). The kernel lets go of it when its
holder dies, however it dies, so on one machine a dead writer's store is free at once. ``STORE/.writer.json``
names the holder (pid, host, start time) for the writer it refuses, and carries a heartbeat refreshed every
``HEARTBEAT_S``; it also keeps exclusion where the file lock does not reach (a shared file system whose
locks each host keeps to itself): a free file lock is not enough while the record is alive, that is beating
within ``STALE_S`` and not naming a pid gone from this host. A dead record is taken over and said so;
a holder that still has the file lock is alive whatever its heartbeat says (a stopped or hung process
may wake up and write), and the refusal shows how old its heartbeat is.

A writer that started an embedded Ray runtime also records it in ``STORE/.writer.ray.json``, so the next
writer can end what a killed one's runtime left running (``workers.ray_leftovers``). Readers (status,
query, compare, report) touch none of these files. All start with ``PREFIX``, which the store does not
count as content.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from filelock import FileLock, Timeout

from dalewm.errors import InputError

PREFIX = ".writer."
LOCK_FILE, HOLDER_FILE = f"{PREFIX}lock", f"{PREFIX}json"
RAY_FILE = f"{PREFIX}ray.json"   # what the writer's embedded Ray runtime is (workers.ray_leftovers)
HEARTBEAT_S = 5.0
STALE_S = 60.0   # a dozen missed beats, and room for clocks of hosts sharing a store to disagree


def _iso(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))


def _pid_running(pid: int) -> bool:
    """Whether ``pid`` is a process of this host that has not exited (a zombie has)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return pid > 0
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state not in ("Z", "X")


@dataclass(frozen=True)
class Holder:
    """A holder record as read from ``STORE/.writer.json``."""

    pid: int
    host: str
    started: str
    heartbeat_unix: float
    token: str

    def age_s(self) -> float:
        return max(0.0, time.time() - self.heartbeat_unix)

    def alive(self) -> bool:
        if self.age_s() > STALE_S:
            return False
        return self.host != socket.gethostname() or _pid_running(self.pid)

    def __str__(self) -> str:
        return f"pid {self.pid} on {self.host}, since {self.started}, heartbeat {self.age_s():.0f} s ago"


def read_holder(root: Path) -> Holder | None:
    try:
        d = json.loads((root / HOLDER_FILE).read_text())
        return Holder(int(d["pid"]), str(d["host"]), str(d["started"]), float(d["heartbeat_unix"]), str(d["token"]))
    except (OSError, ValueError, KeyError, TypeError):
        return None


class StoreLocked(InputError):
    """The store has a live writer: one line naming it."""

    def __init__(self, root: Path, holder: str):
        super().__init__(str(root), "--store", f"in use by another orchestrator ({holder}); pass --wait to wait for it")


class _HeartbeatLock:
    """What both locks share: taking the store (refusing, or polling with ``wait``, naming the holder) and a
    heartbeat thread; a subclass says how to try once (``_try``: None when taken, else who holds it), how to
    beat (``_beat_loop``) and whether it is held."""

    wait: bool
    poll_s: float
    stream: object
    where: str

    def _prepare(self) -> None:
        """What must exist before the first try (a directory)."""

    def acquire(self) -> None:
        """Take the store (a no-op when held)."""
        if self.held:
            return
        self._prepare()
        told = False
        while (holder := self._try()) is not None:
            if not self.wait:
                raise StoreLocked(self.where, holder)
            if not told:
                self._say(f"waiting for the store's writer ({holder}) to finish")
                told = True
            time.sleep(self.poll_s)
        self._stop.clear()
        self._beat = threading.Thread(target=self._beat_loop, name="store-heartbeat", daemon=True)
        self._beat.start()

    def _stop_beating(self) -> None:
        self._stop.set()
        if self._beat is not None:
            self._beat.join()
            self._beat = None

    def _say(self, text: str) -> None:
        stream = self.stream or sys.stderr
        stream.write(f"orchestrator: {text}\n")
        stream.flush()


class StoreLock(_HeartbeatLock):
    """The right to write the store at ``root``: ``acquire`` takes it (or raises ``StoreLocked``, or with
    ``wait`` polls until it is free), ``release`` gives it back. ``lost`` says why the store is no longer
    this writer's, should a taker-over on a host this lock cannot see have found our heartbeat stale."""

    def __init__(self, root: str | os.PathLike, *, wait: bool = False, heartbeat_s: float = HEARTBEAT_S,
                 poll_s: float = 1.0, stream=None):
        self.root = Path(root)
        self.where = str(self.root)
        self.wait, self.heartbeat_s, self.poll_s = wait, heartbeat_s, poll_s
        self.stream = stream
        self._file = FileLock(str(self.root / LOCK_FILE), thread_local=False)  # the process's, not a thread's
        self._token = uuid.uuid4().hex
        self._started = time.time()
        self._held = False
        self._stop = threading.Event()
        self._beat: threading.Thread | None = None
        self._lost: str | None = None

    @property
    def held(self) -> bool:
        return self._held

    @property
    def lost(self) -> str | None:
        return self._lost

    def _prepare(self) -> None:
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(str(self.root), "--store", f"cannot be created ({exc.strerror})") from None

    def release(self) -> None:
        """Stop the heartbeat, remove our holder record and unlock (a no-op when not held)."""
        if not self._held:
            return
        self._stop_beating()
        holder = read_holder(self.root)
        if holder is not None and holder.token == self._token:
            (self.root / HOLDER_FILE).unlink(missing_ok=True)
        self._file.release()
        self._held = False

    # -- internals -----------------------------------------------------------------------------------
    def _try(self) -> str | None:
        """None once the store is ours; else who holds it."""
        try:
            self._file.acquire(timeout=0)
        except Timeout:
            return str(read_holder(self.root) or "its holder record is not written yet")
        except OSError as exc:
            raise InputError(str(self.root), "--store", f"cannot be locked ({exc.strerror or exc})") from None
        holder = read_holder(self.root)
        if holder is not None and holder.alive():  # beating where this file lock does not reach
            self._file.release()
            return str(holder)
        self._started = time.time()
        try:
            self._write()
        except OSError as exc:
            self._file.release()
            raise InputError(str(self.root), "--store", f"cannot record its writer ({exc.strerror})") from None
        self._held = True
        for tmp in self.root.glob(f"{HOLDER_FILE}.tmp-*"):  # a dead writer's half-written record
            tmp.unlink(missing_ok=True)
        if holder is not None:
            self._say(f"took over the store from a dead writer ({holder})")
        return None

    def _write(self) -> None:
        """Replace the holder record in one step, so a reader never sees half of it."""
        tmp = self.root / f"{HOLDER_FILE}.tmp-{self._token[:8]}"
        tmp.write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "started": _iso(self._started),
                                   "heartbeat_unix": time.time(), "token": self._token}))
        os.replace(tmp, self.root / HOLDER_FILE)

    def _beat_loop(self) -> None:
        while not self._stop.wait(self.heartbeat_s):
            holder = read_holder(self.root)
            if holder is not None and holder.token != self._token:
                self._lost = f"the store was taken over by another orchestrator ({holder})"
                self._say(f"stopping: {self._lost}")
                return
            try:
                self._write()  # also puts back a record someone removed: the file lock is still ours
            except OSError:
                pass  # the next beat tries again; a store that stays unwritable goes stale and says so



class ObjectStoreLock(_HeartbeatLock):
    """``StoreLock`` for a store in object storage: the holder record ``URL/.writer.json`` is the lock.

    S3's conditional writes make it exclusive without a lock server: the record is created only if absent
    (``If-None-Match: *``), every heartbeat replaces it only if it is still the version this writer wrote
    (``If-Match``: a taker-over who found it stale has replaced it, and this writer learns it has lost the
    store), and a dead holder's record (no heartbeat for ``STALE_S``, or a pid gone from this host) is taken
    over by replacing exactly the version read, so of two takers-over one wins."""

    def __init__(self, url: str, *, wait: bool = False, heartbeat_s: float = HEARTBEAT_S, poll_s: float = 1.0,
                 stream=None):
        from dalewm import object_storage as remote

        self.url = self.where = url
        self.fs, key = remote.filesystem(url)
        self.bucket, self.key = key.split("/", 1)[0], f"{key.split('/', 1)[1]}/{HOLDER_FILE}" if "/" in key \
            else HOLDER_FILE
        self.wait, self.heartbeat_s, self.poll_s, self.stream = wait, heartbeat_s, poll_s, stream
        self._token = uuid.uuid4().hex
        self._started = time.time()
        self._etag: str | None = None
        self._stop = threading.Event()
        self._beat: threading.Thread | None = None
        self._lost: str | None = None

    @property
    def held(self) -> bool:
        return self._etag is not None

    @property
    def lost(self) -> str | None:
        return self._lost

    def release(self) -> None:
        """Stop the heartbeat and delete our holder record (a no-op when not held)."""
        if not self.held:
            return
        self._stop_beating()
        current = self._read()
        if current is not None and current[0].token == self._token:
            try:
                self.fs.rm_file(f"{self.bucket}/{self.key}")
            except OSError:
                pass   # it goes stale and is taken over
        self._etag = None

    # -- internals -----------------------------------------------------------------------------------
    def _body(self) -> bytes:
        return json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "started": _iso(self._started),
                           "heartbeat_unix": time.time(), "token": self._token}).encode()

    def _read(self) -> tuple[Holder | None, str] | None:
        """(holder, ETag) of the record now, or None when there is none. The ETag is read first: a record
        rewritten in between shows a newer body, so a take-over conditioned on that ETag fails safe."""
        path = f"{self.bucket}/{self.key}"
        try:
            self.fs.invalidate_cache(path)
            tag = self.fs.info(path)["ETag"]
            data = self.fs.cat_file(path)
        except FileNotFoundError:
            return None
        except Exception as exc:
            from dalewm.object_storage import is_storage_error

            if not is_storage_error(exc):
                raise
            raise InputError(self.url, "--store", f"cannot read its writer ({' '.join(str(exc).split())[:200]})") from None
        try:
            d = json.loads(data)
            holder = Holder(int(d["pid"]), str(d["host"]), str(d["started"]), float(d["heartbeat_unix"]), str(d["token"]))
        except (ValueError, KeyError, TypeError):
            holder = None
        return holder, tag

    def _put(self, **condition) -> str | None:
        """Write our record under ``condition``; its new ETag, or None when the condition failed."""
        try:
            out = self.fs.call_s3("put_object", Bucket=self.bucket, Key=self.key, Body=self._body(), **condition)
        except FileExistsError:
            return None
        except Exception as exc:
            from dalewm.object_storage import is_storage_error

            if not is_storage_error(exc):
                raise
            code = getattr(exc.__cause__, "response", {}).get("Error", {}).get("Code")
            if code in ("PreconditionFailed", "412") or "precondition" in str(exc).lower().replace("-", ""):
                return None
            raise InputError(self.url, "--store", f"cannot record its writer ({' '.join(str(exc).split())[:200]})") from None
        return out["ETag"]

    def _try(self) -> str | None:
        self._started = time.time()
        etag = self._put(IfNoneMatch="*")
        if etag is not None:
            self._etag = etag
            return None
        current = self._read()
        if current is None:
            return "its holder record went away just now; trying again"
        holder, tag = current
        if holder is not None and holder.alive():
            return str(holder)
        etag = self._put(IfMatch=tag)   # replace exactly the dead record we read: one taker-over wins
        if etag is None:
            return "another orchestrator is taking the store over"
        self._etag = etag
        self._say(f"took over the store from a dead writer ({holder or 'an unreadable holder record'})")
        return None

    def _beat_loop(self) -> None:
        while not self._stop.wait(self.heartbeat_s):
            try:
                etag = self._put(IfMatch=self._etag)
            except InputError:
                continue   # the next beat tries again; a bucket that stays unreachable goes stale
            if etag is None:
                try:
                    current = self._read()
                except InputError:
                    current = None
                self._lost = f"the store was taken over by another orchestrator ({current[0] if current else 'gone'})"
                self._say(f"stopping: {self._lost}")
                return
            self._etag = etag


def lock_for(store, *, wait: bool = False, **kwargs):
    """The writer lock of ``store`` (a ``ResultStore``): a file lock for a directory, the conditional-write
    record for object storage."""
    if store.url is not None:
        return ObjectStoreLock(store.url, wait=wait, **kwargs)
    return StoreLock(store.root, wait=wait, **kwargs)
