"""`make bench`: time the 1 kHz onboard step and the 25 Hz planner step.

Each benchmark is warmed up, then timed call by call with perf_counter_ns over
several rounds; the table shows medians and 99th percentiles in microseconds,
and .bench/results.json keeps {name: {"median_us", "p99_us", "n", "target_us"}}.
"""

from __future__ import annotations

import argparse
import atexit
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from bench import write_json
from groundstation.coordination import end_effector_target
from groundstation.planner import VehiclePlanner
from groundstation.trajectory import PaperTrajectory
from hil.emulators.slcan import SlcanDevice
from onboard.core.controller import Setpoint
from onboard.core.estimator import NeighbourEstimate
from onboard.core.state_filter import MocapPose
from onboard.core.step import OnboardCore
from onboard.failsafe import Monitor, Trigger, VehicleObservation, vehicle_conditions
from onboard.links.can_bus import open_can
from onboard.links.uri import LinkUri, UdpLink
from onboard.model.dynamics import GraspModel, VehicleDynamics, payload_forces
from onboard.model.params import resolve_setup
from onboard.protocol import arm_can
from onboard.protocol import mavlink as mavproto
from onboard.protocol.arm_can import ArmCodec
from onboard.protocol.mav_codec import MavCodec
from onboard.protocol.signing import Signing

TARGETS_US = {"onboard_step": 30.0, "planner_step": 500.0}  # issue 14: onboard_step <= 30 us


def _time(
    fn: Callable[[], object], n: int, warmup: int, between: Callable[[], object] | None = None
) -> np.ndarray:
    """n calls of fn timed one by one (us), after warmup untimed; between, if given, runs
    untimed before each timed call."""
    for _ in range(warmup):
        fn()
    out = np.empty(n)
    clock = time.perf_counter_ns
    for k in range(n):
        if between is not None:
            between()
        t0 = clock()
        fn()
        out[k] = clock() - t0
    return out / 1000.0


def benchmarks() -> dict[str, Callable[[], object]]:
    setup = resolve_setup("paper-i-rod")
    g = setup.grasps[0]
    obj = PaperTrajectory().sample(30.0)
    target = end_effector_target(obj, np.array(g.r_O_m), g.yaw_rad)
    planner = VehiclePlanner.starting_at(setup.vehicle, target, np.radians(g.initial_arm_deg))
    nu0 = planner.nu
    q0 = np.concatenate((nu0[:3], [0.0, 0.0, 0.0], nu0[3:]))

    core = OnboardCore(setup, 0, q0)
    sp = Setpoint.hold(q0)
    clock = {"t_ns": 0}

    def onboard_step() -> object:
        clock["t_ns"] += 1_000_000
        return core.step(clock["t_ns"], (), sp)

    core_m = OnboardCore(setup, 0, q0)
    pose = MocapPose(0, q0[:3].copy(), np.array([1.0, 0.0, 0.0, 0.0]))
    clock_m = {"t_ns": 0}

    def onboard_step_with_mocap() -> object:
        clock_m["t_ns"] += 1_000_000
        return core_m.step(clock_m["t_ns"], (pose,), sp)

    ring = resolve_setup("ring-8")  # every pair neighbours: seven estimates and the echo
    core_n = OnboardCore(ring, 0, q0)
    clock_n = {"t_ns": 0}

    def onboard_step_with_neighbours() -> object:
        """A ring-8 vehicle's step with its seven neighbours' estimates and its echo, 40 ms
        old, as the node hands them over each step."""
        clock_n["t_ns"] += 1_000_000
        mass = core_n.mass_estimate_kg
        nb = [NeighbourEstimate(mass + 0.01 * j, 40_000_000) for j in range(7)]
        return core_n.step(clock_n["t_ns"], (), sp, nb, NeighbourEstimate(mass, 40_000_000))

    traj = PaperTrajectory()
    tick = {"k": 0}

    def planner_step() -> object:
        tick["k"] += 1
        o = traj.sample(22.0 + (tick["k"] % 1000) * 0.04)
        return planner.step(0.04, end_effector_target(o, np.array(g.r_O_m), g.yaw_rad), 0.14)

    dyn = VehicleDynamics(setup.vehicle)
    grasp = GraspModel.for_vehicle(setup, 0)
    qd = np.linspace(-0.2, 0.2, 8)
    X = np.ones((8, 6))
    X[:, 0] = qd

    def vehicle_terms() -> object:
        return dyn.terms(q0, qd)

    vt = dyn.terms(q0, qd)

    def payload_step() -> object:
        return payload_forces(grasp, vt, X, 2, 2)

    fs = setup.vehicle.failsafe
    obs = VehicleObservation(40_000_000, 40_000_000, 4_000_000, False, False, 40_000_000, 0,
                             0, 100_000_000, 5_000_000, 0, 0, 0, 0.28, 6.1, 0)  # fmt: skip
    monitor, since = Monitor(fs.hold_delay_s), dict[Trigger, int]()
    tick_fs = {"t_ns": 0}

    def failsafe_rows() -> object:
        """One evaluation of the vehicle's rows (the node runs it at 100 Hz: a tenth of
        this per 1 kHz step)."""
        tick_fs["t_ns"] += 10_000_000
        return monitor.update(vehicle_conditions(fs, obs, since, tick_fs["t_ns"]), tick_fs["t_ns"])

    goal = dict.fromkeys(arm_can.signal_names(arm_can.GOAL), 0.123)
    c_can, py_can = ArmCodec(), ArmCodec(use_c=False)
    state = c_can.encode(arm_can.STATE, {k.replace("goal", "present"): v for k, v in goal.items()})

    radio = _radio_frames()
    return {
        "onboard_step": onboard_step,
        "failsafe_rows": failsafe_rows,
        "onboard_step_with_mocap": onboard_step_with_mocap,
        "onboard_step_with_neighbours": onboard_step_with_neighbours,
        "planner_step": planner_step,
        "vehicle_terms": vehicle_terms,
        "payload_forces": payload_step,
        # the arm's CAN frames (ARM_GOAL out, ARM_STATE in: 200 Hz each), by the C
        # frames (the codec's backend: "c" where a compiler is) and by cantools
        f"arm_goal_encode_{c_can.backend}": lambda: c_can.encode(arm_can.GOAL, goal),
        "arm_goal_encode_cantools": lambda: py_can.encode(arm_can.GOAL, goal),
        f"arm_state_decode_{c_can.backend}": lambda: c_can.decode(*state),
        "arm_state_decode_cantools": lambda: py_can.decode(*state),
        # the radio's AEROCARRY_TRAJECTORY (25 Hz a vehicle), signed: packed at the
        # groundstation, parsed and checked at the vehicle, by the C frames and pymavlink
        **radio,
        **_empty_reads(),
    }


