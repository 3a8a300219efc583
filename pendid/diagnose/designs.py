"""Candidate enumeration: the variants (evaluation points, secants, signs) that test each effect at the base fit.

See the module docstring of :mod:`pendid.diagnose.score` for the designs of
effects whose Jacobian vanishes at the neutral point.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from pendid.effects import effect_info

if TYPE_CHECKING:  # pragma: no cover
    from pendid.diagnose.linearization import BaseLinearization

__all__ = ["Variant", "designs", "DELAY_PROBE", "STRIBECK_GRID", "SATURATION_FRACTIONS"]

#: delay at which the input-delay derivative is taken, in samples (one-sided derivative at zero)
DELAY_PROBE = 1e-6
#: Stribeck velocities (rad/s or m/s) at which the stiction derivative is taken
STRIBECK_GRID = (0.03, 0.1, 0.3, 1.0)
#: saturation limits tried, as fractions of the largest input magnitude
SATURATION_FRACTIONS = (0.5, 0.7, 0.9)


# ------------------------------------------------------------ designs
@dataclass(frozen=True)
class Variant:
    """One way of testing a candidate: its columns at one or two evaluation points.

    Attributes
    ----------
    label : str
        How the point differs from neutral (for reports), e.g. ``vs_arm = 0.1 rad/s``.
    points : tuple of (dict, tuple of str)
        Evaluation points: effect parameter values (others neutral) and the
        parameters differentiated there (one column each).  A point must
        leave the model at the base model (a Stribeck velocity while
        ``Fst = 0``, a rest position while ``k = 0``).
    secants : tuple of (str, float)
        Secant columns ``(yhat(trial) - yhat(neutral)) / (trial - neutral)``.
    signs : tuple of int
        Per column: +1 when the coefficient must be >= 0, -1 when <= 0, 0 free.
    starts : callable
        Linearised coefficients (one per column) -> start values of the
        effect's parameters for the refit.
    """

    label: str
    points: tuple = ()
    secants: tuple = ()
    signs: tuple = ()
    starts: Callable[[np.ndarray], dict] | None = None


def _max_input(base: BaseLinearization, name: str | None) -> float:
    model = base.model
    j = 0 if name is None else model.input_index(name)
    vals = [np.nanmax(np.abs(s.u[:, j])) for s in base.sens if s.u.size]
    return float(max(vals)) if vals else 0.0


def designs(name: str, base: BaseLinearization) -> list[Variant]:
    """The variants that test effect ``name`` on the base model (see the module docstring)."""
    model = base.model
    info = effect_info(name, model)
    params = {q.name: q for q in info.parameters}
    pn = list(info.parameter_names)
    kind = info.kind
    neutral = {q.name: q.nominal for q in info.parameters}

    def clip(name_, value):
        q = params[name_]
        return float(min(max(value, q.lower), q.upper))

    if kind in ("coulomb_friction", "viscous_friction", "input_deadzone"):
        p0 = pn[0]
        return [Variant("at neutral", (({}, (p0,)),), (), (+1,), lambda c, p0=p0: {p0: clip(p0, c[0])})]
    if kind in ("input_sign", "output_sign"):
        p0 = pn[0]
        return [Variant("at neutral", (({}, (p0,)),), (), (-1,), lambda c, p0=p0: {p0: clip(p0, 1.0 + c[0])})]
    if kind == "stiction":
        fst, vs = pn[:2]  # the third, the sign's smoothing width, stays at its value
        out = []
        for v in STRIBECK_GRID:
            v = clip(vs, v)
            out.append(
                Variant(f"{vs} = {v:g} {params[vs].unit}", (({vs: v}, (fst,)),), (), (+1,),
                        lambda c, v=v: {fst: clip(fst, c[0]), vs: v})
            )
        return out
    if kind == "spring":
        k, rest = pn
        bound = params[rest].upper
        q1 = min(1.0, bound)

        def spring_start(c, k=k, rest=rest, q1=q1):
            # columns: d/dk at q_rest = 0 (force -q) and at q_rest = q1 (force -(q - q1)):
            # a (-q) + b (-(q - q1)) = -(a + b) q + b q1 = -k (q - q_rest)
            stiff = float(c[0] + c[1])
            if stiff <= 0:
                return {k: clip(k, 0.0), rest: 0.0}
            return {k: clip(k, stiff), rest: clip(rest, c[1] * q1 / stiff)}

        return [Variant(f"d/d{k} at {rest} = 0 and {q1:g} {params[rest].unit}", (({}, (k,)), ({rest: q1}, (k,))),
                        (), (0, 0), spring_start)]
    if kind == "input_saturation":
        c = pn[0]
        umax = _max_input(base, info.target)
        if not umax > 0:
            return []
        out = []
        for f in SATURATION_FRACTIONS:
            trial = clip(c, 1.0 / (f * umax))
            out.append(
                Variant(f"u_max = {f:g} max|u| = {1.0 / trial:.4g}", (), ((c, trial),), (+1,),
                        lambda coef, trial=trial: {c: trial})
            )
        return out
    if kind == "input_delay":
        tau = pn[0]
        dt = min(r.dt for r in base.runs)
        probe = DELAY_PROBE * dt
        return [Variant("one-sided at 0", (({tau: probe}, (tau,)),), (), (+1,), lambda c: {tau: clip(tau, c[0])})]
    # input_gain, output_offset and any effect without a special design: tangents at neutral, two-sided
    return [Variant("at neutral", (({}, tuple(pn)),), (), tuple(0 for _ in pn),
                    lambda c: {n_: clip(n_, neutral[n_] + c[i]) for i, n_ in enumerate(pn)})]
