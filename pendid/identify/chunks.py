"""Compiled chunk functions of the identification problem: residuals and their exact Jacobians.

One CasADi step function per sample propagates the loop state (the plant
state, plus the controller state and input-delay buffers in closed loop)
*and* its forward sensitivity ``S = d(loop state) / d(directions)`` with
respect to the estimated initial states and the free parameters; the
Jacobians of one step come from CasADi's AD on the SX expression.  The step
is mapped over a *chunk* of samples with ``mapaccum``, and the chunk
functions are JIT-compiled when asked (:func:`pendid.compile.compile_function`,
falling back to CasADi's virtual machine).  The functions are kept on the
model (:meth:`~pendid.models.base.PlantModel.cached`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from pendid.compile import ZeroCopy, compile_function
from pendid.discretization import Discretization, step_function
from pendid.models.base import Derived, PlantModel
from pendid.simulate import closed_loop_step

__all__ = ["ChunkFunctions", "chunk_functions"]


def _step_expressions(model: PlantModel, dt: float, disc: Discretization, controller, window: int):
    """Symbols and expressions of one sample: ``xl_next(xl, v, p)`` and ``y(xl, p)``.

    ``xl`` is the loop state: open loop ``xl = x`` and ``v = [u; h]`` (the
    input already delayed, and the interval to the next sample, s); closed
    loop ``xl`` and ``v`` are the ``z`` and ``v`` of
    :func:`pendid.simulate.closed_loop_step` (the delay from a buffer in
    ``xl``, so that a free delay is differentiated by AD).
    """
    if controller is None:
        F = step_function(model, disc)
    else:
        F = closed_loop_step(model, controller, dt, disc, window)
    sym = ca.SX if F.class_name() == "SXFunction" else ca.MX
    p = sym.sym("p", model.np_)
    if controller is None:
        xl = sym.sym("xl", model.nx)
        v = sym.sym("v", model.nu + 1)
        xl_next = F(xl, v[: model.nu], p, v[model.nu])
    else:
        xl = sym.sym("xl", F.size1_in(0))
        v = sym.sym("v", F.size1_in(1))
        xl_next, _ = F(xl, v, p)
    y = model.h(xl[: model.nx], p)
    return sym, xl, v, p, xl_next, y


@dataclass
class ChunkFunctions:
    """Residual-only and residual+Jacobian chunk functions for one problem structure."""

    residual: ca.Function  # (xl0, V, Ym, Wt, pb, q) -> (xl_hist, R, Ysim)
    jacobian: ca.Function | None  # (xl0, S0, V, Ym, Wt, pb, q[, dV]) -> (xl_end, S_end, R, Jv)
    length: int
    n_state_dirs: int
    instructions: int
    compile_time: float
    jit: bool
    _callers: dict = field(default_factory=dict)

    def call_residual(self, *args):
        if "res" not in self._callers:
            self._callers["res"] = ZeroCopy(self.residual)
        return self._callers["res"](*args)

    def call_jacobian(self, *args):
        if "jac" not in self._callers:
            self._callers["jac"] = ZeroCopy(self.jacobian)
        return self._callers["jac"](*args)


def chunk_functions(
    model: PlantModel,
    dt: float,
    length: int,
    meas: tuple[int, ...],
    T: np.ndarray,
    n_state_dirs: int,
    *,
    disc: Discretization,
    controller,
    jit: bool,
    notes: list[str],
    delay_column: int | None = None,
    window: int = 1,
) -> ChunkFunctions:
    """Chunk functions; ``delay_column`` (open loop) is the free-parameter column of an input delay.

    ``window`` is the closed loop's input-delay buffer (:func:`pendid.simulate.closed_loop_step`).

    With a free input delay the Jacobian function takes one more input: the
    derivative ``dV`` of the (delayed) input with respect to the delay, and
    adds ``F_v dV`` to the sensitivity in that column.
    """
    key = (
        delay_column,
        float(dt),
        int(length),
        meas,
        T.shape,
        tuple(map(tuple, np.argwhere(T))),
        int(n_state_dirs),
        disc.resolved(model),
        int(window),
        None if controller is None else (id(controller), repr(controller.describe())),
        bool(jit),
    )
    return model.cached(
        Derived.IDENTIFY_CHUNKS,
        key,
        lambda: _build_chunk_functions(
            model, dt, length, meas, T, n_state_dirs, disc=disc, controller=controller, jit=jit, notes=notes,
            delay_column=delay_column, window=window,
        ),
    )


def _sample_functions(model: PlantModel, dt: float, meas: tuple[int, ...], T: np.ndarray, n_state_dirs: int, *,
                      disc: Discretization, controller, delay_column: int | None, window: int):
    """One sample's residual step and residual+sensitivity step, and the symbol class.

    ``res_step(xl, v, ym, wt, pb, q) -> (xl_next, r, yhat)`` and
    ``jac_step(xl, vec(S), v, ym, wt, pb, q[, dv]) -> (xl_next, vec(S_next), r, vec(Jr))``
    with ``p = pb + T q`` and ``S`` the sensitivity of the loop state to the
    ``n_state_dirs`` estimated states and the free parameters.
    """
    sym, xl, v, p, xl_next, y = _step_expressions(model, dt, disc, controller, window)
    nl, nv, nq, nm = xl.numel(), v.numel(), T.shape[1], len(meas)
    nd = n_state_dirs + nq
    step = ca.Function("step", [xl, v, p], [xl_next, y[list(meas)] if nm else sym(0, 1)])
    xls = sym.sym("xl", nl)
    vs = sym.sym("v", nv)
    ym = sym.sym("ym", nm)
    wt = sym.sym("wt", nm)
    pb = sym.sym("pb", model.np_)
    q = sym.sym("q", nq)
    p_expr = pb + ca.mtimes(ca.DM(T), q) if nq else pb
    xln, yhat = step(xls, vs, p_expr)
    r = wt * (ym - yhat)
    G_res = ca.Function("res_step", [xls, vs, ym, wt, pb, q], [xln, r, yhat])
    S = sym.sym("S", nl, nd)
    Fx = ca.jacobian(xln, xls)
    hx = ca.jacobian(yhat, xls)
    zeros_x = sym.zeros(nl, n_state_dirs)
    zeros_y = sym.zeros(nm, n_state_dirs)
    Fq = ca.jacobian(xln, q) if nq else sym.zeros(nl, 0)
    hq = ca.jacobian(yhat, q) if nq else sym.zeros(nm, 0)
    Sn = ca.mtimes(Fx, S) + ca.horzcat(zeros_x, Fq)
    Jr = -ca.repmat(wt, 1, nd) * (ca.mtimes(hx, S) + ca.horzcat(zeros_y, hq))
    jac_in = [xls, ca.vec(S), vs, ym, wt, pb, q]
    if delay_column is not None:
        dv = sym.sym("dv", nv)
        col = n_state_dirs + delay_column
        Sn = Sn + ca.horzcat(sym.zeros(nl, col), ca.mtimes(ca.jacobian(xln, vs), dv), sym.zeros(nl, nd - col - 1))
        jac_in.append(dv)
    G_jac = ca.Function("jac_step", jac_in, [xln, ca.vec(Sn), r, ca.vec(Jr)])
    return sym, G_res, G_jac


def _build_chunk_functions(
    model: PlantModel, dt: float, length: int, meas: tuple[int, ...], T: np.ndarray, n_state_dirs: int, *,
    disc: Discretization, controller, jit: bool, notes: list[str], delay_column: int | None, window: int,
) -> ChunkFunctions:
    """The sample steps of :func:`_sample_functions` mapped over ``length`` samples and compiled."""
    sym, G_res, G_jac = _sample_functions(
        model, dt, meas, T, n_state_dirs, disc=disc, controller=controller, delay_column=delay_column, window=window
    )
    instructions = G_jac.n_instructions() if sym is ca.SX else 0
    nl, nv, nq, nm = G_res.size1_in(0), G_res.size1_in(1), T.shape[1], len(meas)
    nd = n_state_dirs + nq

    L = int(length)
    XL0 = ca.MX.sym("xl0", nl)
    S0 = ca.MX.sym("S0", nl * nd)
    V = ca.MX.sym("V", nv, L)
    Ym = ca.MX.sym("Ym", nm, L)
    Wt = ca.MX.sym("Wt", nm, L)
    Pb = ca.MX.sym("pb", model.np_)
    Q = ca.MX.sym("q", nq)
    acc_r = G_res.mapaccum("res_acc", L, [0], [0])
    XLh, R, Ys = acc_r(XL0, V, Ym, Wt, ca.repmat(Pb, 1, L), ca.repmat(Q, 1, L))
    total_compile = 0.0
    res_fun, ct = compile_function(
        f"pendid_res_{L}", [XL0, V, Ym, Wt, Pb, Q], [ca.densify(XLh), ca.densify(R), ca.densify(Ys)],
        jit=jit, notes=notes,
    )
    total_compile += ct
    acc_j = G_jac.mapaccum("jac_acc", L, [0, 1], [0, 1])
    ins = [XL0, S0, V, Ym, Wt, Pb, Q]
    args = [XL0, S0, V, Ym, Wt, ca.repmat(Pb, 1, L), ca.repmat(Q, 1, L)]
    if delay_column is not None:
        dV = ca.MX.sym("dV", nv, L)
        ins.append(dV)
        args.append(dV)
    XLj, Sj, Rj, Jj = acc_j(*args)
    jac_fun, ct = compile_function(
        f"pendid_jac_{L}",
        ins,
        [ca.densify(XLj[:, -1]), ca.densify(Sj[:, -1]), ca.densify(Rj), ca.densify(Jj)],
        jit=jit,
        notes=notes,
    )
    total_compile += ct
    return ChunkFunctions(
        residual=res_fun,
        jacobian=jac_fun,
        length=L,
        n_state_dirs=n_state_dirs,
        instructions=instructions,
        compile_time=total_compile,
        jit=jit and total_compile > 0.0,
    )
