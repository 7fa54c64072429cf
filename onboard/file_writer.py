"""File writes kept off the real-time loop. A write to disk can block for tens of
milliseconds (a rename waiting on the file system's journal, a process over its
dirty-page budget), and one such write inside a 1 kHz step loses a run of periods.
The loop hands each write to `FileWriter`, whose thread does it; the thread holds
the GIL only between system calls, so the loop keeps its period (PX4's logger
runs in a thread of its own for the same reason). `write_atomic` is the atomic
replace of a small file that the signing state needs."""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Callable
from pathlib import Path

__all__ = ["FileWriter", "write_atomic"]

Job = Callable[[], object]


def write_atomic(path: Path, text: str, mode: int = 0o600) -> None:
    """path replaced by text in one step (written beside it, then renamed over it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    tmp.replace(path)


class FileWriter:
    """A thread that runs file writes in the order given. The thread starts with the
    first job. A job that raises stops no other job; its error is raised by the next
    `wait` or `close` (where the caller can report it), never inside the loop."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._jobs: queue.SimpleQueue[Job | None] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    def submit(self, job: Job) -> None:
        """Run job on the writer's thread (never blocks the caller)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
            self._thread.start()
        self._jobs.put(job)

    def _run(self) -> None:
        while (job := self._jobs.get()) is not None:
            try:
                job()
            except BaseException as exc:  # kept for wait / close
                self._error = self._error or exc

    def wait(self, timeout_s: float = 10.0) -> None:
        """Block until every job submitted so far is done; raise a job's error."""
        if self._thread is not None:
            done = threading.Event()
            self._jobs.put(done.set)
            done.wait(timeout_s)
        self._raise()

    def close(self, timeout_s: float = 10.0) -> None:
        """Finish the jobs, stop the thread; raise a job's error."""
        if self._thread is not None:
            self._jobs.put(None)
            self._thread.join(timeout_s)
            self._thread = None
        self._raise()

    def _raise(self) -> None:
        err, self._error = self._error, None
        if err is not None:
            raise err
