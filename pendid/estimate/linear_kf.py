"""The linear Kalman filter: the model's discretised step linearised at an equilibrium."""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from pendid.discretization import Discretization, fixed_step
from pendid.errors import ConfigError
from pendid.estimate.ekf import KalmanFilter
from pendid.models.base import PlantModel

__all__ = ["LinearKalmanFilter"]


class LinearKalmanFilter(KalmanFilter):
    """Linear Kalman filter on the model's step linearised at an equilibrium.

    ``x[k+1] = x_eq + A_d (x - x_eq) + B_d (u - u_eq)``,
    ``y = h(x_eq) + C (x - x_eq)``, with ``A_d = dF/dx``, ``B_d = dF/du`` of
    the same discretised step at the equilibrium and ``C = dh/dx`` (seeds 002
    section 4.3.2 and 004 section 2 design their filters on this model).
    Augmented parameters are refused (they would need the nonlinear step);
    input disturbances are allowed.

    Parameters
    ----------
    at : str
        Name of one of the model's equilibria.
    **kwargs
        As :class:`KalmanFilter`.
    """

    kind = "linear_kf"

    def __init__(self, model: PlantModel, p: Sequence[float], dt: float, *, at: str, **kwargs):
        self.at = at
        self.equilibrium = model.equilibrium(at)
        if kwargs.get("parameters"):
            raise ConfigError("linear Kalman filter: augmented parameters need the nonlinear step (use the EKF)")
        if kwargs.get("forces"):
            raise ConfigError("linear Kalman filter: joint forces need the nonlinear step (use the EKF)")
        super().__init__(model, p, dt, **kwargs)

    def _transition(self) -> tuple[ca.Function, ca.Function]:
        model = self.model
        F = fixed_step(model, Discretization(self.method, self.substeps), self.dt)
        x_eq = np.array(self.equilibrium.x, dtype=float)
        u_eq = np.array(self.equilibrium.u, dtype=float)
        xs, us, ps = ca.MX.sym("x", model.nx), ca.MX.sym("u", model.nu), ca.MX.sym("p", model.np_)
        xn = F(xs, us, ps)
        jac = ca.Function("F_jacobians", [xs, us, ps], [xn, ca.jacobian(xn, xs), ca.jacobian(xn, us)])
        F_eq, Ad, Bd = (np.array(v, dtype=float) for v in jac(x_eq, u_eq, self.p))
        hx = ca.Function("jh", [model.x, model.p], [model.y, ca.jacobian(model.y, model.x)])
        y_eq, C = (np.array(v, dtype=float) for v in hx(x_eq, self.p))
        self.Ad, self.Bd, self.C = Ad, Bd, C
        x = ca.SX.sym("x", model.nx)
        u = ca.SX.sym("u", model.nu)
        p = ca.SX.sym("p", model.np_)
        x_next = ca.DM(F_eq[:, 0]) + ca.DM(Ad) @ (x - ca.DM(x_eq)) + ca.DM(Bd) @ (u - ca.DM(u_eq))
        y = ca.DM(y_eq[:, 0]) + ca.DM(C) @ (x - ca.DM(x_eq))
        return (
            ca.Function("F_lin", [x, u, p], [x_next], ["x", "u", "p"], ["x_next"]),
            ca.Function("h_lin", [x, p], [y], ["x", "p"], ["y"]),
        )
