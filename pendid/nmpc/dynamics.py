"""The NMPC's controller model: a plant model's dynamics with fast states held quasi-steady.

Fast states (e.g. a motor current with a 0.1 ms time constant) are replaced
by their quasi-steady value: one Newton step on ``f_z(x, z, u) = 0`` from
``z = 0``, exact when ``f_z`` is affine in ``z``.  The step is the one
discretisation (:func:`pendid.discretization.ode_step`) of the reduced ODE.
"""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from pendid.discretization import Discretization, ode_step
from pendid.models.base import PlantModel

__all__ = ["ReducedDynamics", "wrap_angle"]


def wrap_angle(a):
    """Angle(s) wrapped into ``[-pi, pi)`` (rad)."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


class ReducedDynamics:
    """A model's dynamics with some states held at their quasi-steady value.

    Parameters
    ----------
    model : PlantModel
    fast_states : sequence of str
        States ``z`` replaced by ``z*(x, u)`` solving ``f_z = 0`` (one Newton
        step from ``z = 0``: exact for dynamics affine in ``z``).

    Attributes
    ----------
    slow : list of int
        Indices of the kept states in the model's state order.
    f : casadi.Function
        ``f(x_slow, u, p) -> dx_slow/dt``.
    fast_value : casadi.Function
        ``z*(x_slow, u, p)``, the quasi-steady fast states.
    """

    def __init__(self, model: PlantModel, fast_states: Sequence[str] = ()):
        self.model = model
        fast = [model.state_index(n) for n in fast_states]
        self.fast = fast
        self.slow = [i for i in range(model.nx) if i not in fast]
        self.names = [model.state_names[i] for i in self.slow]
        xs = ca.SX.sym("xs", len(self.slow))
        u = ca.SX.sym("u", model.nu)
        p = ca.SX.sym("p", model.np_)
        full = [None] * model.nx
        for k, i in enumerate(self.slow):
            full[i] = xs[k]
        if fast:
            z = ca.SX.sym("z", len(fast))
            for k, i in enumerate(fast):
                full[i] = z[k]
            xdot = model.f(ca.vertcat(*full), u, p)
            fz = ca.vertcat(*[xdot[i] for i in fast])
            jz = ca.jacobian(fz, z)
            z0 = ca.DM.zeros(len(fast))
            fz0 = ca.substitute(fz, z, z0)
            jz0 = ca.substitute(jz, z, z0)
            z_star = z0 - ca.solve(jz0, fz0)
            xfull = ca.substitute(ca.vertcat(*full), z, z_star)
        else:
            z_star = ca.SX(0, 1)
            xfull = ca.vertcat(*full)
        xdot = model.f(xfull, u, p)
        self.f = ca.Function("f_slow", [xs, u, p], [ca.vertcat(*[xdot[i] for i in self.slow])], ["x", "u", "p"], ["xdot"])
        self.fast_value = ca.Function("z_star", [xs, u, p], [z_star])

    @property
    def nx(self) -> int:
        return len(self.slow)

    def step(self, dt: float, substeps: int) -> ca.Function:
        """RK4 map ``F(x, u, p)`` over ``dt`` s with ``substeps`` steps (zero-order-hold input).

        The one discretisation (:func:`pendid.discretization.ode_step`) of the reduced ODE.
        """
        return ode_step(self.f, Discretization("rk4", substeps), self.nx, self.model.nu, self.model.np_, dt)

    def linearize(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Continuous-time ``A, B`` of the reduced dynamics at ``(x, u)``."""
        xs = ca.SX.sym("x", self.nx)
        us = ca.SX.sym("u", self.model.nu)
        ps = ca.SX.sym("p", self.model.np_)
        fx = self.f(xs, us, ps)
        jac = ca.Function("f_jacobians", [xs, us, ps], [ca.jacobian(fx, xs), ca.jacobian(fx, us)])
        A, B = jac(x, u, p)
        return np.array(A, dtype=float), np.array(B, dtype=float)
