"""Linearisation of a plant model at an equilibrium, LQR and pole placement.

A :class:`LinearModel` becomes a python-control system with
:meth:`LinearModel.to_control` (the optional extra ``control``); its
zero-order-hold discretisation (:meth:`LinearModel.discretize`) gives the
discrete LQR of :func:`lqr` with ``dt``.

The matrices come from CasADi's automatic differentiation of the model's own
``f`` and ``h``; nothing is differentiated by hand or by finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np
import scipy.linalg

from pendid.errors import ConfigError
from pendid.models.base import Derived, PlantModel

__all__ = ["LinearModel", "linearize", "lqr", "place_poles"]


@dataclass(frozen=True)
class LinearModel:
    """``dx = A dx + B du``, ``dy = C dx + D du`` about ``(x0, u0)``."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    x0: np.ndarray
    u0: np.ndarray
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()

    @property
    def eigenvalues(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)

    def discretize(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Zero-order-hold discretisation ``dx[k+1] = Ad dx[k] + Bd du[k]`` at period ``dt`` (s).

        Exact for an input held over each period: ``[[Ad, Bd], [0, I]] = expm([[A, B], [0, 0]] dt)``.
        """
        dt = _period(dt)
        n, m = self.B.shape
        block = np.zeros((n + m, n + m))
        block[:n, :n] = self.A
        block[:n, n:] = self.B
        E = scipy.linalg.expm(block * dt)
        return E[:n, :n], E[:n, n:]

    def to_control(self, dt: float | None = None):
        """The python-control state-space system (``control.StateSpace``), named after the model's signals.

        Parameters
        ----------
        dt : float, optional
            Sampling period in s: the zero-order-hold discretisation
            (:meth:`discretize`); continuous time when not given.
        """
        try:
            import control
        except ImportError:
            raise ImportError(
                "LinearModel.to_control needs python-control: pip install 'pendid[control]'"
            ) from None
        names = {}
        for key, value in (("states", self.state_names), ("inputs", self.input_names),
                           ("outputs", self.output_names)):
            if value:
                names[key] = list(value)
        if dt is None:
            return control.ss(self.A, self.B, self.C, self.D, **names)
        Ad, Bd = self.discretize(dt)
        return control.ss(Ad, Bd, self.C, self.D, float(dt), **names)

    def to_json(self) -> dict:
        eig = sorted(self.eigenvalues, key=lambda z: (round(z.real, 9), round(z.imag, 9)))
        return {
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "C": self.C.tolist(),
            "D": self.D.tolist(),
            "x0": self.x0.tolist(),
            "u0": self.u0.tolist(),
            "eigenvalues": [[float(z.real), float(z.imag)] for z in eig],
        }


def linearize(
    model: PlantModel,
    p: Sequence[float],
    *,
    at: str | None = None,
    x0: Sequence[float] | None = None,
    u0: Sequence[float] | None = None,
) -> LinearModel:
    """Jacobians of ``f`` and ``h`` at a named equilibrium or a given point.

    Parameters
    ----------
    model : PlantModel
    p : array, shape (np,)
        Parameter values.
    at : str, optional
        Name of one of ``model.equilibria``.
    x0, u0 : array, optional
        Operating point, when ``at`` is not given.
    """
    if at is not None:
        eq = model.equilibrium(at)
        x0 = np.array(eq.x, dtype=float)
        u0 = np.array(eq.u, dtype=float)
    if x0 is None or u0 is None:
        raise ConfigError("linearize: give an equilibrium name or both x0 and u0")
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    u0 = np.asarray(u0, dtype=float).reshape(-1)
    fun = model.cached(Derived.LINEARIZATION, None, lambda: _linearization_function(model))
    A, B, C, D = (np.array(m, dtype=float) for m in fun(x0, u0, np.asarray(p, dtype=float)))
    return LinearModel(A=A, B=B, C=C, D=D, x0=x0, u0=u0, state_names=tuple(model.state_names),
                       input_names=tuple(model.input_names), output_names=tuple(model.output_names))


def _linearization_function(model: PlantModel) -> ca.Function:
    """``lin(x, u, p) -> (df/dx, df/du, dh/dx, dh/du)`` at zero joint forces."""
    xdot = ca.substitute(model.xdot, model.tau, ca.DM.zeros(model.tau.shape))
    return ca.Function(
        "lin",
        [model.x, model.u, model.p],
        [
            ca.jacobian(xdot, model.x),
            ca.jacobian(xdot, model.u),
            ca.jacobian(model.y, model.x),
            ca.jacobian(model.y, model.u),
        ],
    )


def _period(dt: float) -> float:
    dt = float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise ConfigError(f"dt: expected a sampling period > 0 s, found {dt:g}")
    return dt


def lqr(
    lin: LinearModel,
    Q: Sequence[float] | np.ndarray,
    R: Sequence[float] | np.ndarray | float,
    *,
    dt: float | None = None,
) -> np.ndarray:
    """LQR gain ``K`` for ``u = -K x`` (``Q``, ``R`` diagonals or matrices).

    Continuous time by default; with ``dt`` (s), the discrete LQR of the
    zero-order-hold discretisation (:meth:`LinearModel.discretize`), for a
    controller that holds its input over each sampling period:
    ``K = (R + Bd' P Bd)^-1 Bd' P Ad`` with ``P`` from the discrete Riccati equation.
    """
    Q = np.atleast_1d(np.asarray(Q, dtype=float))
    R = np.atleast_1d(np.asarray(R, dtype=float))
    Q = np.diag(Q) if Q.ndim == 1 else Q
    R = np.diag(R) if R.ndim == 1 else R
    n, m = lin.B.shape
    if Q.shape != (n, n):
        raise ConfigError(f"lqr: Q must have {n} diagonal entries, found {Q.shape[0]}")
    if R.shape != (m, m):
        raise ConfigError(f"lqr: R must have {m} diagonal entries, found {R.shape[0]}")
    if not (np.all(np.isfinite(Q)) and np.linalg.eigvalsh((Q + Q.T) / 2).min() >= -1e-12 * max(1.0, np.abs(Q).max())):
        raise ConfigError(f"lqr: Q must be positive semi-definite (weights >= 0), found {_listed(np.diag(Q))}")
    if not (np.all(np.isfinite(R)) and np.linalg.eigvalsh((R + R.T) / 2).min() > 0):
        raise ConfigError(f"lqr: R must be positive definite (weights > 0), found {_listed(np.diag(R))}")
    try:
        if dt is not None:
            Ad, Bd = lin.discretize(dt)
            P = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
            return np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
        P = scipy.linalg.solve_continuous_are(lin.A, lin.B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ConfigError(f"lqr: no stabilising Riccati solution ({exc}); is the linearisation stabilisable "
                          "and detectable through Q?") from None
    return np.linalg.solve(R, lin.B.T @ P)


def _listed(values: np.ndarray) -> str:
    return ", ".join(f"{float(v):g}" for v in values)


def place_poles(lin: LinearModel, poles: Sequence[complex]) -> np.ndarray:
    """State-feedback gain ``K`` placing the eigenvalues of ``A - B K`` at ``poles``."""
    poles = np.asarray(poles)
    if poles.size != lin.A.shape[0]:
        raise ConfigError(f"poles: expected {lin.A.shape[0]} poles, found {poles.size}")
    import scipy.signal  # here, not at import: scipy.signal alone takes about a second

    return scipy.signal.place_poles(lin.A, lin.B, poles).gain_matrix
