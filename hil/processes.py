"""Process supervision for the real-time bench: start the daemons and the
groundstation as processes of their own (stdout and stderr to files), signal
them, and collect what each reports when it has exited."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["Process", "Supervisor"]


@dataclass
class Process:
    name: str
    popen: subprocess.Popen[bytes]
    stdout: Path
    stderr: Path

    @property
    def running(self) -> bool:
        return self.popen.poll() is None

    def last_json_line(self) -> dict[str, Any]:
        """The process's last stdout line as JSON ({} when there is none or it is not)."""
        lines = self.stdout.read_text().strip().splitlines()
        try:
            out = json.loads(lines[-1]) if lines else {}
        except json.JSONDecodeError:
            return {}
        return out if isinstance(out, dict) else {}


@dataclass
class Supervisor:
    """The processes of one run, in work_dir."""

    work_dir: Path
    python: str = sys.executable
    processes: list[Process] = field(default_factory=list)

    def spawn(self, name: str, args: list[str]) -> Process:
        """`python ARGS...` with stdout and stderr in work_dir/NAME.out and .err."""
        out, err = self.work_dir / f"{name}.out", self.work_dir / f"{name}.err"
        with out.open("wb") as o, err.open("wb") as e:
            popen = subprocess.Popen([self.python, *args], stdout=o, stderr=e, env=dict(os.environ))
        proc = Process(name, popen, out, err)
        self.processes.append(proc)
        return proc

    def get(self, name: str) -> Process | None:
        return next((p for p in self.processes if p.name == name), None)

    def terminate_all(self) -> None:
        """SIGTERM to every process still running (each shuts down as it would in the field)."""
        for p in self.processes:
            if p.running:
                p.popen.send_signal(signal.SIGTERM)

    def signal(self, name: str, sig: int) -> bool:
        """Send sig to one process (an injected fault: SIGKILL, SIGSTOP, SIGCONT; the
        operator's SIGINT, SIGUSR1, SIGUSR2); whether it was running."""
        p = self.get(name)
        if p is None or not p.running:
            return False
        p.popen.send_signal(sig)
        return True

    def all_exited(self) -> bool:
        return all(not p.running for p in self.processes)

    def reap(self) -> None:
        """Kill what is left and wait for every process."""
        for p in self.processes:
            if p.running:
                p.popen.kill()
            p.popen.wait()
