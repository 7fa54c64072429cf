"""State filter: q, q-dot, q-ddot from noisy mocap, IMU, attitude and joint readings."""

from __future__ import annotations

import math

import numpy as np

from onboard.core.state_filter import (
    BIAS,
    N_STATES,
    AttitudeSample,
    FilterNoise,
    ImuSample,
    JointSample,
    MocapGate,
    MocapPose,
    StateFilter,
    ca_matrices,
    update_biased_block,
)
from onboard.model.frames import euler_rate_matrix, quat_wxyz_from_rotation, rotation_zyx

OPEN_GATE = MocapGate(min_m=1e9, min_rad=1e9)

AMP = np.array([0.3, 0.2, 0.1, 0.1, 0.1, 0.5, 0.3, 0.3])
W = np.array([1.0, 1.3, 0.7, 2.0, 1.7, 0.5, 1.1, 0.9])
Q0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 3.0, 1.2, -1.5])  # yaw near pi: it will wrap


def truth(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return Q0 + AMP * np.sin(W * t), AMP * W * np.cos(W * t), -AMP * W * W * np.sin(W * t)


def _run(
    duration_s: float = 6.0,
    seed: int = 0,
    accel_bias_W: np.ndarray | None = None,
    noise: FilterNoise | None = None,
):
    rng = np.random.default_rng(seed)
    f = StateFilter(truth(0.0)[0], noise)
    bias_W = np.zeros(3) if accel_bias_W is None else accel_bias_W
    errs = []
    for k in range(1, int(duration_s * 1000) + 1):
        t_ns = k * 1_000_000
        t = t_ns * 1e-9
        f.predict(1_000_000)
        q, qd, qdd = truth(t)
        R = rotation_zyx(*q[3:6])
        if k % 10 == 0:  # mocap 100 Hz
            noisy = R @ rotation_zyx(*rng.normal(0, math.radians(0.2), 3))
            f.update(
                MocapPose(t_ns, q[:3] + rng.normal(0, 1e-3, 3), quat_wxyz_from_rotation(noisy))
            )
            f.update(
                JointSample(t_ns, q[6:] + rng.normal(0, 1e-3, 2), qd[6:] + rng.normal(0, 0.01, 2))
            )
        if k % 4 == 0:  # flight controller 250 Hz
            f.update(AttitudeSample(t_ns, quat_wxyz_from_rotation(R)))
            f_B = R.T @ (qdd[:3] + bias_W + np.array([0, 0, 9.81])) + rng.normal(0, 0.05, 3)
            gyro = euler_rate_matrix(q[3:6]) @ qd[3:6] + rng.normal(0, 5e-3, 3)
            f.update(ImuSample(t_ns, f_B, gyro))
        if k > 1000:
            eq, eqd, eqdd = f.state()
            errs.append((eq - q, eqd - qd, eqdd - qdd))
    _run.last = f  # type: ignore[attr-defined]
    return np.array(errs)


def test_filter_tracks_a_moving_vehicle() -> None:
    errs = _run()
    rms = np.sqrt((errs**2).mean(axis=0))  # (3, 8)
    assert rms[0, :3].max() < 2e-3  # position, m
    assert rms[0, 3:6].max() < math.radians(0.5)  # attitude
    assert rms[0, 6:].max() < 3e-3  # joints
    assert rms[1, :3].max() < 0.03  # velocity, m/s
    assert rms[1, 3:6].max() < 0.03  # Euler rates, rad/s
    assert rms[2, :3].max() < 0.2  # acceleration from the IMU, m/s^2


def test_yaw_stays_continuous_across_pi() -> None:
    errs = _run(duration_s=4.0)
    assert np.abs(errs[:, 0, 5]).max() < 0.05


def _filterpy_reference(q0: np.ndarray, f: StateFilter):
    """The same filter as one 32-state filterpy KalmanFilter, state [q, q-dot, q-ddot, b]."""
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(dim_x=32, dim_z=3)
    kf.x[:8, 0] = q0
    kf.P[24:, 24:] = np.diag(f.P[:, BIAS, BIAS])
    dt = 1e-3
    F1, _ = ca_matrices(dt, 1.0)
    F = np.eye(32)
    F[:24, :24] = np.kron(F1, np.eye(8))
    Q = np.zeros((32, 32))
    for j, jerk in enumerate(f.jerk):
        Qj = ca_matrices(dt, float(jerk))[1]
        for a in range(3):
            for b in range(3):
                Q[8 * a + j, 8 * b + j] = Qj[a, b]
        Q[24 + j, 24 + j] = f.walk[j] * dt
    return kf, F, Q


def _rows(n: int, columns: list[range]) -> np.ndarray:
    """H (n, 32) with a 1 in each row's column of every range given."""
    H = np.zeros((n, 32))
    for cols in columns:
        H[range(n), cols] = 1.0
    return H


def _compare_with_filterpy(noise: FilterNoise) -> None:
    rng = np.random.default_rng(3)
    q0 = rng.normal(0, 0.3, 8)
    f = StateFilter(q0, noise, gate=OPEN_GATE)  # random poses: the Kalman update alone
    kf, F, Q = _filterpy_reference(q0, f)
    n = f.noise
    for k in range(300):
        f.predict(1_000_000)
        kf.predict(F=F, Q=Q)
        # positions of coordinates 0..2 and the joints' rates, then accelerations 0..2
        z_p = rng.normal(0, 0.1, 3)
        f.update(MocapPose(k, z_p, np.array([1.0, 0.0, 0.0, 0.0])))
        kf.update(z_p[:, None], R=np.eye(3) * n.mocap_pos_m**2, H=_rows(3, [range(3)]))
        kf.update(np.zeros((3, 1)), R=np.eye(3) * n.mocap_att_rad**2, H=_rows(3, [range(3, 6)]))
        if k % 2 == 0:  # an accelerometer that reads p-ddot + b
            z_a = rng.normal(0, 0.5, 3)
            update_biased_block(f.X, f.P, 0, 2, z_a, n.accel_m_s2**2)
            H = _rows(3, [range(16, 19), range(24, 27)])
            kf.update(z_a[:, None], R=np.eye(3) * n.accel_m_s2**2, H=H)
        if k % 3 == 0:
            eta, eta_dot = rng.normal(0, 0.2, 2), rng.normal(0, 0.5, 2)
            f.update(JointSample(k, eta, eta_dot))
            kf.update(eta[:, None], R=np.eye(2) * n.joint_rad**2, H=_rows(2, [range(6, 8)]))
            H = _rows(2, [range(14, 16)])
            kf.update(eta_dot[:, None], R=np.eye(2) * n.joint_rate_rad_s**2, H=H)
    x = kf.x[:, 0]
    np.testing.assert_allclose(f.X.T.reshape(-1), x, rtol=1e-7, atol=1e-9)
    P = np.zeros((32, 32))
    for j in range(8):
        for a in range(N_STATES):
            for b in range(N_STATES):
                P[8 * a + j, 8 * b + j] = f.P[j, a, b]
    np.testing.assert_allclose(P, kf.P, rtol=1e-6, atol=1e-12)


def test_compiled_filter_equals_filterpy_on_the_same_data() -> None:
    """With the accelerometer's bias state (the default) and without it."""
    _compare_with_filterpy(FilterNoise())
    _compare_with_filterpy(FilterNoise(accel_bias_m_s2=0.0, accel_bias_walk=0.0))


def test_without_prior_and_walk_a_bias_stays_out() -> None:
    """A coordinate whose bias has neither is the 3-state filter: its bias row of P
    stays 0, so the bias never moves and takes no part in any update."""
    _run(duration_s=1.0)
    f = _run.last  # type: ignore[attr-defined]
    assert np.all(f.P[3:, BIAS, :] == 0.0) and np.all(f.X[3:, BIAS] == 0.0)
    assert np.all(f.P[:3, BIAS, BIAS] > 0.0)  # the accelerometer's: on by default


def test_an_accelerometer_bias_is_learnt_and_kept_out_of_q_ddot() -> None:
    """A 0.2 m/s^2 bias (a Pixhawk-class IMU's turn-on bias) on the W frame's x: the
    filter learns it through mocap; without the bias state it leaks into q-ddot."""
    bias = np.array([0.2, -0.1, 0.05])
    errs = _run(duration_s=20.0, accel_bias_W=bias)
    learnt = _run.last.accel_bias_W_m_s2  # type: ignore[attr-defined]
    np.testing.assert_allclose(learnt, bias, atol=0.03)
    off = FilterNoise(accel_bias_m_s2=0.0, accel_bias_walk=0.0)
    errs_off = _run(duration_s=20.0, accel_bias_W=bias, noise=off)
    late = slice(len(errs) // 2, None)
    mean_on = np.abs(errs[late, 2, :3].mean(axis=0))
    mean_off = np.abs(errs_off[late, 2, :3].mean(axis=0))
    assert mean_off[0] > 0.1 and mean_on.max() < 0.03  # m/s^2


def test_predict_takes_any_period_and_keeps_no_cache() -> None:
    """A real-time loop's periods vary: each dt gives ca_matrices' F and Q."""
    rng = np.random.default_rng(5)
    f = StateFilter(rng.normal(0, 0.3, 8))
    f.X[:, 1:] = rng.normal(0, 0.5, (8, 3))
    for dt_ns in (987_000, 1_013_000, 1_000_000, 2_000_000):
        X0, P0 = f.X.copy(), f.P.copy()
        f.predict(dt_ns)
        dt = dt_ns * 1e-9
        F = np.eye(N_STATES)
        F[:3, :3] = ca_matrices(dt, 1.0)[0]
        for j, jerk in enumerate(f.jerk):
            Q = np.zeros((N_STATES, N_STATES))
            Q[:3, :3] = ca_matrices(dt, float(jerk))[1]
            Q[BIAS, BIAS] = f.walk[j] * dt
            np.testing.assert_allclose(f.X[j], F @ X0[j], rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(f.P[j], F @ P0[j] @ F.T + Q, rtol=1e-12, atol=1e-18)
    assert not hasattr(f, "_cache")


def _settled(p_m: np.ndarray) -> StateFilter:
    f = StateFilter(np.concatenate((p_m, np.zeros(5))))
    level = np.array([1.0, 0.0, 0.0, 0.0])
    for k in range(200):
        f.predict(1_000_000)
        if k % 10 == 0:
            f.update(MocapPose(k, p_m, level))
    return f


def test_the_innovation_gate_rejects_and_counts_a_1_m_glitch() -> None:
    p = np.array([0.5, -0.2, 1.0])
    f = _settled(p)
    before = f.X.copy()
    for k in range(3):
        f.update(MocapPose(k, p + np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0])))
    assert f.rejected == 3
    np.testing.assert_array_equal(f.X, before)  # nothing of the glitch reached the state
    f.update(MocapPose(9, p + 0.002, np.array([1.0, 0.0, 0.0, 0.0])))  # a true pose again
    assert f.rejected == 3 and abs(f.X[0, 0] - p[0]) < 0.005


def test_the_gate_rejects_an_attitude_jump_and_passes_noise() -> None:
    p = np.array([0.0, 0.0, 1.0])
    f = _settled(p)
    rng = np.random.default_rng(0)
    for k in range(100):  # mocap noise: 1 mm, 0.2 deg
        f.predict(10_000_000)
        f.update(MocapPose(k, p + rng.normal(0, 1e-3, 3), np.array([1.0, 0.0, 0.0, 0.0])))
    assert f.rejected == 0
    yawed = quat_wxyz_from_rotation(rotation_zyx(0.0, 0.0, np.radians(30.0)))
    f.update(MocapPose(100, p, yawed))
    assert f.rejected == 1


def test_after_reset_after_rejections_in_a_row_the_filter_realigns() -> None:
    """A filter that drifted (here: moved 1 m while it coasted) takes mocap back."""
    p = np.array([0.0, 0.0, 1.0])
    f = _settled(p)
    moved = p + np.array([1.0, 0.0, 0.0])
    level = np.array([1.0, 0.0, 0.0, 0.0])
    for k in range(f.gate.reset_after):
        f.update(MocapPose(k, moved, level))
    assert f.rejected == f.gate.reset_after and f.X[0, 0] < 0.01
    f.update(MocapPose(99, moved, level))  # the next one is taken
    assert f.X[0, 0] > 0.5 and f.rejected == f.gate.reset_after
