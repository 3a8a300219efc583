"""Discrete-time controllers for closed-loop simulation and identification, and their one protocol.

The controller protocol
-----------------------
Every controller in a numeric closed loop (the virtual lab's
:func:`pendid.lab.loop.closed_loop`: ``pendid record`` and the swing-up
harness) is a :class:`Policy`: ``reset()`` before a run, then once per
sample ``step(k, t, y, x) -> u`` with the sample index ``k``, its time ``t``
(s), the measured outputs ``y`` (model order and units) and the state
estimate ``x``; ``u`` is held until the next sample.  The filtered PD and
state feedback here (through :meth:`Controller.policy`), seed 002's energy
swing-up, the NMPC and the switching swing-up controller
(:mod:`pendid.nmpc.policies`) all implement it.

Symbolic controllers
--------------------
A :class:`Controller` is also a CasADi step ``(c, y, x, r, uff) -> (c_next, u)``
(:meth:`Controller.step_function`) with its own state ``c`` (filters,
previous errors), seeing the plant's outputs ``y``, its state ``x`` (for full
state feedback), a reference ``r`` and a feedforward ``uff``; ``u`` is
saturated at the actuator limit.  The in-graph closed loops (simulating and
identifying a recorded closed-loop run, :mod:`pendid.simulate`) use that
step; :class:`ControllerPolicy` evaluates the same step numerically.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, Sequence, runtime_checkable

import casadi as ca
import numpy as np

from pendid.errors import ConfigError
from pendid.models.base import PlantModel

__all__ = ["Policy", "Controller", "ControllerPolicy", "StateFeedback", "FilteredPD", "build_controller"]


@runtime_checkable
class Policy(Protocol):
    """The one controller protocol of a numeric closed loop (module docstring)."""

    name: str

    def reset(self) -> None:
        """Start a run afresh (controller state, plans, modes)."""

    def step(self, k: int, t: float, y: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Input to hold from sample ``k`` at ``t`` s, from measured outputs ``y`` and state estimate ``x``."""


def _saturate(u, limit):
    if limit is None:
        return u
    return ca.fmin(ca.fmax(u, -limit), limit)


class Controller:
    """Base: subclasses define :attr:`n_states`, :meth:`n_reference` and :meth:`step_function`."""

    n_states: int = 0
    u_limit: float | None = None

    def n_reference(self, model: PlantModel) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    def reference_names(self, model: PlantModel) -> list[str]:  # pragma: no cover - abstract
        raise NotImplementedError

    def step_function(self, model: PlantModel, dt: float) -> ca.Function:  # pragma: no cover - abstract
        raise NotImplementedError

    def initial_state(self, model: PlantModel, p, x0, r0) -> np.ndarray:
        """Controller state at the first sample of a run that starts mid-motion."""
        return np.zeros(self.n_states)

    def describe(self) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError

    def policy(self, model: PlantModel, dt: float, reference=None, feedforward=None, c0=None) -> "ControllerPolicy":
        """This controller as a :class:`Policy` on ``model`` at period ``dt`` s.

        ``reference`` (N, nr) and ``feedforward`` (N, nu) are the run's
        exogenous signals by sample (default: zero); ``c0`` the controller
        state at the first sample (default: zero).
        """
        return ControllerPolicy(self, model, dt, reference, feedforward, c0)


class ControllerPolicy:
    """A symbolic :class:`Controller`'s step evaluated sample by sample: the :class:`Policy` form.

    Parameters
    ----------
    controller : Controller
    model : PlantModel
        The model whose outputs and state the controller sees.
    dt : float
        Controller period, s.
    reference, feedforward : ndarray, optional
        Shapes (N, nr) and (N, nu); row ``k`` is used at sample ``k``.
    c0 : array, optional
        Controller state at the first sample (default: zero).
    """

    def __init__(self, controller: Controller, model: PlantModel, dt: float, reference=None, feedforward=None,
                 c0=None):
        self.controller = controller
        self.name = controller.describe()["type"]
        self.function = controller.step_function(model, dt)
        self.reference = None if reference is None else np.asarray(reference, dtype=float)
        self.feedforward = None if feedforward is None else np.asarray(feedforward, dtype=float)
        self._nr, self._nu = controller.n_reference(model), model.nu
        self.c0 = np.zeros(controller.n_states) if c0 is None else np.asarray(c0, dtype=float)
        self.reset()

    def reset(self) -> None:
        self.c = self.c0.copy()

    def step(self, k: int, t: float, y: np.ndarray, x: np.ndarray) -> np.ndarray:
        r = np.zeros(self._nr) if self.reference is None else self.reference[k]
        uff = np.zeros(self._nu) if self.feedforward is None else self.feedforward[k]
        c_next, u = self.function(self.c, y, x, r, uff)
        self.c = np.array(c_next).reshape(-1)
        return np.array(u).reshape(-1)


