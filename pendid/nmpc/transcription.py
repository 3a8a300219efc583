"""The NMPC's optimal control problem written as an NLP: stage and terminal costs, continuity, residuals.

See :mod:`pendid.nmpc.ocp` for the problem.  :func:`transcribe` builds the
multiple-shooting NLP of an :class:`~pendid.nmpc.ocp.NMPC` (its step ``F``,
weights, references and bounds are the controller's) together with the
least-squares residuals ``R`` of its cost (``f = |R|^2``), from which
:func:`gauss_newton_hessians` builds the Hessians of the Gauss-Newton
option and the real-time iteration its QP.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Mapping

import casadi as ca
import numpy as np
import scipy.linalg

from pendid.errors import ConfigError

if TYPE_CHECKING:  # pragma: no cover
    from pendid.nmpc.ocp import NMPC

__all__ = ["transcribe", "gauss_newton_hessians", "upright_riccati", "terminal_root"]


def transcribe(nmpc: "NMPC", energy_weight: float, terminal: str, terminal_scale: float,
               terminal_weights: Mapping[str, float] | None, sym=ca.SX) -> tuple[dict, ca.SX, np.ndarray | None]:
    """The multiple-shooting NLP ``{x, f, g, p}``, the residuals ``R`` with ``f = |R|^2``, the LQR ``P`` (or None).

    Parameters of the NLP: model parameters, state references (N+1 nodes), input references (N).
    ``sym``: ``casadi.SX`` inlines the step ``F`` into every interval (fast to evaluate; the
    graph, and the memory its derivatives take, grow with horizon x substeps), ``casadi.MX``
    calls ``F`` (and CasADi's AD of it) as a function once per interval (a long plan in
    little memory).
    """
    nx, nu, q, r = nmpc.nx, nmpc.nu, nmpc.q, nmpc.r
    X = [sym.sym(f"x{k}", nx) for k in range(nmpc.N + 1)]
    U = [sym.sym(f"u{k}", nu) for k in range(nmpc.N)]
    P = sym.sym("p", nmpc.model.np_)
    XR = [sym.sym(f"xr{k}", nx) for k in range(nmpc.N + 1)]
    UR = [sym.sym(f"ur{k}", nu) for k in range(nmpc.N)]
    energy_cost = _energy_cost(nmpc, energy_weight, P)
    energy_residual = _energy_residual(nmpc, energy_weight, P)
    J = 0
    g = []
    res = []  # least-squares residuals: J = |res|^2 (the Gauss-Newton Hessian's)
    for k in range(nmpc.N):
        J += nmpc.dt * (_err_cost(nmpc, X[k], XR[k], q) + ca.dot(ca.DM(r), (U[k] - UR[k]) ** 2) + energy_cost(X[k]))
        res += [np.sqrt(nmpc.dt) * _err_residual(nmpc, X[k], XR[k], q),
                np.sqrt(nmpc.dt) * ca.sqrt(ca.DM(r)) * (U[k] - UR[k]),
                np.sqrt(nmpc.dt) * energy_residual(X[k])]
        g.append(nmpc.F(X[k], U[k], P) - X[k + 1])
    J_end, res_end, P_terminal, terminal_params = _terminal_cost(nmpc, X[nmpc.N], XR[nmpc.N], terminal,
                                                                 terminal_scale, terminal_weights, sym)
    if res_end:  # terminal "none": no term at all
        J += J_end
        res += res_end
    w = []
    for k in range(nmpc.N):
        w += [X[k], U[k]]
    w.append(X[nmpc.N])
    nlp = {"x": ca.vertcat(*w), "f": J, "g": ca.vertcat(*g),
           "p": ca.vertcat(P, *XR, *UR, *[ca.vec(t) for t in terminal_params])}
    return nlp, ca.vertcat(*res), P_terminal


def _err_cost(nmpc: "NMPC", x, xr, w):
    """``sum_i w_i c_i(x_i - xr_i)``: periodic ``2 (1 - cos e)`` for angles, ``e^2`` otherwise."""
    ang = ca.DM(nmpc.is_angle.astype(float))
    e = x - xr
    periodic = 2.0 * (1.0 - ca.cos(e))
    return ca.dot(ca.DM(w), ang * periodic + (1 - ang) * e**2)


def _err_residual(nmpc: "NMPC", x, xr, w):
    """Residuals whose squared norm is :func:`_err_cost`: ``2 (1 - cos e) = (2 sin(e / 2))^2``."""
    ang = ca.DM(nmpc.is_angle.astype(float))
    e = x - xr
    return ca.sqrt(ca.DM(w)) * (ang * 2.0 * ca.sin(e / 2.0) + (1 - ang) * e)


def _terminal_cost(nmpc: "NMPC", x_end, xr_end, terminal: str, terminal_scale: float,
                   terminal_weights: Mapping[str, float] | None, sym=ca.SX) -> tuple:
    """Terminal cost ``V_f``, its residuals, the upright LQR's ``P`` (or None) and the cost's own NLP parameters.

    ``lqr``, ``weights`` or ``none`` (module docstring); ``riccati``: ``e' L' L e`` made periodic
    in the angles as ``lqr``'s, with ``L`` (``P = L' L``) and ``d = sqrt(diag P)`` NLP parameters
    that the tracker sets at every step (the plan's cost-to-go, :mod:`pendid.nmpc.tvlqr`).
    """
    ang = ca.DM(nmpc.is_angle.astype(float))
    if terminal == "lqr":
        Pt = upright_riccati(nmpc, nmpc.q, nmpc.r)[0]
        e = x_end - xr_end
        es = ang * ca.sin(e) + (1 - ang) * e
        J = terminal_scale * (ca.mtimes([es.T, ca.DM(Pt), es]) + ca.dot(ang * ca.DM(np.diag(Pt)), (1 - ca.cos(e)) ** 2))
        lam, vec = np.linalg.eigh(Pt)  # e' P e = |diag(sqrt(lam)) V' e|^2
        root = np.diag(np.sqrt(np.maximum(lam, 0.0))) @ vec.T
        return J, [np.sqrt(terminal_scale) * ca.mtimes(ca.DM(root), es),
                   np.sqrt(terminal_scale) * ang * ca.sqrt(ca.DM(np.diag(Pt))) * (1 - ca.cos(e))], Pt, []
    if terminal == "riccati":  # e' P e with P = L' L an NLP parameter: the plan's cost-to-go at the horizon's end
        Pt = upright_riccati(nmpc, nmpc.q, nmpc.r)[0]
        L = sym.sym("terminal_root", nmpc.nx, nmpc.nx)
        d = sym.sym("terminal_diag", nmpc.nx)
        e = x_end - xr_end
        es = ang * ca.sin(e) + (1 - ang) * e
        Le = ca.mtimes(L, es)
        J = terminal_scale * (ca.dot(Le, Le) + ca.dot(ang * d**2, (1 - ca.cos(e)) ** 2))
        return J, [np.sqrt(terminal_scale) * Le, np.sqrt(terminal_scale) * ang * d * (1 - ca.cos(e))], Pt, [L, d]
    if terminal == "weights":
        tw = np.array([float((terminal_weights or {}).get(n, 0.0)) for n in nmpc.dyn.names])
        return (terminal_scale * _err_cost(nmpc, x_end, xr_end, tw),
                [np.sqrt(terminal_scale) * _err_residual(nmpc, x_end, xr_end, tw)], None, [])
    if terminal != "none":
        raise ConfigError(f"nmpc.terminal.type: expected lqr, riccati, weights or none, found {terminal!r}")
    return None, [], None, []


def _energy_cost(nmpc: "NMPC", weight: float, P: ca.SX):
    """``w ((E(x) - E_ref) / E_ref)^2`` with the model's total energy, or zero."""
    if weight == 0.0:
        return lambda x: 0.0
    E = nmpc.model.energy_function
    if E is None:
        raise ConfigError(f"nmpc.energy_weight: model {nmpc.model.name} defines no energy")
    if nmpc.dyn.fast:
        raise ConfigError("nmpc.energy_weight: not available together with fast_states")
    E_ref = float(E(nmpc.x_ref_full, nmpc.p))
    scale = abs(E_ref) if abs(E_ref) > 0 else 1.0
    return lambda x: weight * ((E(x, P) - E_ref) / scale) ** 2


def _energy_residual(nmpc: "NMPC", weight: float, P: ca.SX):
    """``sqrt(w) (E(x) - E_ref) / E_ref``, whose square is :func:`_energy_cost`'s term."""
    if weight == 0.0:
        return lambda x: ca.DM.zeros(0, 1)
    E = nmpc.model.energy_function
    E_ref = float(E(nmpc.x_ref_full, nmpc.p))
    scale = abs(E_ref) if abs(E_ref) > 0 else 1.0
    return lambda x: np.sqrt(weight) * (E(x, P) - E_ref) / scale


def upright_riccati(nmpc: "NMPC", q: np.ndarray, r: np.ndarray, F: ca.Function | None = None,
                    dt: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``P`` of the discrete LQR at the target with weights ``dt q``, ``dt r``, and the step's ``A``, ``B`` there.

    The step is the NMPC's ``F`` over its ``dt`` unless another (``F`` over ``dt`` s) is given.
    """
    F = nmpc.F if F is None else F
    dt = nmpc.dt if dt is None else float(dt)
    x = ca.SX.sym("x", nmpc.nx)
    u = ca.SX.sym("u", nmpc.nu)
    Fx = F(x, u, nmpc.p)
    jac = ca.Function("step_jacobians", [x, u], [ca.jacobian(Fx, x), ca.jacobian(Fx, u)])
    A, B = (np.array(m, dtype=float) for m in jac(nmpc.x_ref, nmpc.u_ref))
    Q = np.diag(dt * q)
    R = np.diag(dt * np.maximum(r, 1e-12))
    try:
        P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ConfigError(
            f"nmpc.terminal: no LQR cost-to-go at the target ({exc}); give every state a weight or use "
            "terminal type weights"
        ) from None
    return 0.5 * (P + P.T), A, B


def terminal_root(P: np.ndarray) -> np.ndarray:
    """The ``riccati`` terminal cost's parameters of a cost-to-go ``P``: ``L`` (``L' L = P``) and ``sqrt(diag P)``, flat.

    ``L = diag(sqrt(lambda)) V'`` from ``P = V diag(lambda) V'`` (negative rounding clipped), in
    the NLP parameter's column-major order, then ``sqrt(diag P)``.
    """
    P = 0.5 * (np.asarray(P, dtype=float) + np.asarray(P, dtype=float).T)
    lam, vec = np.linalg.eigh(P)
    L = np.diag(np.sqrt(np.maximum(lam, 0.0))) @ vec.T
    return np.concatenate([L.ravel(order="F"), np.sqrt(np.maximum(np.diag(P), 0.0))])


def gauss_newton_hessians(nlp: dict, R: ca.SX) -> dict:
    """Hessians of the Lagrangian without second derivatives, ``2 lam_f J_R' J_R``, by solver.

    Constraint curvature dropped; positive semidefinite, so no
    convexification is needed.  ``sqpmethod`` takes the whole symmetric
    matrix, IPOPT its upper triangle.
    """
    sym = type(nlp["x"])  # SX or MX, as transcribed
    lam_f = sym.sym("lam_f")
    lam_g = sym.sym("lam_g", nlp["g"].shape[0])
    JR = ca.jacobian(R, nlp["x"])
    H = 2.0 * lam_f * ca.mtimes(JR.T, JR)
    return {
        kind: ca.Function("nlp_hess_l", [nlp["x"], nlp["p"], lam_f, lam_g], [h],
                          ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
        for kind, h in (("sqp", H), ("ipopt", ca.triu(H)))
    }
