"""groundstation: flight-ops command line."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.envelope import Envelope
from onboard.cli import run_command
from onboard.errors import ConfigError
from onboard.model.dynamics import VehicleDynamics
from onboard.model.params import VehicleParams, builtin_setups, load_vehicle, resolve_setup

PAPER_ARM_TORQUE_NM = 0.21


def envelope_rows(vehicle: VehicleParams, step_m: float) -> list[dict[str, float]]:
    """Fig. 4 as rows: at each offset x, the allowable payload, and the virtual payload of
    the arm held straight so that its tip is at x."""
    env = Envelope.of(vehicle)
    dyn = VehicleDynamics(vehicle)
    reach = vehicle.arm.reach_m
    rows = []
    n = math.floor(reach / step_m + 1e-9)
    for k in range(n + 1):
        x = min(k * step_m, reach)
        eta = np.array([math.acos(min(1.0, x / reach)), 0.0])
        tau = abs(dyn.arm_pitch_torque_nm(eta))
        virtual = env.virtual_payload_kg(tau, x)
        allowable = env.allowable_payload_kg(x)
        rows.append(
            {
                "x_m": round(x, 6),
                "max_kg": env.max_payload_kg(x),
                "allowable_kg": allowable,
                "arm_torque_nm": tau,
                "virtual_kg": virtual,
                "net_kg": allowable - virtual,
            }
        )
    return rows


def _vehicle_from(args: argparse.Namespace) -> VehicleParams:
    if args.vehicle:
        return load_vehicle(args.vehicle)
    return resolve_setup(args.setup).vehicle


def cmd_envelope(args: argparse.Namespace) -> int:
    vehicle = _vehicle_from(args)
    if not 0.001 <= args.step <= vehicle.arm.reach_m:
        raise ConfigError(
            f"--step: must be in [0.001, {vehicle.arm.reach_m:g}] m, got {args.step:g}"
        )
    env = Envelope.of(vehicle)
    rows = envelope_rows(vehicle, args.step)
    reach = vehicle.arm.reach_m
    check = {
        "arm_torque_nm": args.arm_torque,
        "x_m": reach,
        "virtual_kg": env.virtual_payload_kg(args.arm_torque, reach),
    }
    if args.json:
        print(
            json.dumps(
                {
                    "vehicle": vehicle.name,
                    "margin": env.margin,
                    "rows": rows,
                    "virtual_payload_check": check,
                },
                indent=2,
            )
        )
    else:
        print(f"Allowable payload of '{vehicle.name}' (eqs. 34-35, {env.margin:.0%} margin)")
        print(
            f"{'x (m)':>7} {'m_max (kg)':>11} {'allowable (kg)':>15} {'arm torque (N m)':>17}"
            f" {'arm virtual (kg)':>17} {'net (kg)':>9}"
        )
        for r in rows:
            print(
                f"{r['x_m']:7.3f} {r['max_kg']:11.3f} {r['allowable_kg']:15.3f}"
                f" {r['arm_torque_nm']:17.3f} {r['virtual_kg']:17.3f} {r['net_kg']:9.3f}"
            )
        print(
            f"arm torque {check['arm_torque_nm']:.3f} N m at x = {reach:.3f} m is a virtual "
            f"payload of {check['virtual_kg']:.4f} kg (eq. 35)"
        )
    if args.plot:
        from groundstation.plots import plot_envelope

        plot_envelope(rows, Path(args.plot), f"Allowable payload, {vehicle.name} (Fig. 4)")
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0


def cmd_dryrun(args: argparse.Namespace) -> int:
    from groundstation.dryrun import dry_run
    from groundstation.trajectory import PaperTrajectory

    setup = resolve_setup(args.setup)
    mass = setup.payload.mass_kg if args.mass_kg is None else args.mass_kg
    if not 0.0 <= mass <= 100.0:
        raise ConfigError(f"--mass-kg: must be in [0, 100] kg, got {mass:g}")
    for name, value in (("--hover-s", args.hover_s), ("--transport-s", args.transport_s)):
        if not 0.0 <= value <= 3600.0:
            raise ConfigError(f"{name}: must be in [0, 3600] s, got {value:g}")
    traj = PaperTrajectory.for_setup(setup, args.hover_s, args.transport_s)
    traces, summary = dry_run(setup, mass, traj)
    result = {
        "setup": setup.name,
        "mass_estimate_kg": mass,
        "duration_s": traj.duration_s,
        "vehicles": [
            {
                "x_violation_m": summary.x_violation_m[i],
                "z_violation_m": summary.z_violation_m[i],
                "constraint_active_s": summary.active_s[i],
                "ee_error_max_m": summary.ee_error_max_m[i],
                "x_bar_final_m": summary.x_bar_final_m[i],
            }
            for i in range(setup.n_vehicles)
        ],
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(
            f"Planner dry run: {setup.name}, mass estimate {mass:.3f} kg, "
            f"{traj.hover_s:g} s hover + {traj.transport_s:g} s of eq. (45)"
        )
        print(
            f"{'vehicle':>7} {'x over limit (m)':>17} {'z over limit (m)':>17}"
            f" {'constraint active (s)':>22} {'max EE error (m)':>17} {'final x-bar (m)':>16}"
        )
        for i, v in enumerate(result["vehicles"]):  # type: ignore[arg-type]
            print(
                f"{i:7d} {v['x_violation_m']:17.4f} {v['z_violation_m']:17.4f}"
                f" {v['constraint_active_s']:22.2f} {v['ee_error_max_m']:17.4f}"
                f" {v['x_bar_final_m']:16.3f}"
            )
    if args.plot:
        from groundstation.plots import plot_dry_run

        plot_dry_run(traces, traj.hover_s, Path(args.plot), f"Planner dry run: {setup.name}")
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from groundstation.bagplot import plot_bag

    bag = Path(args.bag)
    if (bag / "log" / "metadata.yaml").exists():  # a `hil run` output directory
        bag = bag / "log"
    compare = None
    if args.compare:
        compare = Path(args.compare)
        if (compare / "log" / "metadata.yaml").exists():
            compare = compare / "log"
    out = Path(args.out) if args.out else bag.parent / "plots"
    for path in plot_bag(bag, out, compare):
        print(f"wrote {path}")
    return 0


def cmd_setups(args: argparse.Namespace) -> int:  # noqa: ARG001 - argparse handler
    for name in builtin_setups():
        s = resolve_setup(name)
        print(f"{name:14s} {s.description}")
    return 0


def cmd_fly(args: argparse.Namespace) -> int:
    import time

    from groundstation.fly import Flight, install_abort_handlers, pid_file
    from groundstation.mission import load_mission
    from onboard.links.uri import LinkError
    from onboard.runtime import MonotonicClock

    mission = load_mission(args.mission)
    if args.check:
        print(
            f"mission        {mission.setup.name}: {mission.trajectory.hover_s:g} s hover, "
            f"{mission.trajectory.transport_s:g} s of eq. (45)"
        )
        for v in mission.vehicles:
            print(f"vehicle {v.system_id:<6d} radio {v.radio}")
        print(f"mocap          {mission.mocap_uri} (forwarded: {mission.forward_mocap})")
        print(f"signing        {mission.key_path or 'off (no key: the radio is unsigned)'}")
        print("ok")
        return 0
    calibrate_s = getattr(args, "hover", None)
    try:
        flight = Flight(mission, MonotonicClock(), time.time_ns(), calibrate_s)
    except LinkError as exc:
        print(f"groundstation: error: {exc} (nothing armed)", file=sys.stderr)
        return 3
    install_abort_handlers(flight)
    pid = pid_file()
    pid.write_text(f"{os.getpid()}\n")
    try:
        result = flight.run(None if args.quiet else sys.stdout, args.status_every)
    finally:
        flight.close()
        pid.unlink(missing_ok=True)
    st = result.status
    for key in ("failure", "refusal", "abort_reason"):
        if st[key]:
            print(f"groundstation: {key.replace('_', ' ')}: {st[key]}", file=sys.stderr)
    if st["failure"] and not st["armed_any"]:
        print("groundstation: nothing was armed", file=sys.stderr)
    if calibrate_s is not None:
        print(calibration_table(st["calibration"]))
        return result.exit_code
    print(
        f"groundstation: {st['stage']}; consensus m-hat {st['consensus_mass_kg']:.4f} kg; "
        f"loop period error p99 {st['loop']['period_error_p99_us']:.0f} us"
    )
    return result.exit_code


def calibration_table(rows: list[dict[str, Any]]) -> str:
    """The calibration hover's results, one line a vehicle."""
    lines = ["vehicle  thrust scale        servo current offset (mA)  samples  saved"]
    for r in rows:
        if "thrust_scale" not in r:
            lines.append(f"{r['system_id']:<8d} no AEROCARRY_CALIBRATION received")
            continue
        off = ", ".join(f"{1000 * a:+.1f}" for a in r["servo_current_offset_a"])
        lines.append(
            f"{r['system_id']:<8d} {r['thrust_scale']:.4f} +- {r['thrust_scale_sd']:.4f}  "
            f"{off:<26s} {r['samples']:<8d} {'yes' if r['ready'] else 'NO (too short)'}"
        )
    lines.append(
        "each daemon writes its own to its [calibration] file when it stops; the next "
        "`groundstation fly` checks that every vehicle flies with one"
    )
    return "\n".join(lines)