@dataclass
class StateFeedback(Controller):
    """``u = sat(-K (x - x_ref) + u_ref + uff)``.

    Parameters
    ----------
    K : array, shape (nu, nx)
        Gain in the model's state order.
    x_ref : array, shape (nx,)
        Operating point (an equilibrium); the reference signal ``r`` is added
        to it, so ``r`` is a state offset (zero by default).
    u_ref : array, shape (nu,)
    u_limit : float, optional
        Symmetric actuator limit (V, N m, ...).
    """

    K: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    u_limit: float | None = None
    n_states: int = 0

    def n_reference(self, model: PlantModel) -> int:
        return model.nx

    def reference_names(self, model: PlantModel) -> list[str]:
        return model.state_names

    def step_function(self, model: PlantModel, dt: float) -> ca.Function:
        K = np.atleast_2d(np.asarray(self.K, dtype=float))
        if K.shape != (model.nu, model.nx):
            raise ConfigError(
                f"controller.K: expected shape ({model.nu}, {model.nx}) for model {model.name}, found {K.shape}"
            )
        c = ca.SX.sym("c", 0)
        y = ca.SX.sym("y", model.ny)
        x = ca.SX.sym("x", model.nx)
        r = ca.SX.sym("r", model.nx)
        uff = ca.SX.sym("uff", model.nu)
        u = -ca.mtimes(ca.DM(K), x - (ca.DM(self.x_ref) + r)) + ca.DM(self.u_ref) + uff
        return ca.Function("state_feedback", [c, y, x, r, uff], [c, _saturate(u, self.u_limit)])

    def describe(self) -> dict:
        return {
            "type": "state_feedback",
            "K": np.atleast_2d(self.K).tolist(),
            "x_ref": list(map(float, self.x_ref)),
            "u_ref": list(map(float, self.u_ref)),
            "u_limit": self.u_limit,
        }


