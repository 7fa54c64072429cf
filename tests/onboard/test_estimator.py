"""Estimator (17)-(18) on a synthetic plant driven by known inputs."""

from __future__ import annotations

import numpy as np
import pytest

from onboard.core.estimator import (
    EstimatorState,
    NeighbourEstimate,
    disagreement_kg,
    estimator_step,
    lyapunov,
)
from onboard.model.params import Setup
from tests.onboard.synthetic_plant import Run, simulate

Runs = dict[tuple[str, bool], Run]

DT_S = 0.005


@pytest.fixture(scope="module")
def runs(i_rod: Setup, l_rod: Setup) -> dict[tuple[str, bool], Run]:
    out: dict[tuple[str, bool], Run] = {}
    for name, setup in (("i_rod", i_rod), ("l_rod", l_rod)):
        for consensus in (True, False):
            out[(name, consensus)] = simulate(setup, 120.0, DT_S, consensus, [0.0, 0.6])
    return out


@pytest.mark.parametrize("name", ["i_rod", "l_rod"])
def test_mass_converges_to_the_truth(name: str, runs: Runs, request: pytest.FixtureRequest) -> None:
    setup: Setup = request.getfixturevalue(name)
    run = runs[(name, True)]
    final = np.array(run.mass_kg[-1])
    assert np.all(np.abs(final - setup.payload.mass_kg) < 0.02 * setup.payload.mass_kg), final
    start_error = abs(run.mass_kg[0][0] - setup.payload.mass_kg)
    assert start_error > 0.5 * setup.payload.mass_kg


@pytest.mark.parametrize("name", ["i_rod", "l_rod"])
def test_mass_converges_without_consensus_too(
    name: str, runs: Runs, request: pytest.FixtureRequest
) -> None:
    setup: Setup = request.getfixturevalue(name)
    final = np.array(runs[(name, False)].mass_kg[-1])
    assert np.all(np.abs(final - setup.payload.mass_kg) < 0.05 * setup.payload.mass_kg), final


@pytest.mark.parametrize("name", ["i_rod", "l_rod"])
def test_consensus_closes_the_spread_faster(name: str, runs: Runs) -> None:
    def spread(run: Run, t_s: float) -> float:
        m = run.mass_kg[int(t_s / DT_S)]
        return max(m) - min(m)

    with_c, without = runs[(name, True)], runs[(name, False)]
    assert spread(with_c, 0.0) == pytest.approx(0.6)
    for t in (10.0, 20.0):
        assert spread(with_c, t) < 0.7 * spread(without, t), t
    # by 40 s both are within 1e-6 of 0.6 (the integral's slow mode, kappa, still decays)
    assert spread(with_c, 40.0) < 1e-5
    assert spread(with_c, 119.0) < 1e-3


@pytest.mark.parametrize("name", ["i_rod", "l_rod"])
@pytest.mark.parametrize("consensus", [True, False])
def test_lyapunov_function_never_increases(
    name: str, consensus: bool, runs: Runs, request: pytest.FixtureRequest
) -> None:
    setup: Setup = request.getfixturevalue(name)
    run = runs[(name, consensus)]
    V = np.array(run.lyapunov)
    # the start is far from the truth: V(0) holds at least the mass errors' term
    m_err = np.array(run.mass_kg[0]) - setup.payload.mass_kg
    assert V[0] >= float(m_err @ m_err) / (2.0 * setup.vehicle.estimator.learning_rate) > 0.1
    increase = np.diff(V)
    assert increase.max() <= 1e-12 * V[0], increase.max()
    assert V[-1] < 1e-3 * V[0]


def test_no_excitation_no_update() -> None:
    """With Y = 0 the mass stays; with U = m Y the state error decays."""
    from onboard.model.params import EstimatorGains

    g = EstimatorGains(0.05, 0.05, 10.0, 20.0, 0.1, 0.5)
    s = EstimatorState(np.zeros(8), 0.1)
    s2, _ = estimator_step(g, s, np.zeros(8), np.zeros(8), [], 0.001)
    assert s2.mass_kg == 0.1
    assert np.all(s2.e == 0.0)


def test_stale_neighbours_are_ignored() -> None:
    from onboard.model.params import EstimatorGains

    g = EstimatorGains(0.05, 0.05, 10.0, 20.0, 0.1, 0.5)  # 0.5 s the oldest used
    nb = [NeighbourEstimate(0.2, 100_000_000), NeighbourEstimate(0.9, 600_000_000)]
    assert disagreement_kg(g, nb, 0.1) == pytest.approx(0.2 - 0.1)
    assert disagreement_kg(g, nb[1:], 0.1) == 0.0  # none fresh: no term
    assert disagreement_kg(g, [NeighbourEstimate(0.9, -1)], 0.1) == 0.0  # from the future


