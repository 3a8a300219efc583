"""One meaning of a continuous input delay ``tau_delay`` in discrete time.

Definition
----------
A recorded input ``u[k]`` is held over ``[t_k, t_{k+1})`` (zero-order hold on
the recorded time stamps; the first input is taken as held before ``t_0``).
A plant with input delay ``d >= 0`` s sees ``u_held(t - d)``.  Every
discrete-time simulator in pendid applies over the sample interval
``[t_k, t_{k+1})``, of length ``h_k``, the constant input

    u_d[k] = (1 / h_k) * integral from t_k to t_{k+1} of u_held(t - d) dt,

the *mean* of the delayed held input over the interval.  On a uniform grid
of step ``dt``, with ``d / dt = j + f`` (``j`` whole, ``0 <= f < 1``), this is
linear interpolation between samples::

    u_d[k] = (1 - f) u[k - j] + f u[k - j - 1],

and for a whole number of samples (``f = 0``) it is the held input itself,
exactly.  It is continuous and piecewise linear in ``d``; its derivative
with respect to ``d`` is taken from the right at the kinks (so a delay that
starts at 0 has a gradient).  The delay's upper bound ``max_delay`` sets how
many past samples are kept; a delay beyond it holds the oldest kept input.

The virtual lab (:mod:`pendid.lab.plant`) integrates finer than one sample and
applies the delay exactly within the zero-order hold
(:func:`delayed_pieces`: each interval split where the delayed input
switches).  The interval means of those pieces are :func:`delayed_inputs`;
the two coincide when the delay is a whole number of samples.

Functions
---------
:func:`delayed_inputs`
    ``u_d`` for a whole run, CasADi (the delay may be a symbol).
:func:`delayed_input_and_derivative`
    ``u_d`` and ``d u_d / d d`` for a whole run, numpy.
:func:`buffered_delayed_input`
    ``u_d`` at one sample from buffers of past inputs and intervals (closed
    loop, where the input is computed sample by sample).
:func:`delayed_pieces`
    The exact delayed held input over one interval (the virtual lab).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

__all__ = [
    "delay_window",
    "sample_intervals",
    "delayed_inputs",
    "delayed_input_and_derivative",
    "buffered_delayed_input",
    "delayed_pieces",
]

#: start of the oldest kept input's hold, relative to the current sample, s ("minus infinity")
_PAST = -1e9


def delay_window(max_delay: float, min_interval: float) -> int:
    """Number of inputs (the current one and earlier) needed for delays up to ``max_delay`` s."""
    return int(math.ceil(max(float(max_delay), 0.0) / float(min_interval))) + 2


def sample_intervals(times_or_dt, n: int) -> np.ndarray:
    """Length of each sample interval ``h_k``, shape (n,), s; the last repeats the one before.

    ``times_or_dt`` is a uniform step (float) or the ``n`` sample instants.
    """
    if np.ndim(times_or_dt) == 0:
        return np.full(n, float(times_or_dt))
    t = np.asarray(times_or_dt, dtype=float).reshape(-1)
    if t.size != n:
        raise ValueError(f"sample_intervals: expected {n} instants, found {t.size}")
    h = np.diff(t)
    return np.append(h, h[-1] if h.size else 0.0)


def _window(h: np.ndarray, W: int) -> tuple[np.ndarray, np.ndarray]:
    """Start and end, relative to ``t_k``, of the hold of input ``k - j`` (``j = 0 .. W-1``), shape (W, N) each.

    Before the first sample the first input is held (its interval repeated
    backwards); the oldest kept input is held back to "minus infinity".
    """
    t = np.concatenate([[0.0], np.cumsum(h)])  # t_0 .. t_N (t_N: end of the last interval)
    rows = [_window_row(h, t, j, W) for j in range(W)]
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])


def _window_row(h: np.ndarray, t: np.ndarray, j: int, W: int) -> tuple[np.ndarray, np.ndarray]:
    """Row ``j`` of :func:`_window` (``t``: the interval ends ``t_0 .. t_N``)."""
    n = h.size
    k = np.arange(n)
    i = k - j
    start = _PAST if j == W - 1 else np.where(i >= 0, t[np.clip(i, 0, n)], i * h[0]) - t[k]
    end = np.where(i + 1 >= 0, t[np.clip(i + 1, 0, n)], (i + 1) * h[0]) - t[k]
    return np.broadcast_to(start, (n,)), end


def _reached(h: np.ndarray, d: float, W: int) -> list[int]:
    """The ``j`` of :func:`_window` whose holds can overlap ``[t_k - d, t_{k+1} - d)`` for some ``k``.

    The hold of input ``k - j`` lies within ``[-j h_max, -(j - 1) h_min]``
    of ``t_k`` (the backward extension repeats ``h_0``), so only
    ``d / h_max - 1 < j < d / h_min + 1`` can overlap; two more on each side
    cover the kink tolerance, and the oldest (``W - 1``, held back to minus
    infinity) is always kept.  Every other ``j`` has weight and derivative
    exactly zero.
    """
    hmin, hmax = float(np.min(h)), float(np.max(h))
    lo = max(0, int(math.floor(d / hmax)) - 2)
    hi = min(W - 2, int(math.ceil(d / hmin)) + 2)
    return [*range(lo, hi + 1), W - 1]


def _shifted(U: np.ndarray, j: int) -> np.ndarray:
    """``U[:, max(k - j, 0)]`` for every ``k`` (numpy, ``nu x N``)."""
    idx = np.clip(np.arange(U.shape[1]) - j, 0, None)
    return U[:, idx]


#: relative distance (of the interval) within which a delay counts as on a kink (rounding of time stamps)
_KINK = 1e-9


def _clamp(x, s, e, tol):
    """``min(max(x, s), e)`` whose AD derivative in ``x`` is the one from below at the kinks (within ``tol``)."""
    return ca.if_else(x > s + tol, ca.if_else(x <= e + tol, x, e), s)


def _clamp_np(x, s, e, tol):
    """:func:`_clamp` in numpy: value and derivative in ``x`` (from below)."""
    inside = (x > s + tol) & (x <= e + tol)
    return np.where(inside, x, np.where(x > e + tol, e, s)), inside.astype(float)


def _nonnegative(delay):
    """``max(delay, 0)`` whose derivative at 0 is 1 (from the right)."""
    return ca.if_else(delay >= 0, delay, 0)


def delayed_inputs(U, delay, times_or_dt, max_delay: float):
    """The delayed input ``u_d`` of a whole run (module docstring), as a CasADi expression.

    Parameters
    ----------
    U : casadi.DM, SX or MX, shape (nu, N)
        Held inputs, one column per sample.
    delay : float or casadi symbol
        Delay in s.
    times_or_dt : float or ndarray, shape (N,)
        Uniform sampling period, or the sample instants (s).
    max_delay : float
        Largest delay the window must hold (the delay parameter's upper bound), s.
    """
    n = U.shape[1]
    h = sample_intervals(times_or_dt, n)
    W = delay_window(max_delay, float(np.min(h)))
    S, E = _window(h, W)
    d = _nonnegative(delay)
    hr = ca.DM(h).T
    tol = _KINK * hr
    out = 0
    for j in range(W):
        s, e = ca.DM(S[j]).T, ca.DM(E[j]).T
        w = (_clamp(hr - d, s, e, tol) - _clamp(-d, s, e, tol)) / hr
        if j == 0:
            shifted = U
        else:
            pad = ca.repmat(U[:, 0], 1, min(j, n))
            shifted = ca.horzcat(pad, U[:, : n - j]) if n > j else pad[:, :n]
        out = out + ca.repmat(w, U.shape[0], 1) * shifted
    return out


def delayed_input_and_derivative(U: np.ndarray, delay: float, times_or_dt, max_delay: float):
    """Delayed input and its (right) derivative with respect to the delay, row-major ``(N, nu)`` each.

    The values are those of :func:`delayed_inputs`, in numpy (no CasADi
    call: identification recomputes them at every trial delay).
    """
    U = np.asarray(U, dtype=float)
    n = U.shape[0]
    h = sample_intervals(times_or_dt, n)
    W = delay_window(max_delay, float(np.min(h)))
    t = np.concatenate([[0.0], np.cumsum(h)])
    d = max(float(delay), 0.0)
    Ut = U.T
    val = np.zeros_like(Ut)
    der = np.zeros_like(Ut)
    tol = _KINK * h
    for j in _reached(h, d, W):  # the others add exact zeros
        S, E = _window_row(h, t, j, W)
        a, da = _clamp_np(h - d, S, E, tol)
        b, db = _clamp_np(-d, S, E, tol)
        w = (a - b) / h
        dw = (db - da) / h
        Uj = _shifted(Ut, j)
        val += w * Uj
        der += dw * Uj
    return val.T, der.T


def buffered_delayed_input(u_buf, h_buf, h, delay):
    """``u_d`` at one sample from buffers (CasADi), the closed-loop form of :func:`delayed_inputs`.

    Parameters
    ----------
    u_buf : casadi expression, shape (nu, W)
        The current input and the ``W - 1`` before it, newest first.
    h_buf : casadi expression, shape (W - 1,)
        Lengths of the ``W - 1`` intervals before the current one, newest first, s.
    h : float or casadi expression
        Length of the current interval, s.
    delay : float or casadi expression
        Delay in s.
    """
    W = u_buf.shape[1]
    d = _nonnegative(delay)
    tol = _KINK * h
    out = 0
    start, end = 0, h
    for j in range(W):
        if j > 0:
            end = start
            start = start - h_buf[j - 1]
        s = _PAST if j == W - 1 else start
        w = (_clamp(h - d, s, end, tol) - _clamp(-d, s, end, tol)) / h
        out = out + w * u_buf[:, j]
    return out


def delayed_pieces(t: np.ndarray, U: np.ndarray, k: int, delay: float) -> list[tuple[float, np.ndarray]]:
    """Spans and inputs over ``[t_k, t_{k+1})`` of the held input delayed *exactly* by ``delay`` s.

    The input commanded at ``t_j`` reaches the plant at ``t_j + delay``;
    before the first one arrives, the first input is held.  The spans' mean
    of the inputs is :func:`delayed_inputs` at sample ``k``.
    """
    ta, tb = t[k], t[k + 1]
    eps = 1e-12 * max(1.0, abs(tb))
    arrivals = t[: k + 1] + delay
    inside = arrivals[(arrivals > ta + eps) & (arrivals < tb - eps)]
    bounds = [ta, *inside.tolist(), tb]
    pieces = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        j = int(np.searchsorted(arrivals, a + eps, side="right")) - 1
        pieces.append((b - a, U[max(j, 0)]))
    return pieces
