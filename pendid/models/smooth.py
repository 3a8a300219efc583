"""Smooth forms of non-smooth functions, for models written as CasADi expressions.

Gauss-Newton needs residuals that are differentiable in the states and the
parameters; a hard ``sign`` or ``min/max`` clamp has a Jacobian that is zero or
undefined where it matters.  These are the smooth replacements the built-in
rigs use (seed 001's current limiter and dry frictions in
:mod:`pendid.models.double_pendulum_cart`); a rig defined outside the package
can use them the same way.
"""

from __future__ import annotations

import casadi as ca

__all__ = ["softplus", "smooth_clamp", "smooth_sign"]


def softplus(y: ca.SX) -> ca.SX:
    """``ln(1 + exp(y))`` without overflow: ``max(y, 0) + ln(1 + exp(-|y|))``.

    The two parts are not smooth alone, but their sum is; automatic
    differentiation gives its exact derivative ``1 / (1 + exp(-y))`` for every
    ``y != 0`` (and 1/2 or the one-sided value at ``y = 0`` exactly).
    """
    return ca.fmax(y, 0.0) + ca.log1p(ca.exp(-ca.fabs(y)))


def smooth_clamp(z: ca.SX, limit: ca.SX, sharpness: float) -> ca.SX:
    """Smooth saturation of ``z`` to ``(-limit, limit)``: a softplus clamp.

    ``sat(z) = z - (softplus(2 k (z - L)) - softplus(-2 k (z + L))) / (2 k)``,
    the same function as ``(ln cosh(k (z + L)) - ln cosh(k (z - L))) / (2 k)``,
    written so that it is exact to rounding inside the limit and does not
    overflow for large demands.

    Why this form and not ``L tanh(z / L)``: a limiter such as seed 001's is a
    hard saturation (a Simulink saturation block, seed 001 Appendix D.1), linear
    up to the limit; ``tanh`` bends early (``8 tanh(4/8) = 3.70`` A for a 4 A
    demand, 24 % low at the knee), which would bias identified gains.  The
    softplus clamp has slope ``(tanh(k(z+L)) - tanh(k(z-L))) / 2``: 1 to within
    ``exp(-2 k (L - |z|))`` inside the limit, strictly positive (monotone), and
    ``|sat(z)| < L`` for every ``z``; it is within ``ln(2) / (2 k)`` of the hard
    clamp at the knee.  It is infinitely differentiable in ``z`` and in ``L``
    (Gauss-Newton needs both), never divides by ``L`` and is exactly 0 for
    ``L = 0`` (with ``2 k`` a power of two the two softplus terms cancel to
    ``z`` exactly).

    Parameters
    ----------
    z : casadi.SX
        Value to clamp (for seed 001 the demanded current, A).
    limit : casadi.SX
        Limit ``L >= 0``, in the units of ``z``.
    sharpness : float
        ``k`` in 1/z-units; the knee is about ``1 / k`` wide.

    Returns
    -------
    casadi.SX
        The clamped value, in the units of ``z``.
    """
    k2 = 2.0 * float(sharpness)
    return z - (softplus(k2 * (z - limit)) - softplus(-k2 * (z + limit))) / k2


def smooth_sign(v: ca.SX, scale: float) -> ca.SX:
    """Smoothed ``sign(v)``: ``tanh(v / scale)`` (``scale`` in the units of ``v``)."""
    return ca.tanh(v / scale)
