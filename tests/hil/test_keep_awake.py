"""The real-time bench's keep-awake spinners: one per CPU, each pinned and at
SCHED_IDLE (so that it takes only time nothing else wants), all gone at exit and
gone on their own when the bench dies."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from hil.keep_awake import KeepAwake


def _policy_and_cpus(pid: int) -> tuple[int, set[int]]:
    return os.sched_getscheduler(pid), os.sched_getaffinity(pid)


def _wait_until(done: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if done():
            return True
        time.sleep(0.02)
    return False


def test_one_idle_spinner_per_cpu_pinned_and_gone_at_exit() -> None:
    with KeepAwake() as awake:
        pids = [p.pid for p in awake.spinners]
        assert len(pids) == len(os.sched_getaffinity(0))
        # each sets its own policy and affinity as it starts
        assert _wait_until(
            lambda: all(_policy_and_cpus(pid)[0] == os.SCHED_IDLE for pid in pids), 10.0
        )
        assert [_policy_and_cpus(pid) for pid in pids] == [
            (os.SCHED_IDLE, {cpu}) for cpu in awake.cpus
        ]
        assert all(p.poll() is None for p in awake.spinners)  # spinning
    assert awake.spinners == []
    for pid in pids:
        assert not Path(f"/proc/{pid}").exists() or _zombie(pid)


def _zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ", 1)[1].startswith("Z")
    except FileNotFoundError:
        return True


def test_a_spinner_whose_bench_is_killed_exits_on_its_own() -> None:
    """SIGKILL of the bench leaves no spinner behind: each watches its parent."""
    code = (
        "import sys, time\n"
        "from hil.keep_awake import KeepAwake\n"
        "k = KeepAwake().__enter__()\n"
        "print(' '.join(str(p.pid) for p in k.spinners), flush=True)\n"
        "time.sleep(60)\n"
    )
    bench = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert bench.stdout is not None
    pids = [int(x) for x in bench.stdout.readline().split()]
    assert pids and all(Path(f"/proc/{pid}").exists() for pid in pids)
    bench.send_signal(signal.SIGKILL)
    bench.wait()
    assert _wait_until(lambda: all(_zombie(pid) for pid in pids), 5.0), pids