def _empty_reads() -> dict[str, Callable[[], object]]:
    """A read of a link with nothing waiting, as most of a daemon's reads each step: a
    UDP link nobody sends to, and the daemon's slcan bus on the bench's adapter (a pty,
    as in the real-time bench), opened and read empty. Closed at exit."""
    udp = UdpLink(LinkUri("udpin", "127.0.0.1", 0, "", 0))
    dev = SlcanDevice()
    bus = open_can("slcan", dev.tty_path, 1_000_000)
    for _ in range(100):  # the bus opens the channel ('O'); the adapter answers
        dev.recv(timeout=0.0)
        time.sleep(0.005)
        while bus.recv(timeout=0.0) is not None:
            pass
    for close in (udp.close, dev.shutdown, bus.shutdown):
        atexit.register(close)
    return {"udp_receive_empty": udp.receive, "slcan_receive_empty": partial(bus.recv, 0.0)}


def _radio_frames() -> dict[str, Callable[[], object]]:
    """A signed AEROCARRY_TRAJECTORY packed, and parsed with its signature checked, by the
    C frames (backend "c" where a compiler is) and by pymavlink. The receiver forgets the
    stream's timestamp before each parse: the same frame again is not a replay."""
    key = bytes(range(32))
    values = [1_700_000_000_000, 1, 3, *np.linspace(-1.0, 1.0, 24).tolist()]
    out: dict[str, Callable[[], object]] = {}
    for use_c in (True, False):
        tx, rx = mavproto.new_link(255, 190), mavproto.new_link(1, 191)
        Signing(key, link_id=0, initial_timestamp=10**12).attach(tx)
        Signing(key, link_id=1, initial_timestamp=10**12).attach(rx)
        sender, receiver = MavCodec(tx, use_c=use_c), MavCodec(rx, use_c=use_c)
        frame = sender.pack("AEROCARRY_TRAJECTORY", values)
        streams = rx.signing.stream_timestamps
        assert len(receiver.parse(frame)) == 1, "the benchmark's frame is refused"

        def parse(r: MavCodec = receiver, f: bytes = frame, st: dict[Any, int] = streams) -> object:
            st.clear()
            return r.parse(f)

        name = sender.backend
        out[f"radio_trajectory_pack_{name}"] = partial(sender.pack, "AEROCARRY_TRAJECTORY", values)
        out[f"radio_trajectory_parse_{name}"] = parse
    return out