@dataclass
class FilteredPD(Controller):
    """PD on measured outputs with a filtered discrete derivative (the QUBE data's controller).

    For each controlled output ``i``: error ``e = r_i - y_i``, derivative
    ``d[k] = a d[k-1] + b (e[k] - e[k-1])`` with ``a = 1 / (1 + tau Ts)`` and
    ``b = tau / (1 + tau Ts)``, i.e. ``D(z) = b (1 - z^-1) / (1 - a z^-1)``
    (shared/data/README.md, QUBE-Servo 2 closed loop), and
    ``u = sat(sign * sum_i (kp_i e_i + kd_i d_i) + uff)``.  The recorded
    QUBE controller has ``sign = -1``: ``control_output = -(kp + kd D)(target - measured)``.

    Controller state: ``[e_prev (n), d_prev (n)]``; ``c0 = 0`` with the first
    error's difference taken against zero unless ``c0`` is given.
    """

    outputs: Sequence[str]
    kp: Sequence[float]
    kd: Sequence[float]
    tau: float
    sign: float = -1.0
    u_limit: float | None = None
    input_name: str | None = None
    n_states: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        if not (len(self.outputs) == len(self.kp) == len(self.kd)):
            raise ConfigError(
                f"controller: outputs, kp and kd must have the same length, found "
                f"{len(self.outputs)}, {len(self.kp)}, {len(self.kd)}"
            )
        if not self.tau > 0:
            raise ConfigError(f"controller.tau: expected a positive filter constant (1/s), found {self.tau}")
        self.n_states = 2 * len(self.outputs)

    def n_reference(self, model: PlantModel) -> int:
        return len(self.outputs)

    def initial_state(self, model: PlantModel, p, x0, r0) -> np.ndarray:
        """``e_prev = r0 - y0`` and the filtered derivative at its steady value ``-dy/dt``.

        A run cut out of a longer recording starts with the controller's filter
        already running; starting it from zero would add a derivative kick.
        """
        idx = [model.output_index(name) for name in self.outputs]
        x0 = np.asarray(x0, dtype=float)
        jac = ca.Function("jh", [model.x, model.p], [ca.jacobian(model.y, model.x)])
        y0 = np.array(model.h(x0, p)).ravel()
        ydot = np.array(jac(x0, p)) @ np.array(model.f(x0, np.zeros(model.nu), p)).ravel()
        r0 = np.zeros(len(idx)) if r0 is None else np.asarray(r0, dtype=float)
        return np.concatenate([r0 - y0[idx], -ydot[idx]])

    def reference_names(self, model: PlantModel) -> list[str]:
        return list(self.outputs)

    def step_function(self, model: PlantModel, dt: float) -> ca.Function:
        if model.nu != 1:
            raise ConfigError(f"controller filtered_pd: needs a single-input model, {model.name} has {model.nu}")
        idx = [model.output_index(name) for name in self.outputs]
        n = len(idx)
        a = 1.0 / (1.0 + self.tau * dt)
        b = self.tau / (1.0 + self.tau * dt)
        c = ca.SX.sym("c", 2 * n)
        y = ca.SX.sym("y", model.ny)
        x = ca.SX.sym("x", model.nx)
        r = ca.SX.sym("r", n)
        uff = ca.SX.sym("uff", model.nu)
        e = r - ca.vertcat(*[y[i] for i in idx])
        e_prev, d_prev = c[:n], c[n:]
        d = a * d_prev + b * (e - e_prev)
        u = self.sign * ca.dot(ca.DM(self.kp), e) + self.sign * ca.dot(ca.DM(self.kd), d) + uff
        return ca.Function("filtered_pd", [c, y, x, r, uff], [ca.vertcat(e, d), _saturate(u, self.u_limit)])

    def describe(self) -> dict:
        return {
            "type": "filtered_pd",
            "outputs": list(self.outputs),
            "kp": list(map(float, self.kp)),
            "kd": list(map(float, self.kd)),
            "tau": float(self.tau),
            "sign": float(self.sign),
            "u_limit": self.u_limit,
        }


def build_controller(spec, model: PlantModel, p: np.ndarray | None = None) -> Controller:
    """A controller from its config section (:class:`pendid.config.ControllerConfig`).

    ``state_feedback`` takes ``K`` directly, or designs it by LQR (``lqr_q``,
    ``lqr_r``) or pole placement (``poles``) on the model linearised at
    ``equilibrium`` with parameters ``p``.
    """
    from pendid.linear import linearize, lqr, place_poles

    if spec.type == "filtered_pd":
        return FilteredPD(
            outputs=list(spec.outputs),
            kp=list(spec.kp),
            kd=list(spec.kd),
            tau=float(spec.tau),
            sign=float(spec.sign),
            u_limit=spec.u_limit,
        )
    eq = model.equilibrium(spec.equilibrium)
    x_ref = np.array(eq.x, dtype=float)
    u_ref = np.array(eq.u, dtype=float)
    if spec.K is not None:
        K = np.atleast_2d(np.asarray(spec.K, dtype=float))
    else:
        if p is None:
            raise ConfigError("controller: designing K needs parameter values")
        lin = linearize(model, p, at=spec.equilibrium)
        if spec.lqr_q is not None:
            K = lqr(lin, spec.lqr_q, spec.lqr_r if spec.lqr_r is not None else 1.0)
        elif spec.poles is not None:
            K = place_poles(lin, spec.poles)
        else:
            raise ConfigError("controller: state_feedback needs K, lqr_q/lqr_r or poles")
    return StateFeedback(K=K, x_ref=x_ref, u_ref=u_ref, u_limit=spec.u_limit)