def test_delayed_consensus_compared_with_the_echo_leaves_the_fleet_mean_alone(
    i_rod: Setup,
) -> None:
    """Neighbours' estimates 80 ms old at Gamma_2 = 3: compared with the vehicle's own
    current estimate they drag the fleet's mean (it converges slower); compared with its
    own estimate as old (the echo) the mean follows the undelayed consensus."""
    m_true = i_rod.payload.mass_kg

    def mean_error(delay_s: float = 0.0, echo: bool = False) -> np.ndarray:
        run = simulate(i_rod, 10.5, DT_S, True, [0.0, 0.6], delay_s, echo, consensus_rate=3.0)
        m = np.array(run.mass_kg).mean(axis=1)
        return np.abs(m[[int(t / DT_S) for t in (5.0, 10.0)]] - m_true)

    undelayed = mean_error()
    dragged = mean_error(delay_s=0.08)
    echoed = mean_error(delay_s=0.08, echo=True)
    assert np.all(dragged > 1.25 * undelayed), (dragged, undelayed)
    assert np.allclose(echoed, undelayed, rtol=0.1), (echoed, undelayed)


def test_disagreement_uses_the_echo_while_it_is_fresh() -> None:
    from onboard.core.estimator import disagreement_kg
    from onboard.model.params import EstimatorGains

    g = EstimatorGains(0.05, 0.05, 10.0, 20.0, 0.1, 0.5)  # neighbours fresh to 0.5 s
    nb = [NeighbourEstimate(0.30, 60_000_000)]
    assert disagreement_kg(g, nb, 0.20) == pytest.approx(0.10)  # no echo: the current one
    fresh = NeighbourEstimate(0.26, 60_000_000)
    assert disagreement_kg(g, nb, 0.20, fresh) == pytest.approx(0.04)
    stale = NeighbourEstimate(0.26, 600_000_000)
    assert disagreement_kg(g, nb, 0.20, stale) == pytest.approx(0.10)
    assert disagreement_kg(g, [NeighbourEstimate(0.3, 600_000_000)], 0.2, fresh) == 0.0


def test_consensus_rate_is_held_within_the_delay_bound() -> None:
    """Gamma_2 = 3 /s as configured while the echo's round trip is short; pi / (8 tau)
    beyond 0.13 s (half the rate at which two vehicles' delayed consensus stops settling)."""
    import math

    from onboard.core.estimator import consensus_rate
    from onboard.model.params import EstimatorGains

    g = EstimatorGains(0.2, 3.0, 10.0, 20.0, 0.0, 0.5)
    assert consensus_rate(g, None) == 3.0
    assert consensus_rate(g, 0.08) == 3.0
    assert consensus_rate(g, 0.4) == pytest.approx(math.pi / 3.2)


@pytest.mark.parametrize(
    ("ages_ms", "echo_ms", "round_trip_s"),
    [
        ((60, 60, 60), 60, None),  # every estimate fresh, no round trip yet
        ((60, 600, 60), 60, 0.2),  # one stale neighbour; the bound holds Gamma_2
        ((60, 60, 60), 600, 0.05),  # a stale echo: the current estimate is compared
        ((600, 600, 600), 60, 0.05),  # none fresh: nothing pushes, z is held
        ((), None, None),
    ],
)
def test_the_one_pass_consensus_term_is_the_laws_composition(
    ages_ms: tuple[int, ...], echo_ms: int | None, round_trip_s: float | None
) -> None:
    """consensus_term, the 1 kHz path's one pass over the neighbours, gives bit for bit
    what disagreement_kg, consensus_rate, smoothed_round_trip_s and consensus_step give
    one after another."""
    from onboard.core.estimator import (
        consensus_rate,
        consensus_step,
        consensus_term,
        disagreement_kg,
        smoothed_round_trip_s,
    )
    from onboard.model.params import EstimatorGains

    g = EstimatorGains(0.2, 6.0, 10.0, 20.0, 0.0, 0.5, consensus_integral_rate=0.25)
    nb = [NeighbourEstimate(0.3 + 0.01 * k, a * 1_000_000) for k, a in enumerate(ages_ms)]
    echo = None if echo_ms is None else NeighbourEstimate(0.27, echo_ms * 1_000_000)
    dt, mass, z, weight = 1e-3, 0.25, 0.004, 0.6
    got = consensus_term(g, nb, echo, mass, round_trip_s, z, weight, dt)
    rt = smoothed_round_trip_s(g, round_trip_s, echo, dt)
    fresh = any(0 <= a <= 500 for a in ages_ms)  # neighbour_max_age_s 0.5
    push = consensus_rate(g, rt, weight) * disagreement_kg(g, nb, mass, echo) if fresh else 0.0
    assert got == (*consensus_step(g, z, push, fresh, dt), rt)
    assert (got[1] == z) == (not fresh)