def cmd_calibrate(args: argparse.Namespace) -> int:
    if not (6.0 <= args.hover <= 600.0 and math.isfinite(args.hover)):
        raise ConfigError(f"--hover: must be in [6, 600] s, got {args.hover:g}")
    return cmd_fly(args)


def cmd_abort(args: argparse.Namespace) -> int:  # noqa: ARG001 - argparse handler
    import signal

    return _signal_fly(signal.SIGUSR1, "abort sent to fly (pid {pid}): hold, then land")


def cmd_resume(args: argparse.Namespace) -> int:  # noqa: ARG001 - argparse handler
    import signal

    return _signal_fly(signal.SIGUSR2, "resume sent to fly (pid {pid}): its answer is in its log")


def _signal_fly(sig: int, done: str) -> int:
    from groundstation.fly import pid_file

    path = pid_file()
    try:
        pid = int(path.read_text())
    except (FileNotFoundError, ValueError):
        print(f"groundstation: error: no running `groundstation fly` ({path})", file=sys.stderr)
        return 1
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        print(f"groundstation: error: fly (pid {pid}) is gone", file=sys.stderr)
        path.unlink(missing_ok=True)
        return 1
    print("groundstation: " + done.format(pid=pid))
    return 0


def cmd_status(args: argparse.Namespace) -> int:
    import asyncio

    from groundstation.fc_status import read_fc_status

    try:
        rows = asyncio.run(read_fc_status(args.fc, args.timeout))
    except TimeoutError as exc:
        print(f"groundstation: error: {exc}", file=sys.stderr)
        return 1
    for k, v in rows.items():
        print(f"{k:14s} {v}")
    return 0


