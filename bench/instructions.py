"""Instructions and simulated cache misses per simulated millisecond of a lockstep
run, counted by valgrind's callgrind: figures the shared VM's noise does not move.

    python -m bench.instructions [--scenario NAME] [--skip-s S] [--window-s S]
                                 [--against REV]

--against REV counts a git revision's tree too (in a temporary worktree, its
compiled kernels warmed natively first) and prints the difference: a before and
after in one command.

The run is the ordinary lockstep bench in one process, under callgrind with its
instrumentation off until skip_s of simulated time (the pre-flight and the take-off
behind it), then on for window_s (client requests from `c/callgrind_window.c`).
Callgrind counts every instruction the process executes and simulates this
machine's level-1 caches and its core's own level-2 cache (read from sysfs; the
VM's reported L3 is the host's, shared with other guests, and is left out). The
counts are repeatable to a fraction of a per cent from run to run, where the
wall-clock realtime factor moves by a tenth, so a change's effect on the tick can be
measured before and after it; they are not a time (a tick's time also depends on the
host's caches and neighbours). About 2 minutes for a 2 s window.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SHIM = Path(__file__).with_name("c") / "callgrind_window.c"
CACHE = Path(".bench") / "callgrind"
EVENTS = ("Ir", "I1mr", "D1mr", "D1mw", "DLmr", "DLmw")  # reported, of callgrind's
# where the instructions are, by shared object (a regular expression on its file name)
GROUPS = (
    ("Python interpreter", r"libpython|python3\.\d+$"),
    ("NumPy", r"numpy|_multiarray|_umath|openblas"),
    ("MuJoCo", r"mujoco"),
    ("Pinocchio and its bindings", r"pinocchio|boost_python|eigenpy"),
    ("numba's dispatch and runtime", r"numba|_dispatcher|_nrt_python|_helperlib"),
    ("ctypes and libffi", r"_ctypes|libffi"),
    ("our C frames (MAVLink, CAN)", r"mav_frames|fc_frames|arm_frames"),
    ("libc (malloc, memcpy) and libm", r"libc\.so|libm\.so|ld-linux"),
    ("hashing (signing)", r"libcrypto|_hashlib|_sha"),
    ("compiled kernels and other unnamed code (numba's JIT)", r"^\?*$"),
)


def shim() -> Path:
    """The client requests' library, built once with cc against valgrind's header."""
    from onboard.protocol import cbuild

    so = CACHE / cbuild.digest(SHIM.read_bytes()) / "callgrind_window.so"
    if not so.exists():
        cbuild.compile_shared(SHIM, Path("/usr/include"), so)
    return so.resolve()


def cache_options() -> list[str]:
    """--I1, --D1 and --LL as cpu0's L1i, L1d and L2 (sysfs); [] (callgrind's own
    detection) where sysfs does not say."""
    out, root = {}, Path("/sys/devices/system/cpu/cpu0/cache")
    for index in sorted(root.glob("index*")):
        try:
            level = int((index / "level").read_text())
            kind = (index / "type").read_text().strip()
            size = (index / "size").read_text().strip()
            ways = int((index / "ways_of_associativity").read_text())
            line = int((index / "coherency_line_size").read_text())
        except (OSError, ValueError):
            return []
        size_b = int(size[:-1]) * 1024 if size.endswith("K") else int(size)
        name = {(1, "Instruction"): "I1", (1, "Data"): "D1", (2, "Unified"): "LL"}.get(
            (level, kind)
        )
        if name:
            out[name] = f"--{name}={size_b},{ways},{line}"
    return list(out.values()) if len(out) == 3 else []


def child(scenario: str, skip_s: float, window_s: float, result: Path, so: Path) -> None:
    """The lockstep run of the tree on sys.path, instrumented for the window only (the
    shim so's requests); the window's ticks to result. Imports only hil's public names,
    so it runs against older trees too."""
    from hil.lockstep import Lockstep
    from hil.plant_side import RunOptions
    from hil.scenarios import get_scenario

    lib = ctypes.CDLL(str(so))
    bench = Lockstep(get_scenario(scenario), RunOptions(seed=0, duration_s=skip_s + window_s))
    side, sense = bench.side, bench.side.sense
    start_ns, end_ns = round(skip_s * 1e9), round((skip_s + window_s) * 1e9)
    state = {"ticks": 0, "on": False, "done": False}

    def windowed(t_ns: int) -> None:
        if not state["on"] and not state["done"] and t_ns >= start_ns:
            state["on"] = True
            lib.window_start()
        elif state["on"] and t_ns >= end_ns:
            lib.window_stop()
            state["on"], state["done"] = False, True
        state["ticks"] += state["on"]
        sense(t_ns)

    side.sense = windowed  # type: ignore[method-assign]
    out = bench.run()
    if state["on"]:
        lib.window_stop()
    result.write_text(
        json.dumps(
            {
                "ticks": state["ticks"],
                "outcome": out.outcome,
                "sim_s": out.sim_s,
                "under_valgrind": bool(lib.under_valgrind()),
            }
        )
    )


_NAME = re.compile(r"^(c?ob)=(?:\((\d+)\))?\s*(.*)$")


class _Names:
    """Callgrind's compressed object names: "ob=(n) name" first, "ob=(n)" after."""

    def __init__(self) -> None:
        self.names: dict[str, str] = {}

    def resolve(self, num: str | None, name: str) -> str:
        if num is None:
            return name or "?"
        if name:
            self.names[num] = name
        return self.names.get(num, "?")


def _add(row: list[int], fields: list[str], n_events: int) -> None:
    if len(row) < n_events:
        row.extend([0] * (n_events - len(row)))
    for i, v in enumerate(fields):
        row[i] += int(v)


def object_costs(path: Path) -> tuple[list[str], dict[str, list[int]]]:
    """The events and each shared object's own (exclusive) costs in a callgrind file."""
    events: list[str] = []
    names = _Names()
    costs: dict[str, list[int]] = defaultdict(list)
    ob, skip_next = "?", False
    for raw in path.read_text(errors="replace").splitlines():
        m = _NAME.match(raw)
        if raw.startswith("events:"):
            events = raw.split()[1:]
        elif m:
            key, num, name = m.groups()
            resolved = names.resolve(num, name)
            ob = resolved if key == "ob" else ob
        elif raw.startswith("calls="):
            skip_next = True  # the next cost line is the call's inclusive cost
        elif raw and (raw[0].isdigit() or raw[0] in "+-*"):
            if not skip_next:
                _add(costs[ob], raw.split()[1:], len(events))
            skip_next = False
    return events, costs


def group_of(obj: str) -> str:
    base = Path(obj).name
    for name, pattern in GROUPS:
        if re.search(pattern, base):
            return name
    return "other libraries"


def summarise(path: Path, ticks: int) -> dict[str, Any]:
    """Per tick: the totals of EVENTS, and Ir and I1mr by group (GROUPS)."""
    events, costs = object_costs(path)
    idx = {e: events.index(e) for e in EVENTS if e in events}
    totals = {e: sum(row[i] for row in costs.values()) / ticks for e, i in idx.items()}
    groups: dict[str, dict[str, float]] = defaultdict(lambda: {"Ir": 0.0, "I1mr": 0.0})
    for obj, row in costs.items():
        g = groups[group_of(obj)]
        g["Ir"] += row[idx["Ir"]] / ticks
        g["I1mr"] += row[idx["I1mr"]] / ticks if "I1mr" in idx else 0.0
    ordered = dict(sorted(groups.items(), key=lambda kv: -kv[1]["Ir"]))
    return {"ticks": ticks, "per_tick": totals, "by_group_per_tick": ordered}


def report(summary: dict[str, Any], scenario: str) -> None:
    t = summary["per_tick"]
    print(f"{scenario}: {summary['ticks']} ticks (1 ms each) counted by callgrind")
    print(f"  instructions per tick      {t['Ir']:12,.0f}")
    for e, what in (
        ("I1mr", "L1 instruction misses"),
        ("D1mr", "L1 data read misses"),
        ("D1mw", "L1 data write misses"),
        ("DLmr", "L2 data read misses"),
    ):
        if e in t:
            print(f"  {what + ' per tick':27s}{t[e]:12,.0f}")
    print(f"  {'where the instructions are':52s} {'Ir/tick':>10} {'share':>6} {'I1mr/tick':>10}")
    for name, g in summary["by_group_per_tick"].items():
        share = 100.0 * g["Ir"] / t["Ir"]
        print(f"  {name:52s} {g['Ir']:10,.0f} {share:5.1f}% {g['I1mr']:10,.0f}")


def count(tree: Path, scenario: str, skip_s: float, window_s: float, so: Path) -> dict[str, Any]:
    """The window's summary for the tree at `tree` (this script run as a file, the tree
    on PYTHONPATH), its kernels first warmed by a native run; RuntimeError if not counted."""
    valgrind = shutil.which("valgrind")
    assert valgrind is not None
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "count_window.py"  # alone in its folder: nothing it shadows
        shutil.copy(Path(__file__), script)
        out, result = Path(tmp) / "callgrind.out", Path(tmp) / "result.json"
        args = [
            str(script), "--child", str(result), "--shim", str(so), "--scenario", scenario,
            "--skip-s", str(skip_s), "--window-s", str(window_s),
        ]  # fmt: skip
        env = {**os.environ, "PYTHONPATH": str(tree), "PYTHONHASHSEED": "0"}
        for cmd in (
            [sys.executable, *args],  # native: numba's cache, the C frames built
            [valgrind, "--tool=callgrind", "--instr-atstart=no", "--cache-sim=yes",
             *cache_options(), f"--callgrind-out-file={out}", sys.executable, *args],
        ):  # fmt: skip
            done = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True)
            if done.returncode != 0 or not result.exists():
                raise RuntimeError(f"{' '.join(cmd[:3])} ... in {tree}:\n{done.stderr[-3000:]}")
        run = json.loads(result.read_text())
        if not run["under_valgrind"] or run["ticks"] == 0:
            raise RuntimeError(f"nothing counted in {tree}: {run}")
        summary = summarise(out, run["ticks"])
    summary.update(scenario=scenario, outcome=run["outcome"], cache=cache_options())
    return summary


