"""Each vehicle's radio traffic by message, against the link's budget, at N = 2, 4, 8.

    python -m bench.radio [--duration S]

Flies each fleet's short scenario in lockstep for --duration s (the grasped hover,
default 4) and parses every frame the radio channels carried: bytes per second per
vehicle for each message, down (groundstation to vehicle) and up, with the budget of
the scenario's radio (115,200 baud: 11,520 B/s).
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from collections.abc import Callable
from typing import Any

from hil.lockstep import Lockstep
from hil.plant_side import RunOptions
from hil.scenarios import get_scenario
from onboard.protocol import mavlink as mavproto

FLEETS = (("paper-i-rod-short", 2), ("plate-4-short", 4), ("ring-8-short", 8))


def traffic(scenario: str, duration_s: float) -> tuple[dict[str, dict[str, float]], float, float]:
    """{direction: {message: bytes/s per vehicle}}, the budget (B/s), the flown time (s)."""
    bench = Lockstep(get_scenario(scenario), RunOptions(seed=0, duration_s=duration_s))
    seen: dict[str, dict[str, int]] = {"down": defaultdict(int), "up": defaultdict(int)}
    side = bench.side
    for direction, chans in (("down", side.radio_down), ("up", side.radio_up)):
        for ch in chans:
            parser, orig = mavproto.new_link(0, 0), ch.send

            def spy(
                data: bytes,
                orig: Callable[[bytes], None] = orig,
                parser: Any = parser,
                counts: dict[str, int] = seen[direction],
            ) -> None:
                for m in mavproto.parse(parser, data):
                    counts[m.get_type()] += len(m.get_msgbuf())
                orig(data)

            ch.send = spy  # type: ignore[method-assign]
    result = bench.run()
    n = bench.setup.n_vehicles
    per_s = {d: {k: v / n / result.sim_s for k, v in c.items()} for d, c in seen.items()}
    return per_s, side.radio_down[0].imp.bytes_per_s, result.sim_s


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.radio", description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=4.0, help="seconds flown; default 4")
    args = p.parse_args(argv)
    rows: dict[str, dict[int, float]] = defaultdict(dict)
    budget = 0.0
    for name, n in FLEETS:
        per_s, budget, _ = traffic(name, args.duration)
        for direction, msgs in per_s.items():
            for msg, rate in msgs.items():
                rows[f"{direction} {msg}"][n] = rate
            rows[f"{direction} total"][n] = sum(msgs.values())
    ns = [n for _, n in FLEETS]
    print(f"bytes/s per vehicle (budget {budget:g} B/s each way)")
    print(f"{'message':<40}" + "".join(f"{'N = ' + str(n):>10}" for n in ns))
    for key in sorted(rows, key=lambda k: (k.split()[0] != "down", k.endswith("total"), k)):
        print(f"{key:<40}" + "".join(f"{rows[key].get(n, 0.0):>10.0f}" for n in ns))
    for d in ("down", "up"):
        use = [100.0 * rows[f"{d} total"][n] / budget for n in ns]
        print(f"{d + ' use of the budget (%)':<40}" + "".join(f"{u:>10.1f}" for u in use))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
