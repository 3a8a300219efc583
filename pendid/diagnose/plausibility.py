"""Whether a fit ended where its numbers can be used: its iteration limit, a bound, a rebuilt base model.

A refit that stopped at its iteration limit has not converged: its values
are where the fitter happened to be.  A refit that moves the base model's
own parameters far has not added a correction, it has rebuilt the model
around the effect (on real QUBE runs with the pendulum angle reversed, the
fallback fit ended at Rm = 35-38 ohm, four times the maker's 8.4 ohm, and
the pendulum damping at 90 times nominal).  The rule, per free parameter of
the base model (the effect's own parameters are judged by the engine's
``stretched`` rule)::

    at a bound              the config's bound (parameters.<name>.lower/upper, else the model's)
    rebuilt                 value / reference outside [1 / REBUILD_FACTOR, REBUILD_FACTOR]
                            against both the fit it extends and the config's start value
                            (the preset with parameters.<name>.value), for parameters that
                            cannot change sign (lower bound >= 0), and the move larger than
                            3 standard deviations (Gauss-Newton) of the fit it extends

These are reported, in the verdict, ``diagnosis.md`` and ``diagnosis.json``
(``base_warnings``, each candidate's ``warnings``), not used to refuse a
refit: a base fit distorted by the effect it lacks is corrected by the
refit that adds it (a 17.5 ms input delay hidden in the virtual lab left
the base fit's Jp at its lower bound, and its refit moved Bp by a factor 3.4).

``REBUILD_FACTOR`` is 3: an effect that explains a misfit moves the base
parameters by a few per cent to tens of per cent (the benchmark's kept
effects: at most 30 %, the arm inertia absorbing a too narrow friction band,
issue 14); a factor 3 against both the base fit and the datasheet is a
parameter absorbing something the model lacks.  Damping coefficients of
the base fit itself often sit a factor 20-50 below their preset (the QUBE's
Br), which is why the base rung is compared with its start only for bounds
and the iteration limit; and a damping the base fit hardly determines may
move by a large factor without meaning anything (a spring refit on unedited
closed-loop QUBE runs, 1-7 s, moved the pendulum's Bp from 6.3e-5 to
8.1e-6 N m s/rad), which is why the move must also exceed three of the
base fit's standard deviations.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from pendid.diagnose.refit import Context, Fit

__all__ = ["FOLLOW_FIT", "REBUILD_FACTOR", "REBUILDS", "fit_warnings", "rebuilt", "unfollowed"]

#: an output whose simulation fits the runs of a role no better than their mean (mean fit % at or below this)
#: is not followed: the simulation has left the recorded motion (:func:`unfollowed`)
FOLLOW_FIT = 0.0

#: a base parameter moved by more than this factor (against both the extended fit and the config's start) is rebuilt
REBUILD_FACTOR = 3.0


def _config_bounds(ctx: "Context", fit: "Fit"):
    from pendid.identify.parameters import ParameterSet

    params = {k: v for k, v in ctx.parameters.items() if k in fit.model.parameter_names}
    return ParameterSet.build(fit.model, parameters=params, preset=ctx.preset)


def rebuilt(ctx: "Context", fit: "Fit", reference: "Fit") -> list[str]:
    """Base parameters of ``fit`` moved by more than :data:`REBUILD_FACTOR` from ``reference`` and from the start."""
    out = []
    ps = _config_bounds(ctx, fit)
    for name in fit.free:
        if name not in reference.model.parameter_names:
            continue  # an effect's parameter
        i = fit.model.parameter_index(name)
        if not ps.lower[i] >= 0:
            continue
        v = float(fit.values[i])
        refs = [reference.value(name), float(ps.values[i])]
        if not (v > 0 and all(r > 0 for r in refs)):
            continue  # a value at zero is a bound (fit_warnings says so), not a factor
        ratios = [v / r for r in refs]
        j = reference.model.parameter_index(name)
        std = reference.std_determined(j) if name in reference.free else float("nan")
        if np.isfinite(std) and abs(v - refs[0]) <= 3.0 * std:
            continue  # within what the fit it extends knows of it: a poorly determined damping, not a rebuild
        if all(not (1 / REBUILD_FACTOR <= q <= REBUILD_FACTOR) for q in ratios):
            q = fit.model.parameters[i]
            out.append(f"{name} = {v:.4g} {q.unit} ({_factor(ratios[0])} the fit it extends, "
                       f"{_factor(ratios[1])} its start value {refs[1]:.4g})")
    return out


#: the words that mark a rebuilt fit in :func:`fit_warnings`
REBUILDS = "the refit moves the base model far rather than correcting it"


def _factor(ratio: float) -> str:
    return f"{ratio:.3g} times" if ratio >= 1 else f"1/{1 / ratio:.3g} of"


def fit_warnings(ctx: "Context", fit: "Fit", reference: "Fit | None" = None) -> list[str]:
    """What makes ``fit``'s numbers unusable as they stand (empty: nothing), in words.

    ``reference``: the fit it extends (None for the base fit).
    """
    out = []
    if fit.status == "iteration limit":
        out.append("the fit stopped at its iteration limit (identify.max_iterations; a candidate's refit: "
                   "diagnose.refit_iterations) before converging")
    elif fit.status not in ("converged", "step too small"):
        out.append(f"the fit ended with status '{fit.status}'")
    ps = _config_bounds(ctx, fit)
    for name in fit.free:
        if reference is not None and name not in reference.model.parameter_names:
            continue  # an effect's own parameter: the engine's stretched rule
        i = fit.model.parameter_index(name)
        v, lo, hi = float(fit.values[i]), float(ps.lower[i]), float(ps.upper[i])
        width = hi - lo
        tol = 1e-6 * (width if np.isfinite(width) and width > 0 else max(1.0, abs(v)))
        if bool(fit.at_bound[i]) or abs(v - lo) <= tol or abs(hi - v) <= tol:
            side = "lower" if abs(v - lo) <= abs(hi - v) else "upper"
            out.append(f"{name} ends at its {side} bound {v:.4g} {fit.model.parameters[i].unit}")
    if reference is not None:
        moved = rebuilt(ctx, fit, reference)
        if moved:
            out.append(f"{REBUILDS}: " + "; ".join(moved))
    return out


def unfollowed(fit: "Fit") -> list[str]:
    """Where the simulation of ``fit`` does not follow its runs, in words (empty: it follows them).

    Per role (training, validation), the outputs whose mean fit % over the
    role's runs is at or below :data:`FOLLOW_FIT`, or not finite (a simulation
    that diverged): a prediction no better than the runs' mean.  A closed-loop
    simulation of long runs can leave the recorded motion for good (four
    real 19 s QUBE-Servo 2 runs: validation fit theta -35 432 %, issue 14);
    every effect refitted to such a simulation is judged by how much of it
    it rescues, not by what the rig does.  By prediction error the fits
    are of one-step predictions, which follow the runs by construction:
    nothing is said.
    """
    if fit.objective == "prediction_error":
        return []
    out = []
    for role, label in (("train", "training"), ("validation", "validation")):
        bad = [f"{name} {value:.0f} %" if np.isfinite(value) else f"{name} diverges"
               for name, value in fit.mean_fit(role).items() if not value > FOLLOW_FIT]
        if bad:
            out.append(f"{label} fit " + ", ".join(bad))
    return out
