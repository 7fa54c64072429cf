"""Payload estimator with consensus, eqs. (15)-(18).

The state kept is e = q_hat - q (so q_hat = q + e): the estimator's ODE (17) in
e is C* e-dot + K* e = U - m_hat Y, with Y = H1 qddot + H2 qdot + H3 and
U = tau - M qddot - Q qdot - W of (16). One step is a consensus step over the
neighbours' estimates that have arrived, then the trapezoidal (Crank-Nicolson)
rule on (e, m_hat) with Y and U held over the step. That rule keeps the
Lyapunov function of Appendix A, V = 1/2 e^T C* e + m_tilde^2 / (2 Gamma_1),
non-increasing for any step size, as the continuous law does.

Vehicle i's regressor Y is its c_i share of the payload's terms, so the adaptation
Gamma_1 Y^T Y falls like c_i^2: with c_i = 1/N, like 1/N^2. Each vehicle therefore
runs (17)-(18) on its share normalised to the reference share c_ref that Gamma_1 was
tuned at (EstimatorGains.reference_share, the paper's two vehicles: 1/2): Y and U
times sigma_i = c_ref / c_i, and so e times sigma_i. That is the paper's estimator on
(sigma_i e, sigma_i Y, sigma_i U): Appendix A's V, with the same Gamma_1 and Gamma_2
on every vehicle, covers it for any weights, and with two equal weights sigma = 1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from onboard.jit import dot, jit
from onboard.model.frames import Array
from onboard.model.params import N_DOF, EstimatorGains


class NeighbourEstimate(NamedTuple):
    """A neighbour's payload-mass estimate as received, and how old it is (a tuple: the
    node makes one per neighbour each 1 kHz step)."""

    mass_kg: float
    age_ns: int


class EstimatorState(NamedTuple):
    """e = q_hat - q (paper order), m_hat (kg) and z, the consensus's integral (kg; see
    consensus_step)."""

    e: Array
    mass_kg: float
    consensus_integral_kg: float = 0.0

    @staticmethod
    def initial(gains: EstimatorGains, e0: Array | None = None) -> EstimatorState:
        """Start at the configured mass; e0 != 0 is what the paper recommends, q_hat(0) != q(0)."""
        e = np.full(N_DOF, 1e-3) if e0 is None else np.asarray(e0, dtype=np.float64)
        return EstimatorState(e.copy(), gains.initial_mass_kg)


def disagreement_kg(
    gains: EstimatorGains,
    neighbours: Sequence[NeighbourEstimate],
    mass_kg: float,
    echo: NeighbourEstimate | None = None,
) -> float:
    """Sum over the fresh neighbours of m_hat_j - m_ref (kg): (18)'s consensus term.

    m_ref is this vehicle's own estimate as the groundstation relayed it with theirs (the
    echo) when that is fresh, else its current m_hat. The neighbours' estimates reach it
    40 to 80 ms old; compared with the echo, which is as old, every pair of vehicles
    compares the same two samples with opposite signs, so the consensus moves the
    fleet's mean by nothing at any delay (Olfati-Saber and Murray 2004, delayed
    consensus). Compared with the current m_hat it drags the mean by about
    Gamma_2 * delay.
    """
    return _disagreement(gains, neighbours, mass_kg, echo)[0]


def _disagreement(
    gains: EstimatorGains,
    neighbours: Sequence[NeighbourEstimate],
    mass_kg: float,
    echo: NeighbourEstimate | None,
) -> tuple[float, int]:
    """disagreement_kg, and how many neighbours were fresh, the neighbours looked at
    once (the 1 kHz path's consensus_term needs both)."""
    max_age_ns = int(gains.neighbour_max_age_s * 1e9)
    total_kg, n = 0.0, 0
    for nb in neighbours:
        if 0 <= nb.age_ns <= max_age_ns:
            total_kg += nb.mass_kg
            n += 1
    if n == 0:
        return 0.0, 0
    ref = echo.mass_kg if echo is not None and 0 <= echo.age_ns <= max_age_ns else mass_kg
    return total_kg - n * ref, n


def consensus_term(
    gains: EstimatorGains,
    neighbours: Sequence[NeighbourEstimate],
    echo: NeighbourEstimate | None,
    mass_kg: float,
    round_trip_s: float | None,
    integral_kg: float,
    weight: float,
    dt_s: float,
) -> tuple[float, float, float | None]:
    """One step of (18)'s term on the 1 kHz path, the neighbours looked at once:
    disagreement_kg at Gamma_2 w_i held to the round trip's bound (consensus_rate,
    smoothed_round_trip_s), and its integral (consensus_step). Returns the term in
    m_hat-dot (kg/s), the new integral (kg) and the new round trip (s)."""
    d_kg, n = _disagreement(gains, neighbours, mass_kg, echo)
    round_trip_s = smoothed_round_trip_s(gains, round_trip_s, echo, dt_s)
    if n == 0:
        return 0.0, integral_kg, round_trip_s
    push = consensus_rate(gains, round_trip_s, weight) * d_kg
    term, z = consensus_step(gains, integral_kg, push, True, dt_s)
    return term, z, round_trip_s


ROUND_TRIP_FILTER_S = 1.0  # the time constant of the round trip's running mean


def smoothed_round_trip_s(
    gains: EstimatorGains, previous_s: float | None, echo: NeighbourEstimate | None, dt_s: float
) -> float | None:
    """The echo's round trip (s) as a running mean (ROUND_TRIP_FILTER_S): its age, from the
    report it echoes to now, rises by a cycle between frames and falls at each. Every
    vehicle on one radio then holds Gamma_2 to about the same bound: the pushes of a pair
    stay equal and opposite, so the fleet's mean, and the integral consensus's, stay
    still (an age-by-age bound made each step's rates differ). None until a fresh echo;
    unchanged while none is fresh."""
    if echo is None or not _fresh(gains, echo) or echo.age_ns <= 0:
        return previous_s
    age_s = echo.age_ns * 1e-9
    if previous_s is None:
        return age_s
    return previous_s + (age_s - previous_s) * min(1.0, dt_s / ROUND_TRIP_FILTER_S)


def consensus_rate(gains: EstimatorGains, round_trip: float | None, weight: float = 1.0) -> float:
    """Gamma_2 (1/s) per neighbour: as configured, or half delayed consensus's bound,
    times the vehicle's weight in the consensus graph (onboard.model.graph).

    Delayed consensus x-dot = -Gamma L x(t - tau) converges iff Gamma tau lambda_max(L)
    < pi / 2 (Olfati-Saber and Murray 2004). With each vehicle's weight 2 / (lambda_max
    d_i) the law is Gamma_2 (2 / lambda_max) D^-1 L, whose largest eigenvalue is 2
    Gamma_2 on any graph, as the paper's two vehicles' (weight 1): the bound is Gamma_2
    <= pi / (4 tau), held to pi / (8 tau) (a gain margin of 2), for any N and graph.
    tau is round_trip (s, smoothed_round_trip_s): the echo's round trip through the radio and the
    relay on the vehicle's own clock (the neighbours' came in the same frame). None (no
    echo yet): Gamma_2 as configured."""
    rate = gains.consensus_rate
    if round_trip is not None and round_trip > 0.0:
        rate = min(rate, math.pi / (8.0 * round_trip))
    return rate * weight


def consensus_step(
    gains: EstimatorGains, integral_kg: float, push_kg_s: float, active: bool, dt_s: float
) -> tuple[float, float]:
    """(18)'s term in m_hat-dot (kg/s) and the new integral z (kg): proportional and
    integral consensus. push_kg_s is Gamma_2 w_i times the disagreement; z integrates it,
    and kappa z (kappa = consensus_integral_rate, 1/s) pushes on: in a steady state the
    disagreement must vanish, so a bias of one vehicle's own (a force (15) reads as
    mass) no longer holds the estimates apart by bias / (Gamma_2 lambda) (Freeman, Yang
    and Lynch 2006, PI average consensus). Every pair's pushes cancel, so do their
    integrals: the fleet's mean moves as without it. With undelayed estimates
    V + kappa / (2 Gamma_1 Gamma_2) z^T L^+ z is Appendix A's V with the same
    derivative (the cross terms cancel, L symmetric). Inactive (no fresh neighbours: a
    hold, a lost radio), z is held and not applied."""
    if not active:
        return 0.0, integral_kg
    z = integral_kg + dt_s * push_kg_s
    return push_kg_s + gains.consensus_integral_rate * z, z


def _fresh(gains: EstimatorGains, echo: NeighbourEstimate | None) -> bool:
    return echo is not None and 0 <= echo.age_ns <= int(gains.neighbour_max_age_s * 1e9)


@jit
def estimator_kernel(  # noqa: PLR0913 (a compiled kernel takes flat arrays)
    e: Array,
    m: float,
    Y: Array,
    U: Array,
    consensus_kg_s: float,
    dt_s: float,
    c: float,
    k: float,
    g1: float,
) -> tuple[Array, float, Array]:
    """(e+, m+, xi) of one step, consensus_kg_s (18)'s term (consensus_step); see
    estimator_step."""
    m = m + dt_s * consensus_kg_s
    d = c / dt_s + 0.5 * k
    f = ((c / dt_s - 0.5 * k) * e + U - 0.5 * m * Y) / d  # e+ = f - g m+
    g = Y / (2.0 * d)
    a = 0.5 * dt_s * g1
    m_new = (m + a * dot(Y, f + e)) / (1.0 + a * dot(Y, g))
    return f - g * m_new, m_new, U - 0.5 * (m + m_new) * Y


def share_scale(gains: EstimatorGains, weight: float) -> float:
    """sigma_i = c_ref / c_i: the factor on a vehicle's Y and U (see the module's note)."""
    return gains.reference_share / weight


def estimator_step(
    gains: EstimatorGains,
    state: EstimatorState,
    Y: Array,
    U: Array,
    neighbour_masses_kg: Sequence[float],
    dt_s: float,
    reference_kg: float | None = None,
    scale: float = 1.0,
) -> tuple[EstimatorState, Array]:
    """One step of (17)-(18). Returns the new state and xi = C* e-dot + K* e (for (22)).

    Y and U as above (8,), neighbour_masses_kg the fresh neighbours' m_hat_j, compared
    with reference_kg (default: the current m_hat; see disagreement_kg), at Gamma_2 as
    configured; scale the vehicle's sigma_i (share_scale). The state's e is sigma_i e;
    xi is unscaled.
    """
    ref = state.mass_kg if reference_kg is None else reference_kg
    push = gains.consensus_rate * (float(sum(neighbour_masses_kg)) - len(neighbour_masses_kg) * ref)
    rate, z = consensus_step(
        gains, state.consensus_integral_kg, push, bool(neighbour_masses_kg), dt_s
    )
    e, m, xi = estimator_kernel(
        state.e,
        state.mass_kg,
        Y * scale,
        U * scale,
        rate,
        dt_s,
        gains.c_star,
        gains.k_star,
        gains.learning_rate,
    )
    return EstimatorState(e, float(m), z), xi / scale


def lyapunov(gains: EstimatorGains, states: Sequence[EstimatorState], true_mass_kg: float) -> float:
    """V of (46)-(47) over all agents, with the integral consensus's term kappa / (2
    Gamma_1 Gamma_2) z^T L^+ z for every pair compared (L^+ z = z / N; see
    consensus_step). Needs the true mass: analysis and tests only."""
    v = sum(
        0.5 * gains.c_star * float(s.e @ s.e)
        + (s.mass_kg - true_mass_kg) ** 2 / (2.0 * gains.learning_rate)
        for s in states
    )
    if gains.consensus_integral_rate > 0.0 and gains.consensus_rate > 0.0:
        z = np.array([s.consensus_integral_kg for s in states])
        k = gains.consensus_integral_rate / (2.0 * gains.learning_rate * gains.consensus_rate)
        v += k * float(z @ z) / len(states)
    return v
