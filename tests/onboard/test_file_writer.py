"""The writer thread that keeps file writes off the loop: order, waiting, errors."""

from __future__ import annotations

import functools
from pathlib import Path

import pytest

from onboard.file_writer import FileWriter, write_atomic


def test_jobs_run_in_order_on_another_thread_and_wait_sees_them_done() -> None:
    import threading

    seen: list[tuple[int, str]] = []
    w = FileWriter("test-writer")

    def job(k: int) -> None:
        seen.append((k, threading.current_thread().name))

    for k in range(100):
        w.submit(functools.partial(job, k))
    w.wait()
    assert [k for k, _ in seen] == list(range(100))
    assert {name for _, name in seen} == {"test-writer"}
    w.close()


def test_a_failed_write_is_raised_by_close_and_later_jobs_still_run(tmp_path: Path) -> None:
    w = FileWriter("test-writer")
    w.submit(lambda: write_atomic(tmp_path / "no-such-dir" / "x" / "f.json", "{}", 0o600))
    w.submit(lambda: (tmp_path / "after.txt").write_text("ran"))
    blocked = tmp_path / "file"
    blocked.write_text("")  # a file where a folder must be: mkdir fails
    w.submit(lambda: write_atomic(blocked / "f.json", "{}"))
    with pytest.raises(OSError):
        w.close()
    assert (tmp_path / "after.txt").read_text() == "ran"
    assert (tmp_path / "no-such-dir" / "x" / "f.json").read_text() == "{}"


def test_write_atomic_replaces_the_file_whole_with_owner_only_access(tmp_path: Path) -> None:
    path = tmp_path / "state.json"
    path.write_text("old")
    write_atomic(path, '{"tx": 1}')
    assert path.read_text() == '{"tx": 1}' and path.stat().st_mode & 0o777 == 0o600
    assert [p.name for p in tmp_path.iterdir()] == ["state.json"]  # no temporary left