def compare(before: dict[str, Any], after: dict[str, Any], label: str) -> None:
    """The per-tick differences, after against before."""
    print(f"{label}, per tick: before -> after (change)")
    for e in EVENTS:
        a, b = before["per_tick"].get(e), after["per_tick"].get(e)
        if a:
            print(f"  {e:52s} {a:10,.0f} -> {b:10,.0f} ({100 * (b / a - 1):+.2f} %)")
    for name, g in after["by_group_per_tick"].items():
        a = before["by_group_per_tick"].get(name, {}).get("Ir", 0.0)
        print(f"  {name:52s} {a:10,.0f} -> {g['Ir']:10,.0f} ({g['Ir'] - a:+,.0f})")


def _worktree(rev: str, where: Path) -> None:
    cmd = ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(where), rev]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"--against {rev}: {done.stderr.strip()}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.instructions",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--scenario", default="paper-i-rod", help="lockstep scenario (paper-i-rod)")
    ap.add_argument("--skip-s", type=float, default=3.0, help="simulated s before counting (3)")
    ap.add_argument("--window-s", type=float, default=2.0, help="simulated s counted (2)")
    ap.add_argument("--against", metavar="REV", help="also count this git revision; the change")
    ap.add_argument("--json", default=".bench/instructions.json", help="results file")
    ap.add_argument("--child", metavar="RESULT", help=argparse.SUPPRESS)
    ap.add_argument("--shim", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if not 0.5 <= args.window_s <= 60.0 or not 0.0 <= args.skip_s <= 600.0:
        ap.error("--window-s must be in [0.5, 60] and --skip-s in [0, 600] (simulated s)")
    if args.child:
        child(args.scenario, args.skip_s, args.window_s, Path(args.child), Path(args.shim))
        return 0
    if shutil.which("valgrind") is None:
        print("bench.instructions: valgrind is not on PATH (Debian: apt install valgrind)",
              file=sys.stderr)  # fmt: skip
        return 2
    try:
        so = shim()  # built before valgrind starts, and its errors said plainly
    except (OSError, RuntimeError) as exc:
        why = f"cannot build {SHIM.name} against valgrind's header valgrind/callgrind.h"
        print(f"bench.instructions: {why}: {exc}", file=sys.stderr)
        return 2
    if args.against:  # before two minutes of counting, not after
        known = [
            "git",
            "-C",
            str(ROOT),
            "rev-parse",
            "--verify",
            "--quiet",
            f"{args.against}^{{commit}}",
        ]
        if subprocess.run(known, capture_output=True).returncode != 0:
            print(f"bench.instructions: --against {args.against}: not a commit of {ROOT}",
                  file=sys.stderr)  # fmt: skip
            return 2
    window = (args.scenario, args.skip_s, args.window_s, so)
    more = ", then the other tree: 6 to 10 more (its kernels compile)" if args.against else ""
    print(f"under callgrind: about 2 minutes{more} ...", file=sys.stderr)
    try:
        summary = count(ROOT, *window)
        results: dict[str, Any] = summary
        if args.against:
            with tempfile.TemporaryDirectory() as tmp:
                tree = Path(tmp) / "tree"
                _worktree(args.against, tree)
                try:
                    before = count(tree, *window)
                finally:
                    subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                                    str(tree)], capture_output=True)  # fmt: skip
            results = {"before": {"rev": args.against, **before}, "after": summary}
    except RuntimeError as exc:
        print(f"bench.instructions: {exc}", file=sys.stderr)
        return 1
    report(summary, args.scenario)
    if args.against:
        compare(before, summary, f"{args.against} -> this tree")
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
