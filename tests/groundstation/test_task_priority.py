"""Task priority (9)-(11) and the activation (42)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from groundstation.task_priority import Task, activation, damped_pinv, quintic, solve


def _random_tasks(rng: np.random.Generator) -> list[Task]:
    return [
        Task(rng.normal(size=(3, 7)), rng.normal(size=3)),
        Task(rng.normal(size=(2, 7)), rng.normal(size=2)),
        Task(rng.normal(size=(2, 7)), rng.normal(size=2)),
    ]


@pytest.mark.parametrize("seed", range(10))
def test_projectors_are_idempotent_and_symmetric(seed: int) -> None:
    sol = solve(_random_tasks(np.random.default_rng(seed)))
    for P in sol.projectors:
        np.testing.assert_allclose(P @ P, P, atol=1e-10)
        np.testing.assert_allclose(P, P.T, atol=1e-10)
    assert [round(np.trace(P)) for P in sol.projectors] == [4, 2, 0]


@pytest.mark.parametrize("seed", range(10))
def test_lower_priority_never_disturbs_higher(seed: int) -> None:
    tasks = _random_tasks(np.random.default_rng(seed))
    full = solve(tasks, threshold=0.05, damping=0.05).nu_dot
    for k in range(2):
        np.testing.assert_allclose(tasks[k].T @ full, tasks[k].gamma_dot, atol=1e-9)
    # and the solution of the first two tasks is unchanged in task 2's space by task 3
    two = solve(tasks[:2], threshold=0.05, damping=0.05).nu_dot
    np.testing.assert_allclose(tasks[1].T @ two, tasks[1].T @ full, atol=1e-9)


def test_conflicting_lower_task_is_only_partly_met() -> None:
    T = np.array([[1.0, 0.0, 0.0]])
    tasks = [Task(T, np.array([1.0])), Task(T, np.array([-1.0]))]
    nu = solve(tasks).nu_dot
    assert nu[0] == pytest.approx(1.0)


def test_inactive_task_leaves_redundancy_to_the_next() -> None:
    T1 = np.array([[1.0, 0.0, 0.0]])
    T2 = np.array([[0.0, 1.0, 0.0]])
    T3 = np.array([[0.0, 1.0, 0.0]])
    sol = solve(
        [Task(T1, np.array([0.5])), Task(T2, np.array([2.0]), 0.0), Task(T3, np.array([-1.0]))]
    )
    np.testing.assert_allclose(sol.nu_dot, [0.5, -1.0, 0.0], atol=1e-12)


def test_damping_is_zero_away_from_singularities_and_bounded_at_them() -> None:
    A = np.diag([1.0, 0.5])
    np.testing.assert_allclose(damped_pinv(A, 0.1, 0.05), np.linalg.inv(A), atol=1e-15)
    S = np.diag([1.0, 1e-9])
    assert np.abs(damped_pinv(S, 0.1, 0.05)).max() < 1.0 + 1e-9


def test_activation_boundaries() -> None:
    x_bar, b = 0.2, 0.05
    assert activation(x_bar - b - 1e-9, x_bar, b) == 0.0
    assert activation(x_bar - 2 * b, x_bar, b) == 0.0
    assert activation(x_bar, x_bar, b) == 1.0
    assert activation(x_bar + 1.0, x_bar, b) == 1.0
    mid = activation(x_bar - b / 2, x_bar, b)
    assert mid == pytest.approx(0.5)
    xs = np.linspace(x_bar - b, x_bar, 50)
    hs = [activation(float(x), x_bar, b) for x in xs]
    assert all(a <= c for a, c in itertools.pairwise(hs))


def test_quintic_ends() -> None:
    assert quintic(0.0) == 0.0
    assert quintic(1.0) == 1.0
    h = 1e-4
    for a in (0.0, 1.0):
        d1 = (quintic(a + h) - quintic(a - h)) / (2 * h)
        d2 = (quintic(a + h) - 2 * quintic(a) + quintic(a - h)) / h**2
        assert abs(d1) < 1e-6
        assert abs(d2) < 1e-3
    assert abs((quintic(0.5 + h) - quintic(0.5 - h)) / (2 * h)) > 1.0
