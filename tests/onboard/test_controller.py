"""Adaptive sliding-mode controller (20)-(26) with the estimator in the loop, on the
combined dynamics (5) of each vehicle with the true payload."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from onboard.core.controller import (
    ControllerState,
    Setpoint,
    SlidingModeController,
    fleet_gains,
)
from onboard.core.estimator import EstimatorState, NeighbourEstimate, estimator_step
from onboard.core.state_filter import AttitudeSample, JointSample, MocapPose
from onboard.core.step import DELTA_HAT, MASS_LOCAL, THRUST, TRIM_RATE, OnboardCore
from onboard.model.dynamics import GraspModel, VehicleDynamics, payload_forces, payload_terms
from onboard.model.frames import quat_wxyz_from_rotation, rotation_zyx
from onboard.model.params import Setup, resolve_setup
from tests.onboard.synthetic_plant import q_start


def _closed_loop(setup: Setup, duration_s: float, dt_s: float, adapt: bool):
    v = setup.vehicle
    gains = (
        v.estimator
        if adapt
        else type(v.estimator)(**{**v.estimator.__dict__, "learning_rate": 0.0})
    )
    dyn = VehicleDynamics(v)
    grasp = GraspModel.for_vehicle(setup, 0)
    ctrl = SlidingModeController(v.controller)
    q = q_start(setup, 0)
    q0 = q.copy()
    qd = np.zeros(8)
    est, cs = EstimatorState.initial(gains), ControllerState.initial()
    tau = np.zeros(8)
    m = setup.payload.mass_kg
    err, masses = [], []
    for k in range(int(duration_s / dt_s)):
        t = k * dt_s
        amp = np.array([0.2, 0.2, 0.1, 0, 0, 0.3, 0.2, 0.2])
        w = 2 * np.pi / 10
        sp = Setpoint(
            q0 + amp * np.sin(w * t), amp * w * np.cos(w * t), -amp * w * w * np.sin(w * t)
        )
        vt = dyn.terms(q, qd)
        pt = payload_terms(grasp, vt, qd)
        D = vt.M + m * pt.H1
        qdd = np.linalg.solve(D, tau - (vt.Q + m * pt.H2) @ qd - (vt.W + m * pt.H3))
        st = ctrl.sliding(q, qd, sp)
        X = np.stack((qd, qdd, st.qr_ddot, qd, st.qr_dot, st.s), axis=1)
        pf = payload_forces(grasp, vt, X, 2, 2)
        Y = pf.H1_acc[:, 0] + pf.H2_vel[:, 0] + pf.H3
        U = tau - vt.M @ qdd - vt.Q @ qd - vt.W
        est, xi = estimator_step(gains, est, Y, U, [], dt_s)
        mh = est.mass_kg
        model = (
            vt.M @ st.qr_ddot
            + vt.Q @ st.qr_dot
            + vt.W
            + mh * (pf.H1_acc[:, 1] + pf.H2_vel[:, 1] + pf.H3)
        )
        cs, tau = ctrl.torque(cs, st, model, mh * pf.delta_s[:, 0], xi, dt_s)
        qd = qd + dt_s * qdd
        q = q + dt_s * qd
        err.append(q - sp.q)
        masses.append(mh)
    return np.array(err), np.array(masses)


def _folded(setup: Setup) -> Setup:
    """The arms folded back (80, -105 deg), where these synthetic experiments were designed:
    the paper's weak arm gains (K_s = 0.5, Lambda = 1) track the +-0.2 rad sine to 2 cm
    there. The bench scenario's posture (50, -75 deg) is only its starting point."""
    folded = tuple(dataclasses.replace(g, initial_arm_deg=(80.0, -105.0)) for g in setup.grasps)
    return dataclasses.replace(setup, grasps=folded)


@pytest.fixture(scope="module")
def loops(i_rod: Setup):
    return {adapt: _closed_loop(_folded(i_rod), 80.0, 0.002, adapt) for adapt in (True, False)}


def test_tracks_a_moving_setpoint_with_an_unknown_payload(loops) -> None:
    err, _ = loops[True]
    late = err[-10000:]  # the last 20 s
    assert np.sqrt((late[:, :3] ** 2).mean(axis=0)).max() < 0.01
    assert np.sqrt((late[:, 6:] ** 2).mean(axis=0)).max() < 0.02
    assert np.abs(err).max() < 0.5


