"""Compiled chunk functions of the identification problem: residuals and their exact Jacobians.

One CasADi step function per sample propagates the loop state (the plant
state, plus the controller state and input-delay buffers in closed loop)
*and* its forward sensitivity ``S = d(loop state) / d(directions)`` with
respect to the estimated initial states and the free parameters; the
Jacobians of one step come from CasADi's AD on the SX expression.  The step
is mapped over a *chunk* of samples with ``mapaccum``, and the chunk
functions are called through :class:`pendid.compile.OnDemand`: compiled to
machine code at once (``jit=True``), never (``False``), or once they have
evaluated enough samples to pay for it (``"auto"``), falling back to
CasADi's virtual machine when compiling fails.  The functions are kept on
the model (:meth:`~pendid.models.base.PlantModel.cached`).  An open-loop
RK4 step with sub-steps calls one seeded sub-step function per sub-step
(:func:`_seeded_substep`) rather than inlining them, once it is long enough
(:data:`OUTLINE_INSTRUCTIONS`) for its C file's compile time to matter.

They are pendid's one forward-sensitivity engine: :class:`pendid.identify.Problem`
drives them for the fit, and :func:`pendid.identify.seeds.run_sensitivities` for any seed
directions over ``[x0; p]`` (fixed parameters included) at any parameter
vector, returning the simulated outputs, the input that drove the plant
(closed loop: the controller's output) and their derivatives; the diagnosis
(score tests, base linearisation, delay refits) calls it.  Seeds with the
structure of a fit (the same parameter columns, state columns, measured
outputs and chunk length) reuse that fit's compiled functions.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from pendid.accumulate import accumulate_to_end, mapaccum
from pendid.compile import OnDemand, ZeroCopy
from pendid.discretization import Discretization, rk4_substep, step_function
from pendid.models.base import Derived, PlantModel
from pendid.simulate import closed_loop_step

__all__ = ["CHUNK_SAMPLES", "ChunkFunctions", "chunk_functions", "chain_chunk"]

#: samples per chunk function call in single shooting
CHUNK_SAMPLES = 1024
#: an open-loop RK4 sample step of more instructions than this (with its sensitivities) calls one seeded sub-step
#: per sub-step instead (:func:`_seeded_substep`), whose C file compiles in a fraction of the time, so that
#: :class:`~pendid.compile.OnDemand` buys it sooner (:func:`pendid.compile.price_samples`).  The diagnosis tests on
#: two workers from an empty JIT cache (2-core AMD EPYC): 4 min 6 s inlined at a fixed price of 20 000 samples (4 min
#: 59 s inlined at the price of its lines), 3 min 35 s outlined above 8 000, 3 min 16-21 s above 3 000, 3 min 27 s always.
#: Closed-loop steps stay inlined: a seeded sub-step fed the controller's input derivative (tried) made the 17 QUBE and
#: shipped-Furuta diagnosis tests take 93 s against 80 s (each sub-step's product with the loop's seed costs more in the
#: VM than the shorter compile saves)
OUTLINE_INSTRUCTIONS = 3_000


def _step_expressions(model: PlantModel, dt: float, disc: Discretization, controller, window: int):
    """Symbols and expressions of one sample: ``xl_next(xl, v, p)``, ``y(xl, p)`` and the input ``u``.

    ``xl`` is the loop state: open loop ``xl = x`` and ``v = [u; h]`` (the
    input already delayed, and the interval to the next sample, s); closed
    loop ``xl`` and ``v`` are the ``z`` and ``v`` of
    :func:`pendid.simulate.closed_loop_step` (the delay from a buffer in
    ``xl``, so that a free delay is differentiated by AD).  ``u`` is the
    input of the sample: open loop the (delayed) input of ``v``, closed loop
    the controller's saturated output before the delay.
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
        u = v[: model.nu]
        xl_next = F(xl, u, p, v[model.nu])
    else:
        xl = sym.sym("xl", F.size1_in(0))
        v = sym.sym("v", F.size1_in(1))
        xl_next, u = F(xl, v, p)
    y = model.h(xl[: model.nx], p)
    return sym, xl, v, p, xl_next, y, u


