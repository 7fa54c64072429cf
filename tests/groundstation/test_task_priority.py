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


def _numpy_solve(tasks: list[Task], threshold: float, damping: float) -> np.ndarray:
    """The reference: (9)-(11) in NumPy, as the planner solved them before the kernel."""

    def pinv(A: np.ndarray) -> np.ndarray:
        U, S, Vt = np.linalg.svd(A, full_matrices=False)
        lam2 = np.zeros_like(S)
        if threshold > 0.0:
            near = threshold > S
            lam2[near] = damping**2 * (1.0 - (S[near] / threshold) ** 2)
        denom = S * S + lam2
        S_inv = np.divide(S, denom, out=np.zeros_like(S), where=denom > 1e-24)
        return (Vt.T * S_inv) @ U.T

    n = tasks[0].T.shape[1]
    nu, P = np.zeros(n), np.eye(n)
    for task in tasks:
        if task.h <= 0.0:
            continue
        TP = task.T @ P
        TP_pinv = pinv(TP)
        nu = nu + task.h * (TP_pinv @ (task.gamma_dot - task.T @ nu))
        P = P - task.h * (TP_pinv @ TP)
    return nu


@pytest.mark.parametrize("seed", range(20))
def test_the_kernel_is_the_numpy_solution_to_rounding(seed: int) -> None:
    """The planner's shapes (4, 1 and 1 rows on 5 columns), activations anywhere in [0,
    1], and a task made singular (a repeated row) half the time, damped or not."""
    rng = np.random.default_rng(seed)
    T1 = rng.normal(size=(4, 5))
    if seed % 2:
        T1[3] = T1[2]
    tasks = [
        Task(T1, rng.normal(size=4)),
        Task(rng.normal(size=(1, 5)), rng.normal(size=1), float(rng.choice([0.0, 0.3, 1.0]))),
        Task(rng.normal(size=(1, 5)), rng.normal(size=1), float(rng.uniform())),
    ]
    for threshold, damping in ((0.0, 0.0), (0.2, 0.05)):
        want = _numpy_solve(tasks, threshold, damping)
        got = solve(tasks, threshold, damping).nu_dot
        # two LAPACK builds' SVDs (numba's is SciPy's), rounding amplified by the tasks'
        # conditioning: 3e-12 relative at worst in these draws
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)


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