def test_the_round_trip_is_a_running_mean_of_the_echos_age() -> None:
    """The age rises a cycle between frames and falls at each: the bound follows its
    mean over about a second, not each step's age, so that every vehicle's rate is about
    the same; a stale echo leaves it as it was."""
    from onboard.core.estimator import smoothed_round_trip_s
    from onboard.model.params import EstimatorGains

    g = EstimatorGains(0.2, 3.0, 10.0, 20.0, 0.0, 0.5)
    assert smoothed_round_trip_s(g, None, None, 1e-3) is None
    rt = smoothed_round_trip_s(g, None, NeighbourEstimate(0.3, 80_000_000), 1e-3)
    assert rt == pytest.approx(0.08)
    for k in range(5000):  # a 40 ms sawtooth from 80 to 120 ms: its mean is 100 ms
        rt = smoothed_round_trip_s(g, rt, NeighbourEstimate(0.3, (80 + k % 40) * 1_000_000), 1e-3)
    assert rt == pytest.approx(0.0995, abs=0.003)
    assert smoothed_round_trip_s(g, rt, NeighbourEstimate(0.3, 700_000_000), 1e-3) == rt


def test_a_delay_beyond_the_bound_sets_the_estimates_swinging_and_the_held_rate_does_not(
    i_rod: Setup,
) -> None:
    """Why the rate is held: at Gamma_2 = 3 and 0.35 s of delay two estimates that start
    apart swing ever wider (at pi / (4 x 0.35), the bound itself, they swing on); at
    pi / (8 x 0.35) they settle."""
    import math

    def spread_late(rate: float) -> float:
        run = simulate(i_rod, 12.0, DT_S, True, [0.0, 0.6], 0.35, True, consensus_rate=rate)
        m = np.array(run.mass_kg[int(8.0 / DT_S) :])
        return float(np.max(np.abs(m[:, 0] - m[:, 1])))

    assert spread_late(3.0) > 0.3
    assert spread_late(math.pi / (4 * 0.35)) > 0.3
    assert spread_late(math.pi / (8 * 0.35)) < 0.01


def _mass_error_pct(setup: Setup, t_s: float, scaled: bool = True) -> float:
    """The fleet's mean estimate's error (%) t_s into a run from 0 kg (consensus on)."""
    n, m_true = setup.n_vehicles, setup.payload.mass_kg
    run = simulate(setup, t_s + DT_S, DT_S, True, [0.0] * n, scaled=scaled)
    return 100.0 * abs(float(np.mean(run.mass_kg[int(t_s / DT_S)])) - m_true) / m_true


def test_the_estimate_converges_as_fast_with_any_number_of_vehicles(i_rod: Setup) -> None:
    """Each vehicle's regressor is its c_i share: unscaled, the adaptation slows like
    c_i^2 (1/N^2); on the share normalised to c_ref = 1/2 it does not slow with N."""
    from onboard.model.params import resolve_setup

    two = _mass_error_pct(i_rod, 8.0)
    assert 5.0 < two < 20.0  # still converging at 8 s: a figure N could make worse
    for name in ("rod-3", "plate-4", "ring-8"):
        setup = resolve_setup(name)
        assert _mass_error_pct(setup, 8.0) <= 1.2 * two, name
    assert _mass_error_pct(resolve_setup("ring-8"), 8.0, scaled=False) > 5.0 * two


def test_the_share_scale_is_one_for_two_equal_shares(i_rod: Setup) -> None:
    from onboard.core.estimator import share_scale

    gains = i_rod.vehicle.estimator
    assert [share_scale(gains, g.weight) for g in i_rod.grasps] == [1.0, 1.0]
    assert share_scale(gains, 0.125) == 4.0


def test_eight_vehicles_delayed_consensus_needs_the_graphs_weight() -> None:
    """Eight vehicles, every pair neighbours, 80 ms of delay: at Gamma_2 = 3 per neighbour
    (the two vehicles' gain) the estimates swing apart; at 3 x the graph's weight
    2 / (lambda_max d) they settle."""
    from onboard.model.graph import consensus_weight
    from onboard.model.params import resolve_setup

    ring = resolve_setup("ring-8")
    w = consensus_weight(ring.neighbours, 0)
    assert w == pytest.approx(2.0 / (8.0 / 7.0 * 7.0))

    def spread_late(rate: float) -> float:
        start = [0.0, 0.6] * 4
        run = simulate(ring, 8.0, DT_S, True, start, 0.08, True, consensus_rate=rate)
        m = np.array(run.mass_kg[int(6.0 / DT_S) :])
        return float(np.max(m.max(axis=1) - m.min(axis=1)))

    assert spread_late(3.0) > 0.5
    assert spread_late(3.0 * w) < 0.01


