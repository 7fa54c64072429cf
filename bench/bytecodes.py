"""Python bytecodes per simulated millisecond of a lockstep run, by file and function:
where the interpreter's half of a tick goes (`bench.instructions` counts the machine
instructions but cannot see into Python).

    python -m bench.bytecodes [--scenario NAME] [--skip-s S] [--ticks N] [--top K]

Counted with sys.settrace's opcode events over N ticks from skip_s of simulated time;
the tracing slows those ticks a hundredfold but changes nothing they compute. The
counts are exact and repeatable: a run is deterministic.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path
from types import FrameType
from typing import Any

from bench import write_json

ROOT = str(Path(__file__).resolve().parents[1]) + "/"


def _where(filename: str) -> str:
    if "site-packages/" in filename:
        return filename.split("site-packages/", 1)[1]
    return filename.removeprefix(ROOT)


def count(scenario: str, skip_s: float, ticks: int) -> dict[str, Any]:
    """Bytecodes and Python calls per tick, in total and by (file, function)."""
    from hil.lockstep import Lockstep
    from hil.plant_side import RunOptions
    from hil.scenarios import get_scenario

    ops: Counter[tuple[str, str]] = Counter()
    calls: Counter[tuple[str, str]] = Counter()

    def tracer(frame: FrameType, _event: str, _arg: Any) -> Any:
        frame.f_trace_opcodes = True
        key = (_where(frame.f_code.co_filename), frame.f_code.co_name)
        calls[key] += 1

        def local(_frame: FrameType, event: str, _arg: Any) -> Any:
            if event == "opcode":
                ops[key] += 1
            return local

        return local

    duration = skip_s + ticks * 1e-3 + 0.5
    bench = Lockstep(get_scenario(scenario), RunOptions(seed=0, duration_s=duration))
    side, sense = bench.side, bench.side.sense
    start_ns = round(skip_s * 1e9)
    end_ns = start_ns + ticks * side.dt_ns

    def windowed(t_ns: int) -> None:
        if t_ns == start_ns:
            sys.settrace(tracer)
        elif t_ns == end_ns:
            sys.settrace(None)
        sense(t_ns)

    side.sense = windowed  # type: ignore[method-assign]
    bench.run()
    sys.settrace(None)
    by_file: Counter[str] = Counter()
    for (f, _), n in ops.items():
        by_file[f] += n
    return {
        "scenario": scenario,
        "ticks": ticks,
        "bytecodes_per_tick": sum(ops.values()) / ticks,
        "calls_per_tick": sum(calls.values()) / ticks,
        "by_file_per_tick": {f: n / ticks for f, n in by_file.most_common()},
        "by_function_per_tick": [
            {"function": f"{f}:{fn}", "bytecodes": n / ticks, "calls": calls[(f, fn)] / ticks}
            for (f, fn), n in ops.most_common()
        ],
    }


def report(r: dict[str, Any], top: int) -> None:
    total = r["bytecodes_per_tick"]
    print(f"{r['scenario']}: {r['ticks']} ticks traced")
    print(f"  bytecodes per tick {total:,.0f}, Python calls per tick {r['calls_per_tick']:,.0f}")
    print(f"  {'by file':60s} {'per tick':>9} {'share':>6}")
    for f, n in list(r["by_file_per_tick"].items())[:top]:
        print(f"  {f[-60:]:60s} {n:9,.0f} {100 * n / total:5.1f}%")
    print(f"  {'by function':60s} {'per tick':>9} {'share':>6} {'calls':>6}")
    for row in r["by_function_per_tick"][:top]:
        n = row["bytecodes"]
        name = row["function"][-60:]
        print(f"  {name:60s} {n:9,.0f} {100 * n / total:5.1f}% {row['calls']:6.1f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.bytecodes",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--scenario", default="paper-i-rod", help="lockstep scenario (paper-i-rod)")
    ap.add_argument("--skip-s", type=float, default=2.5, help="simulated s before tracing (2.5)")
    ap.add_argument("--ticks", type=int, default=300, help="1 ms ticks traced (300)")
    ap.add_argument("--top", type=int, default=25, help="rows of each table (25)")
    ap.add_argument("--json", default=".bench/bytecodes.json", help="results file")
    args = ap.parse_args(argv)
    if not 10 <= args.ticks <= 20_000 or not 0.0 <= args.skip_s <= 600.0:
        ap.error("--ticks must be in [10, 20000] and --skip-s in [0, 600] (simulated s)")
    r = count(args.scenario, args.skip_s, args.ticks)
    report(r, args.top)
    write_json(args.json, r)
    return 0


if __name__ == "__main__":
    sys.exit(main())
