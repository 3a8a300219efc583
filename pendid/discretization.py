"""One discretisation of a plant's ODE: the state after a span ``h`` of held input.

Every simulator in pendid (identification, simulation, the EKF's prediction,
the virtual lab, the NMPC's plant and its prediction model) steps the
continuous-time model ``dx/dt = f(x, u, p)`` through the functions here:

* :func:`step_function` gives ``F(x, u, p, h) -> x(h)``, the state after
  ``h`` s from ``x`` under the constant (zero-order-hold) input ``u``.  The
  span ``h`` is a function input, so one compiled step serves every sample
  interval of a run with irregular time stamps.
* :func:`fixed_step` gives ``F(x, u, p)`` for one fixed span ``dt``.

Methods (:data:`INTEGRATORS`):

``rk4``
    Classical explicit Runge-Kutta, ``substeps`` equal steps per span (SX,
    so Jacobians of the step come from CasADi's AD on one expression).
``collocation``
    CasADi's Radau collocation (implicit, order 5 with ``interpolation_order
    3``), ``substeps`` finite elements per span.
``cvodes``
    SUNDIALS CVODES (adaptive BDF) with the tolerances in ``options``.

The implicit integrators take ``h`` as a parameter by scaling time: they
integrate ``dx/ds = h f(x, u, p)`` over ``s`` in ``[0, 1]``.

The default method (:func:`default_method`) is decided here and nowhere
else: ``rk4`` for a model that is not stiff; for a model marked stiff,
Radau collocation for fitting, filtering and simulating, and CVODES with
tight tolerances for the virtual lab's true plant (``reference=True``),
which is integrated much finer than any model that is fitted to it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import casadi as ca

from pendid.errors import ConfigError
from pendid.models.base import Derived, PlantModel

__all__ = [
    "INTEGRATORS",
    "Discretization",
    "default_method",
    "step_function",
    "fixed_step",
    "ode_step",
    "rk4_substep",
]

INTEGRATORS = ("rk4", "collocation", "cvodes")

#: CVODES tolerances of a simulation that is fitted or filtered
CVODES_OPTIONS = (("abstol", 1e-10), ("reltol", 1e-8))
#: CVODES tolerances of the virtual lab's true plant (a reference solution)
REFERENCE_CVODES_OPTIONS = (("abstol", 1e-11), ("reltol", 1e-9))


def default_method(model: PlantModel, *, reference: bool = False) -> str:
    """The integrator used when a config names none (see the module docstring).

    Parameters
    ----------
    model : PlantModel
    reference : bool
        True for the virtual lab's true plant (a reference solution).
    """
    if not model.stiff:
        return "rk4"
    return "cvodes" if reference else "collocation"


@dataclass(frozen=True)
class Discretization:
    """How a model is stepped over a sample interval.

    Attributes
    ----------
    method : {"rk4", "collocation", "cvodes"} or None
        None: :func:`default_method` of the model (see :meth:`resolved`).
    substeps : int
        RK4 steps or collocation finite elements per interval (CVODES: unused).
    options : tuple of (str, float)
        Integrator options (CVODES ``abstol``, ``reltol``); default: those of
        :data:`CVODES_OPTIONS`.
    """

    method: str | None = None
    substeps: int = 4
    options: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        if self.method is not None and self.method not in INTEGRATORS:
            raise ConfigError(f"integrator: expected one of {', '.join(INTEGRATORS)}, found {self.method!r}")
        if isinstance(self.substeps, bool) or int(self.substeps) != self.substeps or self.substeps < 1:
            raise ConfigError(f"substeps: expected a positive integer, found {self.substeps!r}")
        object.__setattr__(self, "substeps", int(self.substeps))
        object.__setattr__(self, "options", tuple((str(k), float(v)) for k, v in self.options))

    @classmethod
    def of(cls, method: str | None = None, substeps: int = 4) -> "Discretization":
        """From the loose ``(method, substeps)`` pair of a config section."""
        return cls(method=method, substeps=substeps)

    def resolved(self, model: PlantModel, *, reference: bool = False) -> "Discretization":
        """This discretisation with the method (and CVODES tolerances) filled in for ``model``."""
        method = self.method or default_method(model, reference=reference)
        options = self.options
        if method == "cvodes" and not options:
            options = REFERENCE_CVODES_OPTIONS if reference else CVODES_OPTIONS
        if method != "cvodes":
            options = ()
        return replace(self, method=method, options=options)

    def describe(self) -> dict:
        """``{"integrator": ..., "substeps": ...}`` for result files."""
        return {"integrator": self.method, "substeps": self.substeps}


def rk4_substep(f: Callable, x, u, p, hs):
    """One classical Runge-Kutta step of ``hs`` s from ``x`` under the held input ``u``: what :func:`ode_step`'s
    ``rk4`` repeats ``substeps`` times with ``hs = h / substeps`` (the same operations, so the same bits)."""
    k1 = f(x, u, p)
    k2 = f(x + hs / 2 * k1, u, p)
    k3 = f(x + hs / 2 * k2, u, p)
    k4 = f(x + hs * k3, u, p)
    return x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _rk4(f: Callable, x, u, p, h, substeps: int):
    hs = h / substeps
    xk = x
    for _ in range(substeps):
        xk = rk4_substep(f, xk, u, p, hs)
    return xk


def ode_step(f: ca.Function, disc: Discretization, nx: int, nu: int, n_p: int, dt: float | None = None) -> ca.Function:
    """The step of any ODE function ``f(x, u, p) -> xdot`` (``disc.method`` must be set).

    Returns ``F(x, u, p, h)``, or ``F(x, u, p)`` over the fixed span ``dt`` s
    when ``dt`` is given.  Not cached: see :func:`step_function`.
    """
    if disc.method is None:
        raise ValueError("ode_step: resolve the discretisation first (Discretization.resolved)")
    if dt is not None and not dt > 0:
        raise ConfigError(f"dt: expected a positive sampling period, found {dt!r}")
    if disc.method == "rk4":
        x, u, p = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("p", n_p)
        if dt is not None:
            return ca.Function("F", [x, u, p], [_rk4(f, x, u, p, float(dt), disc.substeps)], ["x", "u", "p"], ["x_next"])
        h = ca.SX.sym("h")
        return ca.Function("F", [x, u, p, h], [_rk4(f, x, u, p, h, disc.substeps)], ["x", "u", "p", "h"], ["x_next"])
    x, u, p, h = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("p", n_p), ca.SX.sym("h")
    dae = {"x": x, "p": ca.vertcat(u, p, h), "ode": h * f(x, u, p)}
    if disc.method == "collocation":
        opts = {"number_of_finite_elements": disc.substeps, "interpolation_order": 3, "collocation_scheme": "radau"}
    else:
        opts = dict(disc.options)
    integ = ca.integrator("I", disc.method, dae, 0.0, 1.0, opts)
    xs, us, ps, hs = ca.MX.sym("x", nx), ca.MX.sym("u", nu), ca.MX.sym("p", n_p), ca.MX.sym("h")
    if dt is not None:
        out = integ(x0=xs, p=ca.vertcat(us, ps, float(dt)))["xf"]
        return ca.Function("F", [xs, us, ps], [out], ["x", "u", "p"], ["x_next"])
    out = integ(x0=xs, p=ca.vertcat(us, ps, hs))["xf"]
    return ca.Function("F", [xs, us, ps, hs], [out], ["x", "u", "p", "h"], ["x_next"])


def step_function(model: PlantModel, disc: Discretization, *, reference: bool = False) -> ca.Function:
    """``F(x, u, p, h) -> x_next``: the model over ``h`` s under the held input ``u`` (cached on the model)."""
    disc = disc.resolved(model, reference=reference)
    return model.cached(Derived.STEP, disc, lambda: ode_step(model.f, disc, model.nx, model.nu, model.np_))


def fixed_step(model: PlantModel, disc: Discretization, dt: float, *, reference: bool = False) -> ca.Function:
    """``F(x, u, p) -> x_next`` over one sampling period ``dt`` s (cached on the model)."""
    disc = disc.resolved(model, reference=reference)
    if not dt > 0:
        raise ConfigError(f"dt: expected a positive sampling period, found {dt!r}")
    return model.cached(
        Derived.FIXED_STEP, (disc, float(dt)), lambda: ode_step(model.f, disc, model.nx, model.nu, model.np_, float(dt))
    )