def cmd_keys(args: argparse.Namespace) -> int:
    from onboard.protocol import signing

    path = Path(args.file)
    if args.action == "generate":
        key = signing.generate_key()
        signing.write_key(path, key, overwrite=args.force)
        print(f"wrote {path} (mode 0600), fingerprint {signing.fingerprint(key)}")
        return 0
    key = signing.read_key(path)
    if args.action == "show":
        print(f"{path}: fingerprint {signing.fingerprint(key)}")
        return 0
    # provision: a standard SETUP_SIGNING frame over a link (a vehicle's USB port, say)
    from onboard.links.uri import LinkError, open_link
    from onboard.protocol import mavlink as mavproto

    if not args.uri:
        raise ConfigError("keys provision: --uri is required (the vehicle's link)")
    try:
        link = open_link(args.uri, "--uri")
    except LinkError as exc:
        print(f"groundstation: error: {exc}", file=sys.stderr)
        return 3
    d = mavproto.dialect()
    mav = mavproto.new_link(255, 190)
    import time

    ts = signing.timestamp_from_unix_ns(time.time_ns())
    frame = d.MAVLink_setup_signing_message(args.system_id, 0, list(key), ts)
    for _ in range(3):
        link.send(mavproto.pack(mav, frame))
    link.close()
    print(
        f"sent SETUP_SIGNING (key {signing.fingerprint(key)}) to system {args.system_id} "
        f"over {args.uri}"
    )
    return 0


