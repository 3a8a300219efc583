"""The bounded Gauss-Newton solver's stopping rule (:func:`pendid.identify.solvers.gauss_newton`).

On a linear least-squares problem (a stand-in with the solver's interface) the
answer is known: numpy's ``lstsq``.  A fit whose damping has grown so large that
its steps no longer decrease the cost must not be reported "converged" when the
Gauss-Newton step still predicts a decrease (a diagnosis met one at a damping
of 1.5e8, its simulation 27 000 % off the runs).
"""

from __future__ import annotations

import numpy as np

from pendid.identify import solvers
from pendid.identify.linearization import Evaluation


class _Linear:
    """``r(z) = A z - b`` with the least-squares interface gauss_newton uses (single shooting)."""

    shooting = "single"

    def __init__(self, seed: int = 3):
        rng = np.random.default_rng(seed)
        self.A = rng.normal(size=(60, 3)) * np.array([1.0, 10.0, 0.1])  # columns of different scales
        self.b = rng.normal(size=60)
        self.n_z = 3

    def bounds(self):
        return np.full(3, -1e3), np.full(3, 1e3)

    def evaluate(self, z, jacobian=False):
        r = self.A @ z - self.b
        if not jacobian:
            return Evaluation(r=r, defects=np.zeros(0))
        return Evaluation(r=r, defects=np.zeros(0), lin=[[]], dense=(self.A.copy(), None))


def test_the_linear_problem_converges_to_its_least_squares_solution():
    problem = _Linear()
    out = solvers.gauss_newton(problem, np.zeros(3))
    assert out.status == "converged"
    expected = np.linalg.lstsq(problem.A, problem.b, rcond=None)[0]
    best = problem.evaluate(expected).cost
    # the default tolerance is a relative decrease of the cost of 1e-9: the cost within that of the minimum's
    assert best <= out.evaluation.cost <= best * (1 + 1e-9)
    np.testing.assert_allclose(out.z, expected, rtol=1e-5)


def test_a_fit_stuck_at_a_huge_damping_is_a_stall_not_convergence():
    """Started at a damping of 1e12 the first step decreases the cost by ~1e-12 relative: before, "converged"."""
    problem = _Linear()
    out = solvers.gauss_newton(problem, np.zeros(3), initial_damping=1e12)
    expected = np.linalg.lstsq(problem.A, problem.b, rcond=None)[0]
    assert np.max(np.abs(out.z - expected)) > 0.1  # nowhere near the minimum
    assert out.status == "step too small"
    assert out.message.startswith("stalled, not at a minimum")
    assert out.status in solvers.STATUSES


def test_a_damped_stop_at_the_minimum_is_still_convergence():
    """Started at the solution with a huge damping, the undamped step confirms the minimum."""
    problem = _Linear()
    expected = np.linalg.lstsq(problem.A, problem.b, rcond=None)[0]
    out = solvers.gauss_newton(problem, expected + 1e-9, initial_damping=1e12)
    assert out.status == "converged"
