"""The store's one writer: job records buffered by the scheduler and committed from a background thread.

The scheduler must never wait on Zarr while jobs finish, and a store must have one writer. ``RecordWriter``
keeps both: ``add`` buffers a (record, stages) pair, the thread commits whatever arrived within
``block_wait_s`` of the first as one block, ``flush`` returns once every buffered record is committed
(re-raising a commit's error in the caller's thread), and without a started thread ``flush`` commits
in the caller's thread. How a record is laid out is the store's business (``commit``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class RecordWriter:
    def __init__(self, commit: Callable[[object, list], None]):
        self._commit = commit
        self._buffer: list[tuple[object, list]] = []
        self._cond = threading.Condition()
        self._thread: threading.Thread | None = None
        self._writing = 0
        self._stop = False
        self._error: BaseException | None = None
        self.write_s = 0.0      # time spent committing records (for the overhead figures)

    def add(self, record, stages: list, on_commit: Callable[[], None] | None = None) -> None:
        """Buffer a finished (or failed) job; the thread (or ``flush``) commits it, then calls ``on_commit``
        (what says "done": a job is shown finished only once its record is in the store)."""
        with self._cond:
            self._buffer.append((record, list(stages), on_commit))
            self._cond.notify_all()

    def pending(self) -> int:
        with self._cond:
            return len(self._buffer) + self._writing

    def start(self, block_wait_s: float = 0.5) -> None:
        """Commit buffered records from one background thread, in blocks."""
        if self._thread is not None:
            return
        self._stop = False
        self._thread = threading.Thread(target=self._loop, args=(block_wait_s,), name="store-writer", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Commit what is buffered, then end the thread."""
        if self._thread is None:
            return
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        self._thread.join()
        self._thread = None
        self._raise_error()

    def flush(self) -> int:
        """Return once every buffered record is committed; the number committed."""
        if self._thread is not None:
            with self._cond:
                n = len(self._buffer) + self._writing
                self._cond.notify_all()
                while self._buffer or self._writing:
                    self._cond.wait()
            self._raise_error()
            return n
        with self._cond:
            block = list(self._buffer)
        for item in block:
            self._commit_block([item])
            with self._cond:
                self._buffer.pop(0)
        return len(block)

    def _loop(self, block_wait_s: float) -> None:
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
                self._commit_block(block)
            except BaseException as exc:  # noqa: BLE001 - re-raised in the scheduler's thread by flush()
                self._error = exc
            finally:
                with self._cond:
                    self._writing = 0
                    self._cond.notify_all()

    def _commit_block(self, block) -> None:
        t = time.perf_counter()
        for record, stages, on_commit in block:
            self._commit(record, stages)
            if on_commit is not None:
                on_commit()
        self.write_s += time.perf_counter() - t

    def _raise_error(self) -> None:
        if self._error is not None:
            exc, self._error = self._error, None
            raise exc