def _biased_line(kappa: float, duration_s: float = 60.0) -> np.ndarray:
    """Three vehicles on a line graph (1-2-3), each adapting at 2 /s toward the truth plus
    a bias of its own (kg; a force (15) reads as mass), with (18) undelayed through
    consensus_step at Gamma_2 1. Returns the estimates at the end (kg)."""
    from onboard.core.estimator import consensus_step
    from onboard.model.params import EstimatorGains

    g = EstimatorGains(0.2, 1.0, 10.0, 20.0, 0.0, 0.5, consensus_integral_rate=kappa)
    truth, bias = 1.0, np.array([0.06, -0.02, 0.08])
    neighbours = ((1,), (0, 2), (1,))
    m, z, dt = np.zeros(3), np.zeros(3), 1e-3
    for _ in range(round(duration_s / dt)):
        rates = np.zeros(3)
        for i, nb in enumerate(neighbours):
            push = g.consensus_rate * sum(m[j] - m[i] for j in nb)
            rates[i], z[i] = consensus_step(g, float(z[i]), push, True, dt)
        m = m + dt * (2.0 * (truth + bias - m) + rates)
    return m


def test_integral_consensus_closes_a_spread_that_each_vehicles_own_bias_holds() -> None:
    """Proportional (18) leaves the estimates apart by about bias / (Gamma_2 lambda); with
    kappa the disagreement's integral pushes on until they agree, and every pair's pushes
    cancel, so the mean is the same as without it."""
    p_only, pi = _biased_line(0.0), _biased_line(0.25)
    assert np.ptp(p_only) > 0.02  # held apart
    assert np.ptp(pi) < 0.01 * np.ptp(p_only)
    assert pi.mean() == pytest.approx(p_only.mean(), abs=1e-6)
    assert p_only.mean() == pytest.approx(1.04, abs=1e-3)  # the truth plus the mean bias


def test_integral_consensus_holds_its_integral_while_inactive() -> None:
    from onboard.core.estimator import consensus_step
    from onboard.model.params import EstimatorGains

    g = EstimatorGains(0.2, 3.0, 10.0, 20.0, 0.0, 0.5, consensus_integral_rate=0.5)
    assert consensus_step(g, 0.04, 0.3, False, 1e-3) == (0.0, 0.04)  # a hold: nothing pushes
    rate, z = consensus_step(g, 0.04, 0.3, True, 1e-3)
    assert z == pytest.approx(0.0403) and rate == pytest.approx(0.3 + 0.5 * 0.0403)


def test_the_integral_consensus_term_keeps_v_from_rising() -> None:
    """Two agreeing vehicles at the true mass whose integrals are apart: kappa z moves
    their estimates away from the truth, so V without the integral's term rises; with
    kappa / (2 Gamma_1 Gamma_2) z^T L^+ z (lyapunov) it does not (no excitation: the
    consensus alone acts)."""
    from onboard.model.params import EstimatorGains

    g = EstimatorGains(0.2, 3.0, 10.0, 20.0, 0.0, 0.5, consensus_integral_rate=0.5)
    bare = EstimatorGains(0.2, 3.0, 10.0, 20.0, 0.0, 0.5)  # the same V without the term
    truth, zero = 0.3, np.zeros(8)
    s = [EstimatorState(zero, truth, 0.02), EstimatorState(zero, truth, -0.02)]
    with_term, without = [lyapunov(g, s, truth)], [lyapunov(bare, s, truth)]
    for _ in range(3000):
        s = [estimator_step(g, s[i], zero, zero, [s[1 - i].mass_kg], 1e-3)[0] for i in range(2)]
        with_term.append(lyapunov(g, s, truth))
        without.append(lyapunov(bare, s, truth))
    assert without[0] == 0.0 and max(without) > 0.03 * with_term[0]  # it rises from 0
    # the explicit consensus step adds O(dt^2) at the start, where z pushes and the
    # estimates have yet to part: never more than 1e-4 of V, against 3 % without
    assert max(with_term) <= (1.0 + 1e-4) * with_term[0]
    assert with_term[-1] < 0.5 * with_term[0]