def _calibrate_parser(sub: Any) -> None:
    c = sub.add_parser(
        "calibrate",
        help="fly every vehicle's unloaded calibration hover (thrust scale, servo offsets)",
        description="With MISSION.toml's vehicles and links, but no payload in the grippers: "
        "the pre-flight checks, then each vehicle is told to calibrate "
        "(MAV_CMD_AEROCARRY_CALIBRATE_HOVER), arms, hovers unloaded for --hover s and lands. "
        "Each estimates its thrust scale (thrust realised / its model's, as PX4's hover-thrust "
        "estimator does) and its servos' current offsets, reports them "
        "(AEROCARRY_CALIBRATION) and its daemon writes them to its [calibration] file. "
        "Exit 0: landed and every vehicle calibrated; 1 otherwise.",
    )
    c.add_argument("mission", metavar="MISSION.toml", help="the mission file")
    c.add_argument(
        "--hover", type=float, default=12.0, metavar="S",
        help="the hover's length, s: 4 s to settle, then samples (default: %(default)s)",
    )  # fmt: skip
    c.add_argument("--quiet", action="store_true", help="no live table, only the results")
    c.add_argument("--status-every", type=float, default=1.0, metavar="S", help=argparse.SUPPRESS)
    c.set_defaults(func=cmd_calibrate, check=False)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="groundstation",
        description="aerocarry flight operations: envelope supervision and kinematic "
        "coordination for cooperative aerial manipulators (Lee & Kim 2017).",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    e = sub.add_parser(
        "envelope",
        help="allowable payload against end-effector offset (Fig. 4)",
        description="Print the allowable payload of one aerial manipulator against its end "
        "effector's x offset from the body (eq. 34 with the margin; the paper's Fig. 4), "
        "and the virtual payload of the arm's own torque (eq. 35).",
    )
    src = e.add_mutually_exclusive_group()
    src.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: the setup's)")
    src.add_argument(
        "--setup", default="paper-i-rod", help="setup name or TOML (default: %(default)s)"
    )
    e.add_argument(
        "--step", type=float, default=0.03, metavar="M", help="x step in m (default: %(default)s)"
    )
    e.add_argument(
        "--arm-torque",
        type=float,
        default=PAPER_ARM_TORQUE_NM,
        metavar="NM",
        help="arm torque for the virtual-payload line, N m (default: %(default)s, the paper's)",
    )
    e.add_argument("--json", action="store_true", help="print JSON instead of a table")
    e.add_argument("--plot", metavar="FILE", help="also write a PNG plot")
    e.set_defaults(func=cmd_envelope)

    d = sub.add_parser(
        "dryrun",
        help="run the planners along the paper's trajectory, no vehicles",
        description="Run each vehicle's task-priority planner (eqs. 36-44) along the paper's "
        "object trajectory (a hover, then eq. 45), assuming perfect tracking and a mass estimate "
        "that rises to --mass-kg during the hover. Reports how the envelope supervision acted.",
    )
    d.add_argument(
        "setup", nargs="?", default="paper-i-rod", help="setup name or TOML (default: %(default)s)"
    )
    d.add_argument(
        "--mass-kg", type=float, default=None, help="mass estimate (default: the payload's)"
    )
    d.add_argument(
        "--hover-s", type=float, default=22.0, help="hover time, s (default: %(default)s)"
    )
    d.add_argument(
        "--transport-s", type=float, default=40.0, help="eq. (45) time, s (default: %(default)s)"
    )
    d.add_argument("--json", action="store_true", help="print JSON instead of a table")
    d.add_argument("--plot", metavar="FILE", help="also write a PNG plot")
    d.set_defaults(func=cmd_dryrun)

    s = sub.add_parser(
        "setups", help="list the built-in setups", description="List the built-in setups."
    )
    s.set_defaults(func=cmd_setups)

    pl = sub.add_parser(
        "plot",
        help="plot a run's log as the paper's Figs. 8 and 9",
        description="Read a rosbag2 log written by `hil run` (DIR/log, or DIR itself) and write "
        "fig8_object.png (object pose against desired), fig8_mass.png (mass estimates; "
        "--compare adds another run's, e.g. one with --no-consensus, dashed) and "
        "fig9_joints.png (joint angles, x_e and z_e against their unilateral constraints).",
    )
    pl.add_argument("bag", metavar="BAG", help="the log directory (or the run's output directory)")
    pl.add_argument(
        "--out", metavar="DIR", default=None, help="where to write the PNGs; default BAG/../plots"
    )
    pl.add_argument(
        "--compare",
        metavar="BAG",
        default=None,
        help="a second run's log whose mass estimates are drawn dashed",
    )
    pl.set_defaults(func=cmd_plot)

    f = sub.add_parser(
        "fly",
        help="fly a mission: checks, arm, hover, transport, land",
        description="Connect to every vehicle of MISSION.toml over its radio, run the pre-flight "
        "checks (links, mocap, flight controller ready to arm, arm bridge online, estimates "
        "sane) and refuse with the reasons when one fails; arm; hover estimating the payload; "
        "check the consensus mass against what the fleet can carry; fly the object trajectory; "
        "descend and land. Ctrl-C or `groundstation abort`: a coordinated hold, then a landing "
        "(twice: stop at once). Exit 0: landed as planned; 1: refused, failed or aborted; 2: bad "
        "mission file; 3: a link does not open.",
    )
    f.add_argument("mission", metavar="MISSION.toml", help="the mission file")
    f.add_argument("--quiet", action="store_true", help="no live table, only the outcome")
    f.add_argument(
        "--check", action="store_true", help="validate the mission file and stop (no links)"
    )
    f.add_argument(
        "--status-every",
        type=float,
        default=1.0,
        metavar="S",
        help="live table period, s (default: %(default)s)",
    )
    f.set_defaults(func=cmd_fly)

    _calibrate_parser(sub)

    ab = sub.add_parser(
        "abort",
        help="abort the running `fly`: hold, then land",
        description="Tell the running `groundstation fly` to hold every vehicle where it is, "
        "then land (as Ctrl-C in its terminal does).",
    )
    ab.set_defaults(func=cmd_abort)
    rs = sub.add_parser(
        "resume",
        help="resume the running `fly` from a hold",
        description="Tell the running `groundstation fly`, holding (an abort or a failsafe), to "
        "go on with the mission from where it paused, before its hold delay lands the fleet. "
        "Refused while a failsafe of hold or worse is still active, and after a landing began.",
    )
    rs.set_defaults(func=cmd_resume)

    st = sub.add_parser(
        "status",
        help="a flight controller's state, through MAVSDK",
        description="Connect to a flight controller (or the bench's emulator, UDP 14540 + i) "
        "with MAVSDK and print its armed state, flight mode, landed state, health, position "
        "and attitude.",
    )
    st.add_argument(
        "--fc",
        default="udpin://127.0.0.1:14540",
        metavar="URI",
        help="MAVSDK connection URL (default: %(default)s)",
    )
    st.add_argument("--timeout", type=float, default=10.0, metavar="S", help="discovery timeout")
    st.set_defaults(func=cmd_status)

    k = sub.add_parser(
        "keys",
        help="MAVLink 2 signing keys: generate, show, provision",
        description="generate: a new 32-byte fleet key in FILE (mode 0600); show: its "
        "fingerprint (never the key); provision: send it to a vehicle or flight controller as "
        "MAVLink SETUP_SIGNING over --uri (a USB link: never over the air).",
    )
    k.add_argument("action", choices=("generate", "show", "provision"))
    k.add_argument("file", metavar="FILE", help="the key file")
    k.add_argument("--force", action="store_true", help="generate: overwrite an existing key")
    k.add_argument("--uri", metavar="URI", help="provision: the vehicle's link")
    k.add_argument("--system-id", type=int, default=1, help="provision: target system id")
    k.set_defaults(func=cmd_keys)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