def _micro(rounds: int, n: int) -> dict[str, object]:
    """Each hot path, call by call: median and 99th percentile (us)."""
    results: dict[str, object] = {}
    print(f"{'benchmark':26s} {'median (us)':>12} {'p99 (us)':>10} {'target (us)':>12}")
    for name, fn in benchmarks().items():
        samples = np.concatenate([_time(fn, n, warmup=200) for _ in range(rounds)])
        med, p99 = float(np.median(samples)), float(np.percentile(samples, 99))
        target = TARGETS_US.get(name)
        results[name] = {
            "median_us": round(med, 2),
            "p99_us": round(p99, 2),
            "n": int(samples.size),
            "target_us": target,
        }
        mark = "" if target is None else ("  ok" if med <= target else "  OVER")
        tgt = "" if target is None else f"{target:.0f}"
        print(f"{name:26s} {med:12.1f} {p99:10.1f} {tgt:>12}{mark}")
    return results


def _lockstep() -> dict[str, object]:
    """The 62 s paper-i-rod scenario's realtime factor, and where a tick's time goes."""
    from bench.hil_profile import TARGET_RTF, profile, realtime_factor

    print("lockstep paper-i-rod, 62 s of flight: ...", file=sys.stderr)
    rtf = realtime_factor()
    mark = "ok" if rtf["realtime_factor"] >= TARGET_RTF else "UNDER"
    print(
        f"{'hil_paper_i_rod_rtf':26s} {rtf['realtime_factor']:12.2f}x "
        f"(wall {rtf['wall_s']:.1f} s for {rtf['sim_s']:.1f} s)"
        f"  target >= {TARGET_RTF:g}x  {mark}"
    )
    prof = profile()
    print(f"where the time goes (us per 1 ms tick, two vehicles; total {prof['us_per_tick']:.0f}):")
    for part, us in prof["parts_us_per_tick"].items():
        print(f"  {part:40s} {us:8.1f}")
    print(f"  {'(loop, channels, mocap: not wrapped)':40s} {prof['unaccounted_us_per_tick']:8.1f}")
    return {**rtf, "target_rtf": TARGET_RTF, "profile": prof}


def _realtime() -> dict[str, object]:
    """The 60 s real-time run's daemon loops: period error, misses and step work."""
    from bench.realtime_loop import (
        TARGET_MISS_PCT,
        TARGET_P99_US,
        TARGET_WORK_P50_US,
        TARGET_WORK_P99_US,
        daemon_loops,
    )

    print("real-time paper-i-rod, 60 s, two daemons in processes: ...", file=sys.stderr)
    rt = daemon_loops()
    print(f"real-time daemon loops ({rt['outcome']}): period error in us")
    for i, loop in enumerate(rt["daemons"]):
        p99, miss = loop["period_error_p99_us"], loop["deadline_miss_pct"]
        w50, w99 = loop["work_p50_us"], loop["work_p99_us"]
        ok = (
            "ok"
            if p99 <= TARGET_P99_US
            and miss <= TARGET_MISS_PCT
            and w50 <= TARGET_WORK_P50_US
            and w99 <= TARGET_WORK_P99_US
            else "OVER"
        )
        print(
            f"  vehicle {i + 1}: p50 {loop['period_error_p50_us']:.0f}  p99 {p99:.0f}  "
            f"max {loop['period_error_max_us']:.0f}  misses {miss:.2f} %  "
            f"(work p50 {w50:.0f}, p99 {w99:.0f})  target p99 <= {TARGET_P99_US:.0f}, "
            f"misses <= {TARGET_MISS_PCT} %, work p50 <= {TARGET_WORK_P50_US:.0f} and "
            f"p99 <= {TARGET_WORK_P99_US:.0f}  {ok}"
        )
    return rt


def _instructions() -> dict[str, object]:
    """bench.instructions' count of a paper-i-rod tick (the noise-free before and after),
    or why it was not counted."""
    import tempfile

    from bench import instructions

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "instructions.json"
        if instructions.main(["--json", str(out)]) != 0:  # it says why (no valgrind, ...)
            return {"skipped": "bench.instructions did not count (its reason is above)"}
        return dict(json.loads(out.read_text()))