def test_estimate_converges_in_closed_loop(loops, i_rod: Setup) -> None:
    _, masses = loops[True]
    assert masses[-1] == pytest.approx(i_rod.payload.mass_kg, rel=0.05)


def test_adaptation_improves_tracking(loops) -> None:
    with_m, _ = loops[True]
    without, masses = loops[False]
    assert masses[-1] == 0.0
    late = slice(-10000, None)
    assert np.abs(with_m[late, 2]).mean() < np.abs(without[late, 2]).mean()


def _measurements(t_ns: int, q: np.ndarray, qd: np.ndarray):
    R = rotation_zyx(*q[3:6])
    quat = quat_wxyz_from_rotation(R)
    return [
        MocapPose(t_ns, q[:3].copy(), quat),
        AttitudeSample(t_ns, quat),
        JointSample(t_ns, q[6:].copy(), qd[6:].copy()),
    ]


def test_onboard_core_is_deterministic_and_holds_hover(i_rod: Setup) -> None:
    i_rod = _folded(i_rod)

    def run() -> list[tuple[float, float, float, float]]:
        q = q_start(i_rod, 0)
        core = OnboardCore(i_rod, 0, q)
        sp = Setpoint.hold(q)
        out = []
        for k in range(1, 501):
            o = core.step(k * 1_000_000, _measurements(k * 1_000_000, q, np.zeros(8)), sp)
            out.append(
                (o.attitude.roll_rad, o.attitude.pitch_rad, o.attitude.thrust_n, o.mass_estimate_kg)
            )
        return out

    a, b = run(), run()
    assert a == b
    thrust = a[-1][2]
    weight = i_rod.vehicle.total_mass_kg * 9.81
    assert weight < thrust < weight + 0.5 * i_rod.payload.mass_kg * 9.81 * 1.5
    with pytest.raises(ValueError, match="time must increase"):
        core = OnboardCore(i_rod, 0, q_start(i_rod, 0))
        core.step(5, [], Setpoint.hold(q_start(i_rod, 0)))
        core.step(5, [], Setpoint.hold(q_start(i_rod, 0)))


def test_the_consensus_free_estimate_is_the_vehicles_own_view(i_rod: Setup) -> None:
    """Without neighbours local_mass_kg is m-hat, bit for bit; a neighbour far off pulls
    m-hat and leaves the consensus-free estimate near the lone vehicle's."""
    i_rod = _folded(i_rod)

    def run(neighbour_kg: float | None) -> list[tuple[float, float]]:
        q = q_start(i_rod, 0)
        core, sp = OnboardCore(i_rod, 0, q), Setpoint.hold(q)
        n = [] if neighbour_kg is None else [NeighbourEstimate(neighbour_kg, 40_000_000)]
        out = []
        for k in range(1, 1001):
            o = core.step(k * 1_000_000, _measurements(k * 1_000_000, q, np.zeros(8)), sp, n)
            out.append((o.mass_estimate_kg, o.local_mass_kg))
        return out

    alone, pulled = run(None), run(i_rod.payload.mass_kg * 3.0)
    assert all(shared == own for shared, own in alone)
    shared, own = pulled[-1]
    lone = alone[-1][0]
    assert shared - lone > 0.05 * i_rod.payload.mass_kg  # the consensus moved m-hat
    assert abs(own - lone) < 0.2 * abs(shared - lone)  # and not the vehicle's own view


def test_arm_goal_trim_takes_out_servo_droop(i_rod: Setup) -> None:
    """A joint that sits below its setpoint gets its goal raised: a leaky integral of the
    error, rate * leak times the error in steady state, never beyond the cap."""
    c = i_rod.vehicle.controller
    assert c.arm_trim_rate > 0.0
    q = q_start(i_rod, 0)

    def trim_after(droop_rad: float, steps: int, dt: float) -> np.ndarray:
        core = OnboardCore(i_rod, 0, q)
        sp = Setpoint.hold(q)
        low = q.copy()
        low[6] -= droop_rad  # the shoulder hangs low
        out = None
        for k in range(steps):
            out = core.control(k, dt, low, np.zeros(8), np.zeros(8), sp)
        assert out is not None
        return out.arm_goal_rad - q[6:8]

    early = trim_after(0.01, 100, 0.001)  # 0.1 s: still nearly the pure integral
    assert early[0] == pytest.approx(c.arm_trim_rate * 0.01 * 0.1, rel=0.05)
    assert early[1] == pytest.approx(0.0, abs=1e-12)
    steady = trim_after(0.01, 4000, 0.005)  # 20 s = 10 leak time constants
    assert steady[0] == pytest.approx(c.arm_trim_rate * c.arm_trim_leak_s * 0.01, rel=1e-3)
    capped = trim_after(0.5, 4000, 0.005)
    assert capped[0] == pytest.approx(np.radians(c.arm_trim_max_deg))


