"""Keep a VM's vCPUs from halting during a real-time run: one SCHED_IDLE spinner per
CPU. A halted vCPU wakes when the hypervisor gets round to it; on the bench's VM a
500 us sleep overran by 1.8 ms at p99 with the machine idle, with SCHED_FIFO too,
and a 1 kHz loop cannot ride that through. A SCHED_IDLE task runs only when
nothing else wants the CPU and is preempted at once, so the programs lose nothing
and their wake-ups find the vCPU running (p99 60 us). The machine shows 100 % busy
while it runs. Bench only: a companion computer with a core to itself spins its
period instead (the daemon file's `[realtime] spin_us`).

`python -m hil.keep_awake CPU PARENT_PID` is one spinner; it exits when its parent
does (checked about every 0.1 s), so a killed bench leaves none behind, and no
file: the watchers then remove theirs.

Beside each spinner a watcher (`python -m hil.keep_awake watch CPU PARENT_PID FILE`)
sleeps 10 ms at a time at SCHED_FIFO 99, the guest's highest priority: a sleep that
overruns by a tenth of a second or more was a CPU the guest could not run at all,
taken by the host (a vCPU descheduled; this VM's steal time has shown 0 % while it
happened). Each such stall is a line of FILE, the bench's figure of the host's stalls.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import TracebackType

__all__ = ["KeepAwake", "spin", "watch"]

CHECK_EVERY = 1 << 18  # loop turns between looks at the parent (about 0.05 to 0.1 s)
WATCH_SLEEP_NS = 10_000_000
HOST_STALL_MIN_NS = 100_000_000  # a watcher's sleep this much late: the host's stall


def spin(cpu: int, parent_pid: int) -> None:
    """Spin on cpu at SCHED_IDLE until the process parent_pid is no longer our parent."""
    os.sched_setaffinity(0, {cpu})
    os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    while os.getppid() == parent_pid:
        for _ in range(CHECK_EVERY):
            pass


def watch(cpu: int, parent_pid: int, out: Path) -> None:
    """On cpu at SCHED_FIFO 99, sleep WATCH_SLEEP_NS at a time until parent_pid is no
    longer our parent; append "CPU END_MONOTONIC_NS LATE_NS" to out for each sleep that
    woke HOST_STALL_MIN_NS late or more. Without the priority it writes nothing: a late
    wake-up would then be the guest's own load, not the host's."""
    os.sched_setaffinity(0, {cpu})
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))
        top = True
    except (PermissionError, OSError):
        top = False
    while os.getppid() == parent_pid:
        t0 = time.monotonic_ns()
        time.sleep(WATCH_SLEEP_NS * 1e-9)
        t1 = time.monotonic_ns()
        late = t1 - t0 - WATCH_SLEEP_NS
        if top and late >= HOST_STALL_MIN_NS:
            with out.open("a") as f:
                f.write(f"{cpu} {t1} {late}\n")
    _remove_orphaned(out)


def _remove_orphaned(out: Path) -> None:
    """A killed bench cleans nothing up: its watchers remove out and its folder (the
    other watcher may have already; a bench that exited has removed both)."""
    with contextlib.suppress(FileNotFoundError):
        out.unlink()
    with contextlib.suppress(OSError):  # gone already, or not empty
        out.parent.rmdir()


def host_stalls(path: Path) -> list[tuple[int, int, int]]:
    """The watchers' stalls: (cpu, end monotonic ns, length ns), in their file's order."""
    if not path.exists():
        return []
    rows = (line.split() for line in path.read_text().splitlines())
    return [(int(c), int(t), int(n)) for c, t, n in rows]


class KeepAwake:
    """One spinner and one watcher per CPU this process may run on, from enter to exit;
    stalls() gives what the watchers saw so far."""

    def __init__(self, python: str = sys.executable) -> None:
        self.python = python
        self.cpus = sorted(os.sched_getaffinity(0))
        self.spinners: list[subprocess.Popen[bytes]] = []
        self.watchers: list[subprocess.Popen[bytes]] = []
        self._dir: tempfile.TemporaryDirectory[str] | None = None

    def __enter__(self) -> KeepAwake:
        me = str(os.getpid())
        self._dir = tempfile.TemporaryDirectory(prefix="aerocarry-watch-")
        stalls = str(self.stalls_file)
        self.spinners = [self._start(str(cpu), me) for cpu in self.cpus]
        self.watchers = [self._start("watch", str(cpu), me, stalls) for cpu in self.cpus]
        return self

    def _start(self, *args: str) -> subprocess.Popen[bytes]:
        return subprocess.Popen(
            [self.python, "-m", "hil.keep_awake", *args],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )

    @property
    def stalls_file(self) -> Path | None:
        """The watchers' file (None: not entered, or exited)."""
        return None if self._dir is None else Path(self._dir.name) / "stalls"

    def stalls(self) -> list[tuple[int, int, int]]:
        """(cpu, end monotonic ns, length ns) of each host stall the watchers saw."""
        f = self.stalls_file
        return [] if f is None else host_stalls(f)

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        for p in self.spinners + self.watchers:
            p.kill()
        for p in self.spinners + self.watchers:
            p.wait()
        self.spinners, self.watchers = [], []
        if self._dir is not None:
            self._dir.cleanup()
            self._dir = None


if __name__ == "__main__":
    if sys.argv[1] == "watch":
        watch(int(sys.argv[2]), int(sys.argv[3]), Path(sys.argv[4]))
    else:
        spin(int(sys.argv[1]), int(sys.argv[2]))
