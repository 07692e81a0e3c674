"""One writer per result store: a file lock held for the whole sweep, and a holder record with a heartbeat.

``STORE/.writer.lock`` is locked with ``filelock`` (flock on Unix). The kernel lets go of it when its
holder dies, however it dies, so on one machine a dead writer's store is free at once. ``STORE/.writer.json``
names the holder (pid, host, start time) for the writer it refuses, and carries a heartbeat refreshed every
``HEARTBEAT_S``; it also keeps exclusion where the file lock does not reach (a shared file system whose
locks each host keeps to itself): a free file lock is not enough while the record is alive, that is beating
within ``STALE_S`` and not naming a pid gone from this host. A dead record is taken over and said so;
a holder that still has the file lock is alive whatever its heartbeat says (a stopped or hung process
may wake up and write), and the refusal shows how old its heartbeat is.

Readers (status, query, compare, report) touch neither file. Both start with ``PREFIX``, which the store
does not count as content.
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


class StoreLock:
    """The right to write the store at ``root``: ``acquire`` takes it (or raises ``StoreLocked``, or with
    ``wait`` polls until it is free), ``release`` gives it back. ``lost`` says why the store is no longer
    this writer's, should a taker-over on a host this lock cannot see have found our heartbeat stale."""

    def __init__(self, root: str | os.PathLike, *, wait: bool = False, heartbeat_s: float = HEARTBEAT_S,
                 poll_s: float = 1.0, stream=None):
        self.root = Path(root)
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

    def acquire(self) -> None:
        """Take the store (a no-op when held), making its directory if needed."""
        if self._held:
            return
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(str(self.root), "--store", f"cannot be created ({exc.strerror})") from None
        told = False
        while (holder := self._try()) is not None:
            if not self.wait:
                raise StoreLocked(self.root, holder)
            if not told:
                self._say(f"waiting for the store's writer ({holder}) to finish")
                told = True
            time.sleep(self.poll_s)
        self._stop.clear()
        self._beat = threading.Thread(target=self._beat_loop, name="store-heartbeat", daemon=True)
        self._beat.start()

    def release(self) -> None:
        """Stop the heartbeat, remove our holder record and unlock (a no-op when not held)."""
        if not self._held:
            return
        self._stop.set()
        if self._beat is not None:
            self._beat.join()
            self._beat = None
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

    def _say(self, text: str) -> None:
        stream = self.stream or sys.stderr
        stream.write(f"orchestrator: {text}\n")
        stream.flush()