def test_with_realised_forces_the_servo_torques_do_not_reach_the_estimate(i_rod: Setup) -> None:
    """The arm's rows are out of (15)-(18) behind servos: servo torques off by 0.5 N m
    (an internal grasp moment) leave m-hat bit for bit, where a realised thrust off by
    a few percent moves it (the translation rows are read)."""

    def run(torque_nm: tuple[float, float] | None, thrust_scale: float = 1.0) -> float:
        q = q_start(i_rod, 0)
        core, sp = OnboardCore(i_rod, 0, q, realised_forces=True), Setpoint.hold(q)
        torque = None if torque_nm is None else np.array(torque_nm)
        for k in range(1, 501):
            core.scalars[THRUST] *= thrust_scale ** (1.0 / 500.0)
            t = k * 1_000_000
            ms = _measurements(t, q, np.zeros(8))
            ms[2] = JointSample(t, q[6:].copy(), np.zeros(2), torque)
            o = core.step(t, ms, sp)
        return o.mass_estimate_kg

    base = run(None)
    assert run((0.5, -0.5)) == base
    assert run(None, thrust_scale=1.05) != base  # the translation rows are read


def test_a_fleet_with_internal_modes_flies_without_height_integral_or_arm_trim() -> None:
    two, eight = resolve_setup("paper-i-rod"), resolve_setup("ring-8")
    given = two.vehicle.controller
    assert given.k_delta[2] > 0.0 and given.arm_trim_rate > 0.0  # what there is to take off
    assert fleet_gains(given, 0) == given
    assert given.xi_gain[2] > 0.0
    g = fleet_gains(given, 5)
    assert g.k_delta[2] == 0.0 and g.xi_gain[2] == 0.0 and g.arm_trim_rate == 0.0
    for taken, was in ((g.k_delta, given.k_delta), (g.xi_gain, given.xi_gain)):
        assert [k for i, k in enumerate(taken) if i != 2] == [
            k for i, k in enumerate(was) if i != 2
        ]
    q0 = q_start(two, 0)
    assert OnboardCore(two, 0, q0).controller.k_delta[2] == given.k_delta[2]
    core = OnboardCore(eight, 0, q_start(eight, 0))
    assert core.controller.k_delta[2] == 0.0 and core.consts[TRIM_RATE] == 0.0
    assert core.controller.xi_gain[2] == 0.0


def test_told_not_to_adapt_the_core_holds_its_estimate_and_delta_hat(i_rod: Setup) -> None:
    """adapt=False (the node: its flight controller flies its own setpoints): the thrust that U
    takes as realised is not the one flown, so m-hat, the consensus-free estimate, the
    consensus integral and Delta_hat hold bit for bit through 500 steps of a vehicle off
    its setpoint with a neighbour far off; adapting again, each moves."""
    q = q_start(i_rod, 0)
    core = OnboardCore(i_rod, 0, q, realised_forces=True)
    sp = Setpoint.hold(q)
    off = q.copy()
    off[:3] += (0.05, -0.03, -0.04)  # the vehicle sits off its setpoint: s != 0
    far = [NeighbourEstimate(3.0 * i_rod.payload.mass_kg, 40_000_000)]

    def held() -> tuple[float, float, float, list[float]]:
        return (
            core.mass_estimate_kg,
            float(core.scalars[MASS_LOCAL]),
            core.consensus_integral_kg,
            core.vectors[DELTA_HAT].tolist(),
        )

    t = 0
    for adapt, steps in ((True, 200), (False, 500), (True, 200)):
        before = held()
        for _ in range(steps):
            t += 1_000_000
            out = core.step(t, _measurements(t, off, np.zeros(8)), sp, far, adapt=adapt)
            assert np.isfinite(out.attitude.thrust_n)
        after = held()
        if adapt:
            assert all(a != b for a, b in zip(after[:3], before[:3], strict=True)), (before, after)
            assert after[3] != before[3]
        else:
            assert after == before
