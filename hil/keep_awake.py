"""Keep a VM's vCPUs from halting during a real-time run: one SCHED_IDLE spinner per
CPU. A halted vCPU wakes when the hypervisor gets round to it; on the bench's VM a
500 us sleep overran by 1.8 ms at p99 with the machine idle, with SCHED_FIFO too,
and a 1 kHz loop cannot ride that through. A SCHED_IDLE task runs only when
nothing else wants the CPU and is preempted at once, so the programs lose nothing
and their wake-ups find the vCPU running (p99 60 us). The machine shows 100 % busy
while it runs. Bench only: a companion computer with a core to itself spins its
period instead (the daemon file's `[realtime] spin_us`).

`python -m hil.keep_awake CPU PARENT_PID` is one spinner; it exits when its parent
does (checked about every 0.1 s), so a killed bench leaves none behind.
"""

from __future__ import annotations

import os
import subprocess
import sys
from types import TracebackType

__all__ = ["KeepAwake", "spin"]

CHECK_EVERY = 1 << 18  # loop turns between looks at the parent (about 0.05 to 0.1 s)


def spin(cpu: int, parent_pid: int) -> None:
    """Spin on cpu at SCHED_IDLE until the process parent_pid is no longer our parent."""
    os.sched_setaffinity(0, {cpu})
    os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    while os.getppid() == parent_pid:
        for _ in range(CHECK_EVERY):
            pass


class KeepAwake:
    """One spinner per CPU this process may run on, from enter to exit."""

    def __init__(self, python: str = sys.executable) -> None:
        self.python = python
        self.cpus = sorted(os.sched_getaffinity(0))
        self.spinners: list[subprocess.Popen[bytes]] = []

    def __enter__(self) -> KeepAwake:
        me = str(os.getpid())
        self.spinners = [
            subprocess.Popen(
                [self.python, "-m", "hil.keep_awake", str(cpu), me],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            for cpu in self.cpus
        ]
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        for p in self.spinners:
            p.kill()
        for p in self.spinners:
            p.wait()
        self.spinners = []


if __name__ == "__main__":
    spin(int(sys.argv[1]), int(sys.argv[2]))