def _wake() -> dict[str, dict[str, float]]:
    """How late a 500 us sleep wakes, without and with the keep-awake spinners."""
    from bench.wake import report

    return report(2000)


def main() -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    ap.add_argument(
        "--rounds", type=int, default=5, help="rounds of --n calls (default: %(default)s)"
    )
    ap.add_argument("--n", type=int, default=2000, help="calls per round (default: %(default)s)")
    ap.add_argument(
        "--out", default=".bench/results.json", help="results file (default: %(default)s)"
    )
    ap.add_argument(
        "--no-hil", action="store_true", help="skip the 62 s lockstep scenario (about a minute)"
    )
    ap.add_argument(
        "--no-fmu",
        action="store_true",
        help="skip the FMU against MuJoCo plant comparison (about 150 s)",
    )
    ap.add_argument(
        "--no-lab",
        action="store_true",
        help="skip the lab against nominal comparison (about 100 s)",
    )
    ap.add_argument(
        "--no-campaign",
        action="store_true",
        help="skip the campaign throughput at 1 and 2 Dask workers (about 4 minutes)",
    )
    ap.add_argument(
        "--no-realtime",
        action="store_true",
        help="skip the 60 s real-time daemon-loop run (about 70 s)",
    )
    ap.add_argument(
        "--no-instructions",
        action="store_true",
        help="skip the lockstep tick's instruction count under valgrind (about 2 minutes; "
        "skipped with a note where valgrind is missing)",
    )
    args = ap.parse_args()
    results: dict[str, object] = {}
    print(
        f"python {platform.python_version()} ({os.path.realpath(sys.executable)}) on "
        f"{platform.machine()}, "
        f"{args.rounds} x {args.n} calls each",
        file=sys.stderr,
    )
    results.update(_micro(args.rounds, args.n))
    if not args.no_hil:
        results["hil_paper_i_rod"] = _lockstep()
    if not args.no_instructions:
        results["instructions"] = _instructions()
    if not args.no_fmu:
        from bench.fmu_plant import plant_step_us, realtime_factors

        print("plant tick (step and reads), two vehicles: ...", file=sys.stderr)
        ticks = plant_step_us()
        for name, t in ticks.items():
            print(f"{'plant_tick_' + name:26s} {t['median_us']:12.1f} {t['p99_us']:10.1f}")
        print("lockstep paper-i-rod-short, MuJoCo and FMU plants in turn, 5 rounds: ...",
              file=sys.stderr)  # fmt: skip
        rtf = realtime_factors()
        m, f = rtf["mujoco_rtf_median"], rtf["fmu_rtf_median"]
        mark = "ok" if f >= m else "UNDER"
        print(
            f"{'hil_rtf_fmu_vs_mujoco':26s} fmu {f:.2f}x, mujoco {m:.2f}x (medians of 5 "
            f"interleaved runs)  target fmu >= mujoco  {mark}"
        )
        results["fmu_plant"] = {"plant_tick": ticks, **rtf}
    if not args.no_lab:
        from bench.lab import TARGET_COST_PCT
        from bench.lab import realtime_factors as lab_factors

        print("lockstep paper-i-rod-short, nominal and lab in turn, 5 rounds: ...",
              file=sys.stderr)  # fmt: skip
        lab = lab_factors()
        cost = lab["lab_cost_pct"]
        print(
            f"{'hil_rtf_lab_vs_nominal':26s} lab {lab['lab_rtf_median']:.2f}x, nominal "
            f"{lab['nominal_rtf_median']:.2f}x (medians of 5 interleaved runs): the lab costs "
            f"{cost:.1f} %  target <= {TARGET_COST_PCT:g} %  "
            f"{'ok' if cost <= TARGET_COST_PCT else 'OVER'}"
        )
        results["lab"] = lab
    if not args.no_campaign:
        from bench.campaign import report

        results["campaign"] = report()
    if not args.no_realtime:
        from bench.cold_step import report as cold_report

        print("OnboardCore.step in the daemon's loop, alone, 2 x 10 s: ...", file=sys.stderr)
        results["cold_step"] = cold_report(10.0)
        results["wake"] = _wake()
        results["realtime_daemon_loops"] = _realtime()
    out = write_json(args.out, results)
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