@dataclass
class ChunkFunctions:
    """Residual-only and residual+Jacobian chunk functions for one problem structure.

    ``residual`` and ``jacobian`` are CasADi's virtual-machine functions
    (the symbolic path calls them on MX); :meth:`call_residual` and
    :meth:`call_jacobian` evaluate them on numpy arrays through
    :class:`~pendid.compile.OnDemand`, compiled as ``jit`` says.  Calls are
    thread-safe: each thread calls through a buffer of its own (CasADi's
    buffered call releases the GIL, so threads run chunks in parallel).
    ``merged`` builds the Jacobian function with its common subexpressions
    merged (``ca.cse``, the same bits): what is compiled, or what the VM runs
    once the chunk has evaluated :data:`~pendid.compile.ON_DEMAND_SAMPLES`
    samples; ``instructions`` counts the unmerged step's.
    """

    residual: ca.Function  # (xl0, V, Ym, Wt, pb, q) -> (xl_hist, R, Ysim, U)
    jacobian: ca.Function | None  # (xl0, S0, V, Ym, Wt, pb, q[, dV]) -> (xl_end, S_end, R, Jv, U, Ysim)
    length: int
    n_state_dirs: int
    instructions: int
    mode: bool | str = False  # jit: True, False or "auto"
    notes: list = field(default_factory=list)
    merged: Callable[[], ca.Function] | None = None  # builds ``jacobian`` with common subexpressions merged
    state_columns: tuple[int, ...] | None = None  # the state directions propagated (chunk_functions), None: all
    n_loop: int = 0  # loop states, the callers' state directions when ``state_columns`` is set
    res_instructions: int = 0  # the residual step's (SX; 0: not counted)
    _callers: dict = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    _local: threading.local = field(default_factory=threading.local, repr=False)

    def _caller(self, which: str) -> OnDemand:
        if which not in self._callers:
            fun, better, work = ((self.residual, None, self.res_instructions) if which == "res"
                                 else (self.jacobian, self.merged, self.instructions))
            self._callers[which] = OnDemand(fun, self.length, self.mode, self.notes, better, work or None)
        return self._callers[which]

    def _call(self, which: str, args) -> list[np.ndarray]:
        with self._lock:  # the compile decision (and a compile) once, for every thread
            fun = self._caller(which).function()
        mine = getattr(self._local, which, None)
        if mine is None or mine.fun is not fun:
            mine = ZeroCopy(fun)
            setattr(self._local, which, mine)
        return mine(*args)

    def call_residual(self, *args):
        return self._call("res", args)

    def call_jacobian(self, *args):
        """``(xl_end, S_end, R, Jv, U, Ysim)``; with :attr:`state_columns` the other state directions come back zero
        (what :func:`chain_chunk` from a start sensitivity with zero rows there multiplies them by)."""
        if self.state_columns is None:
            return self._call("jac", args)
        xl, S0, *rest = args
        nl = self.n_loop
        S0 = np.asarray(S0, dtype=float).reshape(-1, nl)
        nd = S0.shape[0]
        keep = list(self.state_columns) + list(range(nl, nd))
        xl_end, Se, R, Jv, *unseeded = self._call("jac", (xl, np.ascontiguousarray(S0[keep]), *rest))
        Se_all = np.zeros((nd, nl))
        Se_all[keep] = Se.reshape(len(keep), nl)
        Jv_all = np.zeros((self.length, nd, Jv.size // (self.length * len(keep))))
        Jv_all[:, keep] = Jv.reshape(self.length, len(keep), -1)
        return [xl_end, Se_all.ravel(), R, Jv_all.ravel(), *unseeded]

    @property
    def compile_time(self) -> float:
        """Wall time spent compiling these functions so far, s."""
        return sum(c.compile_time for c in self._callers.values())

    @property
    def jit(self) -> bool:
        """Whether any of them runs as machine code now."""
        return any(c.compiled for c in self._callers.values())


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
    jit: bool | str,
    notes: list[str],
    delay_column: int | None = None,
    window: int = 1,
    state_columns: tuple[int, ...] | None = None,
) -> ChunkFunctions:
    """Chunk functions; ``delay_column`` (open loop) is the free-parameter column of an input delay.

    ``window`` is the closed loop's input-delay buffer (:func:`pendid.simulate.closed_loop_step`).

    ``state_columns`` (of the ``n_state_dirs`` loop states): the only states
    whose start the callers seed (every run one chunk, e.g. its estimated
    initial states); only they are propagated (:meth:`ChunkFunctions.call_jacobian`).

    With a free input delay the Jacobian function takes one more input: the
    derivative ``dV`` of the (delayed) input with respect to the delay, and
    adds ``F_v dV`` to the sensitivity in that column.
    """
    mode = "auto" if isinstance(jit, str) and jit == "auto" else bool(jit)
    key = (
        delay_column,
        float(dt),
        int(length),
        meas,
        T.shape,
        tuple((int(i), int(j), float(T[i, j])) for i, j in np.argwhere(T)),
        int(n_state_dirs),
        disc.resolved(model),
        int(window),
        None if controller is None else (id(controller), repr(controller.describe())),
        mode,
        None if state_columns is None else tuple(int(j) for j in state_columns),
    )

    def build() -> ChunkFunctions:
        dirs = n_state_dirs if state_columns is None else len(state_columns)
        funs = _build_chunk_functions(model, dt, length, meas, T, dirs, disc=disc, controller=controller, jit=mode,
                                      notes=notes, delay_column=delay_column, window=window)
        if state_columns is not None:
            funs.state_columns, funs.n_loop = key[-1], int(n_state_dirs)
        return funs

    return model.cached(Derived.IDENTIFY_CHUNKS, key, build)


def _seeded_derivatives(sym, inputs, xln, yhat, zs, seed):
    """``(d xln / d zs) seed`` and ``(d yhat / d zs) seed``, by the AD mode with fewer instructions.

    Reverse (one sweep per loop state and output, then the product with the
    seed; what every step had before, to the bit) or forward (one sweep per
    seed column, ``jtimes``; the same to rounding): the double pendulum's 8
    RK4 sub-steps along 1 state and 3 parameters took 36 148 instructions
    forward against 68 891, along all 7 states 78 256 against 69 467.
    """
    reverse = [ca.mtimes(ca.jacobian(xln, zs), seed), ca.mtimes(ca.jacobian(yhat, zs), seed)]
    if sym is not ca.SX or seed.size2() >= xln.numel() + yhat.numel():
        return reverse
    forward = [ca.jtimes(xln, zs, seed), ca.jtimes(yhat, zs, seed)]
    count = [ca.Function("d", inputs, outs).n_instructions() for outs in (reverse, forward)]
    return forward if count[1] < count[0] else reverse


def _sample_functions(model: PlantModel, dt: float, meas: tuple[int, ...], T: np.ndarray, n_state_dirs: int, *,
                      disc: Discretization, controller, delay_column: int | None, window: int):
    """One sample's residual and residual+sensitivity steps: ``(sym, res_step, jac_step, merged, work)``.

    ``res_step(xl, v, ym, wt, pb, q) -> (xl_next, r, yhat, u)`` and
    ``jac_step(xl, vec(S), v, ym, wt, pb, q[, dv]) -> (xl_next, vec(S_next), r, vec(Jr), u, yhat)``
    with ``p = pb + T q`` and ``S`` the sensitivity of the loop state to the
    ``n_state_dirs`` state directions and the ``T.shape[1]`` parameter
    directions (any ``T``: the free parameters of a fit, or seed directions).
    ``sym`` is the symbol class, ``merged`` builds ``jac_step`` with its
    common subexpressions merged (None: nothing to merge), ``work`` counts
    the SX instructions one sample of ``jac_step`` evaluates (0: MX).
    """
    sym, xl, v, p, xl_next, y, u = _step_expressions(model, dt, disc, controller, window)
    nl, nv, nq, nm = xl.numel(), v.numel(), T.shape[1], len(meas)
    nd = n_state_dirs + nq
    step = ca.Function("step", [xl, v, p], [xl_next, y[list(meas)] if nm else sym(0, 1), u])
    xls = sym.sym("xl", nl)
    vs = sym.sym("v", nv)
    ym = sym.sym("ym", nm)
    wt = sym.sym("wt", nm)
    pb = sym.sym("pb", model.np_)
    q = sym.sym("q", nq)
    p_expr = pb + ca.mtimes(ca.DM(T), q) if nq else pb
    xln, yhat, us = step(xls, vs, p_expr)
    r = wt * (ym - yhat)
    G_res = ca.Function("res_step", [xls, vs, ym, wt, pb, q], [xln, r, yhat, us])
    S = sym.sym("S", nl, nd)
    # one Jacobian of the step over [xl; q] (reverse mode, its sweeps shared by state and parameter
    # columns), times the seed [S; 0 I]: 33 % fewer instructions than separate state and parameter
    # Jacobians, and common subexpressions merged (ca.cse, once the chunk has paid for it) another 6 %
    # (Furuta, 7 parameters: 8151 against 12990)
    zs = ca.vertcat(xls, q)
    seed = ca.vertcat(S, ca.horzcat(sym(nq, n_state_dirs), sym.eye(nq)))
    jac_in = [xls, ca.vec(S), vs, ym, wt, pb, q]
    Sn, dyhat = _seeded_derivatives(sym, [xls, S, vs, pb, q], xln, yhat, zs, seed)
    dv = sym.sym("dv", nv) if delay_column is not None else None
    if dv is not None:
        col = n_state_dirs + delay_column
        Sn = Sn + ca.horzcat(sym.zeros(nl, col), ca.mtimes(ca.jacobian(xln, vs), dv), sym.zeros(nl, nd - col - 1))
        jac_in.append(dv)
    Jr = -ca.repmat(wt, 1, nd) * dyhat
    outs = [xln, ca.vec(Sn), r, ca.vec(Jr), us, yhat]  # yhat: a Jacobian evaluation simulates the outputs too
    G_jac = ca.Function("jac_step", jac_in, outs)
    sub = None
    if controller is None and sym is ca.SX and G_jac.n_instructions() > OUTLINE_INSTRUCTIONS:
        sub = _seeded_substep(model, disc, T, n_state_dirs, delay_column)
    if sub is not None:  # the RK4 sub-steps as calls of one seeded sub-step, the same state bit for bit
        xln, Sn = xls, ca.vec(S)
        for _ in range(disc.resolved(model).substeps):
            xln, Sn = sub(xln, Sn, vs, pb, q, *([] if dv is None else [dv]))
        outs[:2] = [xln, Sn]
        G_jac = ca.Function("jac_step", jac_in, outs)
        return sym, G_res, G_jac, None, G_jac.n_instructions() + disc.resolved(model).substeps * sub.n_instructions()
    # common subexpressions merged (the same bits): built only when the chunk has evaluated enough samples
    # to pay for it (pendid.compile.OnDemand's ``better``): on the double pendulum with a Coulomb friction
    # ca.cse took 0.83 s and cut 80 800 instructions to 68 138, 0.047 s per 1024-sample call in the VM
    merged = (lambda: ca.Function("jac_step", jac_in, ca.cse(outs))) if sym is ca.SX else None
    return sym, G_res, G_jac, merged, G_jac.n_instructions() if sym is ca.SX else 0


def _seeded_substep(model: PlantModel, disc: Discretization, T: np.ndarray, n_state_dirs: int,
                    delay_column: int | None) -> ca.Function | None:
    """One RK4 sub-step of the open-loop sample and its seeded sensitivity, a function never inlined.

    ``jac_substep(x, vec(S), v, pb, q[, dv]) -> (x_next, vec(S_next))`` over
    ``h / substeps`` (``v = [u; h]``), with ``S`` the sensitivity to the
    state directions and the parameter directions ``T`` (and, with a free
    input delay, ``dv`` the input's derivative in the delay's column).  The
    sample's step calls it ``substeps`` times: the same state, bit for bit,
    as the inlined step (:func:`pendid.discretization.rk4_substep`), the
    sensitivities the same to rounding (each sub-step's AD mode chosen on
    its own), and a C file ``substeps`` times shorter, which the compiler
    takes a fraction of the time over: the double pendulum's 8 sub-steps
    along 11 directions, 14 100 lines compiled at ``-O1`` in 1.6 s and
    24 us a sample, against 90 000 lines in 37 s and 26 us; in the VM
    15-35 % slower (each sub-step's seed product).  None where the step is
    not RK4 with sub-steps.
    """
    d = disc.resolved(model)
    if d.method != "rk4" or d.substeps < 2:
        return None
    nx, nu, nq = model.nx, model.nu, T.shape[1]
    nd = n_state_dirs + nq
    x, S, v = ca.SX.sym("x", nx, 1), ca.SX.sym("S", nx, nd), ca.SX.sym("v", nu + 1)
    pb, q = ca.SX.sym("pb", model.np_), ca.SX.sym("q", nq)
    p = pb + ca.mtimes(ca.DM(T), q) if nq else pb
    x_next = rk4_substep(model.f, x, v[:nu], p, v[nu] / d.substeps)
    zs = ca.vertcat(x, q)
    seed = ca.vertcat(S, ca.horzcat(ca.SX(nq, n_state_dirs), ca.SX.eye(nq)))
    ins = [x, ca.vec(S), v, pb, q]
    if delay_column is not None:  # the input's derivative in the delay's column, through every sub-step
        dv = ca.SX.sym("dv", nu + 1)
        col = n_state_dirs + delay_column
        zs = ca.vertcat(zs, v)
        seed = ca.vertcat(seed, ca.horzcat(ca.SX(nu + 1, col), dv, ca.SX(nu + 1, nd - col - 1)))
        ins.append(dv)
    S_next = _seeded_derivatives(ca.SX, ins, x_next, ca.SX(0, 1), zs, seed)[0]
    return ca.Function("jac_substep", ins, ca.cse([x_next, ca.vec(S_next)]), {"never_inline": True})


def _build_chunk_functions(
    model: PlantModel, dt: float, length: int, meas: tuple[int, ...], T: np.ndarray, n_state_dirs: int, *,
    disc: Discretization, controller, jit: bool | str, notes: list[str], delay_column: int | None, window: int,
) -> ChunkFunctions:
    """The sample steps of :func:`_sample_functions` mapped over ``length`` samples and compiled."""
    sym, G_res, G_jac, merged, instructions = _sample_functions(
        model, dt, meas, T, n_state_dirs, disc=disc, controller=controller, delay_column=delay_column, window=window
    )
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
    acc_r = mapaccum(G_res, "res_acc", L)
    XLh, R, Ys, Us = acc_r(XL0, V, Ym, Wt, ca.repmat(Pb, 1, L), ca.repmat(Q, 1, L))
    res_fun = ca.Function(
        f"pendid_res_{L}", [XL0, V, Ym, Wt, Pb, Q], [ca.densify(XLh), ca.densify(R), ca.densify(Ys), ca.densify(Us)]
    )
    ins = [XL0, S0, V, Ym, Wt, Pb, Q]
    args = [XL0, S0, V, Ym, Wt, ca.repmat(Pb, 1, L), ca.repmat(Q, 1, L)]
    if delay_column is not None:
        dV = ca.MX.sym("dV", nv, L)
        ins.append(dV)
        args.append(dV)

    def jacobian_chunk(G: ca.Function) -> ca.Function:
        out = accumulate_to_end(G, "jac_acc", args, 2, L)
        return ca.Function(f"pendid_jac_{L}", ins, [ca.densify(o) for o in out])

    funs = ChunkFunctions(residual=res_fun, jacobian=jacobian_chunk(G_jac), length=L, n_state_dirs=n_state_dirs,
                          instructions=instructions, mode=jit, notes=notes,
                          res_instructions=G_res.n_instructions() if sym is ca.SX else 0,
                          merged=None if merged is None else (lambda: jacobian_chunk(merged())))
    if jit is True:  # compiled now, as asked
        funs._caller("res"), funs._caller("jac")
    return funs


def chain_chunk(S: np.ndarray, n0: int, Se: np.ndarray, Jk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One chunk's derivatives chained onto the sensitivity at its start: ``(rows, S at its end)``.

    The chunk was differentiated from its own start state, along every loop
    state and every parameter direction: ``Se = [Phi Psi]`` (end state, shape
    ``(nl, nl + nq)``) and ``Jk = [Jx Jq]`` (its rows).  With ``S`` the
    sensitivity at its start (``(nl, n0 + nq)``: ``n0`` state-only directions,
    then the parameter ones), ``rows = Jx S + [0 Jq]`` and ``S_end = Phi S + [0 Psi]``.
    Plain loops (``einsum``), no BLAS: the same bits whatever the BLAS threads.
    """
    nl = S.shape[0]
    J = np.einsum("ij,jk->ik", Jk[:, :nl], S)
    J[:, n0:] += Jk[:, nl:]
    S_next = np.einsum("ij,jk->ik", Se[:, :nl], S)
    S_next[:, n0:] += Se[:, nl:]
    return J, S_next
