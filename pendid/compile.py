"""Compiling CasADi functions to machine code, and calling them without copies.

One helper for every compiled function of pendid: identify's chunk functions
(:mod:`pendid.identify.chunks`) and the Kalman filter's step
(:mod:`pendid.estimate.ekf`).

Compile
-------
:func:`compile_function` builds a CasADi ``Function`` with CasADi's JIT: the
function is generated as C, compiled by the system's C compiler (``gcc -O2``
through CasADi's ``shell`` compiler) in the temporary directory, loaded back,
and the files removed (:func:`jit_options`).  When compilation fails (no
compiler, or a function with no C code such as a CVODES step) the caller
chooses: a note and CasADi's virtual machine (identify: JIT is an
optimisation chosen by work), or a :class:`~pendid.errors.ConfigError` (the
filter: JIT was asked for in the config).

Call
----
:class:`ZeroCopy` evaluates a dense function on numpy arrays through
:meth:`casadi.Function.buffer`: arguments and results are read and written
in place, no ``DM`` conversion per call.  :func:`evaluate` is the shaped form
(2-D arrays in, 2-D arrays out) with the ordinary call as fallback for
sparse signatures.
"""

from __future__ import annotations

import logging
import os
import tempfile
import time
from typing import Sequence

import casadi as ca
import numpy as np

from pendid import progress
from pendid.errors import ConfigError

__all__ = ["jit_options", "compile_function", "compile_copy", "ZeroCopy", "evaluate"]

log = logging.getLogger(__name__)  # phases for `pendid -v`


def jit_options() -> dict:
    """CasADi JIT options: gcc -O2 through the shell compiler, temporary files in the temp directory."""
    tmp = tempfile.gettempdir()
    return {
        "jit": True,
        "compiler": "shell",
        "jit_name": "pendid_jit",
        "jit_temp_suffix": True,
        "jit_cleanup": True,
        "jit_options": {"flags": ["-O2"], "verbose": False, "directory": tmp + os.sep},
    }


def compile_function(
    name: str,
    ins: Sequence,
    outs: Sequence,
    *,
    jit: bool = True,
    notes: list[str] | None = None,
    names_in: Sequence[str] | None = None,
    names_out: Sequence[str] | None = None,
) -> tuple[ca.Function, float]:
    """A CasADi function of symbols ``ins`` -> expressions ``outs``, JIT-compiled when ``jit``.

    Parameters
    ----------
    name : str
        Function name.
    ins, outs : sequence of casadi.SX or casadi.MX
        Inputs (symbols) and outputs (expressions).
    jit : bool
        Compile to machine code (otherwise CasADi's virtual machine).
    notes : list of str, optional
        Where a failed compilation is reported, the virtual machine then used;
        without it a failed compilation raises.
    names_in, names_out : sequence of str, optional
        Names of the inputs and outputs.

    Returns
    -------
    fun : casadi.Function
    compile_time : float
        Wall time of the compilation, s (0 when not compiled).

    Raises
    ------
    ConfigError
        Compilation failed and no ``notes`` list was given.
    """
    named = () if names_in is None else (list(names_in), list(names_out))
    if jit:
        t0 = time.perf_counter()
        log.info("compiling %s to machine code (gcc -O2)", name)
        try:
            with progress.phase(f"compiling {name}"):
                fun = ca.Function(name, list(ins), list(outs), *named, jit_options())
            log.info("compiled %s in %.1f s", name, time.perf_counter() - t0)
            return fun, time.perf_counter() - t0
        except Exception as exc:  # compiler missing or failing, or no C code for the function
            reason = str(exc).strip().splitlines()
            reason = reason[-1][:160] if reason else type(exc).__name__
            if notes is None:
                raise ConfigError(f"jit: compiling {name} to machine code failed ({reason}); set jit: false") from None
            notes.append(f"JIT compilation of {name} failed ({str(exc).splitlines()[0][:120]}); using CasADi's VM")
    return ca.Function(name, list(ins), list(outs), *named), 0.0


def compile_copy(fun: ca.Function, *, notes: list[str] | None = None) -> ca.Function:
    """``fun`` rebuilt on fresh symbols and JIT-compiled (:func:`compile_function`), names kept."""
    ins = fun.sx_in() if fun.is_a("SXFunction") else fun.mx_in()
    out, _ = compile_function(
        fun.name(), ins, fun.call(ins), notes=notes,
        names_in=[fun.name_in(i) for i in range(fun.n_in())],
        names_out=[fun.name_out(i) for i in range(fun.n_out())],
    )
    return out


class ZeroCopy:
    """Zero-copy calls of a CasADi function with dense inputs and outputs (``Function.buffer``).

    Arguments are numpy arrays whose C-order memory is the column-major
    (CasADi) layout of the input, e.g. an ``(L, nv)`` array for an ``nv x L``
    input; outputs come back flat, column-major.
    """

    def __init__(self, fun: ca.Function):
        self.fun = fun
        self.buf, self.trigger = fun.buffer()
        self.sizes = [fun.nnz_out(i) for i in range(fun.n_out())]

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        keep = [np.ascontiguousarray(a, dtype=float) for a in args]
        for i, a in enumerate(keep):
            self.buf.set_arg(i, memoryview(a.reshape(-1)))
        outs = [np.empty(n) for n in self.sizes]
        for i, o in enumerate(outs):
            self.buf.set_res(i, memoryview(o))
        self.trigger()
        return outs


def evaluate(fun: ca.Function, args: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Evaluate a CasADi function on numpy arrays of its input shapes; outputs in their shapes.

    Dense signatures go through :class:`ZeroCopy` (about 0.1 s saved per
    50 000 filter samples over the ordinary call); sparse ones through the
    ordinary call.
    """
    dense = all(fun.sparsity_in(i).is_dense() for i in range(fun.n_in())) and all(
        fun.sparsity_out(i).is_dense() for i in range(fun.n_out())
    )
    if not dense or not hasattr(fun, "buffer"):
        return [np.array(r, dtype=float) for r in fun.call([ca.DM(np.asarray(a, dtype=float)) for a in args])]
    # column-major (rows, cols) storage = C-order storage of the (cols, rows) transpose
    ins = [np.asarray(a, dtype=float).reshape(fun.size_in(i), order="F").T for i, a in enumerate(args)]
    flat = ZeroCopy(fun)(*ins)
    return [o.reshape(fun.size2_out(i), fun.size1_out(i)).T for i, o in enumerate(flat)]
