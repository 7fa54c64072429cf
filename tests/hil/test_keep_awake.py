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

import pytest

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
    """SIGKILL of the bench leaves no spinner or watcher behind: each watches its parent;
    nor the watchers' file and its folder, which they remove as they go."""
    code = (
        "import sys, time\n"
        "from hil.keep_awake import KeepAwake\n"
        "k = KeepAwake().__enter__()\n"
        "k.stalls_file.write_text('0 1 2\\n')\n"  # as a stall would leave it
        "print(k.stalls_file, flush=True)\n"
        "print(' '.join(str(p.pid) for p in k.spinners + k.watchers), flush=True)\n"
        "time.sleep(60)\n"
    )
    bench = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert bench.stdout is not None
    stalls = Path(bench.stdout.readline().strip())
    pids = [int(x) for x in bench.stdout.readline().split()]
    assert pids and all(Path(f"/proc/{pid}").exists() for pid in pids)
    assert stalls.exists()
    bench.send_signal(signal.SIGKILL)
    bench.wait()
    assert _wait_until(lambda: all(_zombie(pid) for pid in pids), 5.0), pids
    assert not stalls.parent.exists(), f"{stalls.parent} left behind"


def test_a_watcher_per_cpu_at_the_top_priority_notes_a_cpu_it_could_not_run() -> None:
    """A watcher stopped for 0.4 s is what a vCPU the host took looks like to it: a
    stall on its CPU, of about that length."""
    if os.geteuid() != 0:
        pytest.skip("a watcher needs SCHED_FIFO (root); without it, it claims nothing")
    with KeepAwake() as awake:
        pids = [p.pid for p in awake.watchers]
        assert len(pids) == len(awake.cpus)
        assert _wait_until(
            lambda: all(_policy_and_cpus(pid)[0] == os.SCHED_FIFO for pid in pids), 10.0
        )
        assert [
            (os.sched_getparam(pid).sched_priority, _policy_and_cpus(pid)[1]) for pid in pids
        ] == [(99, {cpu}) for cpu in awake.cpus]
        t0 = time.monotonic_ns()
        os.kill(pids[0], signal.SIGSTOP)
        time.sleep(0.4)
        os.kill(pids[0], signal.SIGCONT)

        def noted() -> list[tuple[int, int, int]]:  # the host may add stalls of its own
            return [
                (cpu, end_ns, n) for cpu, end_ns, n in awake.stalls()
                if cpu == awake.cpus[0] and end_ns > t0 and 0.35e9 <= n <= 1.0e9
            ]  # fmt: skip

        assert _wait_until(lambda: noted() != [], 5.0), awake.stalls()
    assert awake.watchers == [] and awake.stalls() == []
