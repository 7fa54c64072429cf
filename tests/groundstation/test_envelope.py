"""Envelope (32)-(35) against the paper's Fig. 4 and its worked example."""

from __future__ import annotations

import itertools
import math

import pytest

from groundstation.envelope import Envelope
from onboard.model.params import Setup


@pytest.fixture(scope="module")
def env(i_rod: Setup) -> Envelope:
    return Envelope.of(i_rod.vehicle)


def test_allowable_payload_near_the_body(env: Envelope) -> None:
    assert env.allowable_payload_kg(0.0) == pytest.approx(0.36, rel=0.10)


def test_allowable_payload_at_full_reach(env: Envelope, i_rod: Setup) -> None:
    assert env.allowable_payload_kg(i_rod.vehicle.arm.reach_m) == pytest.approx(0.15, rel=0.10)


def test_margin_is_twenty_percent(env: Envelope) -> None:
    assert env.allowable_payload_kg(0.1) == pytest.approx(0.8 * env.max_payload_kg(0.1))


def test_virtual_payload_of_the_arm(env: Envelope) -> None:
    assert env.virtual_payload_kg(0.21, 0.27) == pytest.approx(0.078, rel=0.02)


def test_allowable_payload_falls_with_reach(env: Envelope) -> None:
    values = [env.allowable_payload_kg(x / 100) for x in range(28)]
    assert all(a > b for a, b in itertools.pairwise(values))


def test_x_limit_is_where_the_payload_meets_the_envelope(env: Envelope) -> None:
    payload, tau = 0.15, 0.1
    x = env.x_limit_m(payload, tau)
    assert 0.0 < x < 0.27
    total = payload + env.virtual_payload_kg(tau, x)
    assert total == pytest.approx(env.allowable_payload_kg(x), rel=1e-12)
    assert env.x_limit_m(payload * 1.5, tau) < x  # heavier: tighter
    assert env.x_limit_m(0.0, tau) == math.inf
