"""Whether a refitted candidate is kept: validation gain, criterion drop, a neutral or stretched effect, a sign.

The rules of step 4 of :mod:`pendid.diagnose.engine` (its docstring has the
whole loop), on one refitted candidate against the current rung.  A sign
refitted near 0 is not a reversal (:data:`REVERSED_SIGN`), and a refit whose
own simulation does not follow the runs is never kept
(:func:`pendid.diagnose.plausibility.unfollowed`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from pendid.diagnose.config import DiagnoseConfig
from pendid.diagnose.plausibility import fit_warnings, unfollowed
from pendid.diagnose.refit import Context, Fit
from pendid.effects import effect_info

if TYPE_CHECKING:
    from pendid.diagnose.engine import Candidate

__all__ = ["decide", "effect_contribution", "criterion_value", "not_reversed", "SIGN_KINDS", "REVERSED_SIGN"]


def criterion_value(fit: Fit, which: str) -> float:
    return fit.bic if which == "bic" else fit.aic


def _neutral(fit: Fit, effect: str) -> bool:
    """True when the effect's main parameter (its first) stayed at its neutral value: the effect is unused.

    (The others -- a Stribeck velocity, a rest position -- do nothing while the main one is neutral.)
    """
    q = effect_info(effect, fit.model).parameters[0]
    v = fit.value(q.name)
    width = q.upper - q.lower
    scale = width if np.isfinite(width) and width > 0 else max(abs(q.nominal), 1.0)
    return abs(v - q.nominal) <= 1e-6 * scale


def effect_contribution(ctx: Context, fit: Fit, effect: str) -> float:
    """Relative fall of the validation SSE that ``effect`` itself brings in ``fit``.

    ``1 - SSE_v(fit) / SSE_v(fit with the effect's parameters back at neutral)``:
    the other parameters stay at the extended fit's values, so a refit that
    only moved the base parameters (a better optimum of the base model, or
    noise) contributes nothing.
    """
    from pendid.diagnose.refit import residual_groups, reconcile_x0, simulate_fit

    if fit.objective == "prediction_error":  # the validation runs' innovations instead of their simulation
        from pendid.diagnose.likelihood import likelihood_contribution

        return likelihood_contribution(ctx, fit, effect)
    values = fit.values.copy()
    for q in effect_info(effect, fit.model).parameters:
        values[fit.model.parameter_index(q.name)] = q.nominal
    y_sim = simulate_fit(ctx, fit.model, values, reconcile_x0(ctx, fit.model, values, fit.x0))
    sse0 = float(sum(g[3] for g in residual_groups(fit.model, ctx.validation, y_sim, ctx.weights)))
    if not np.isfinite(sse0):
        return 1.0 if np.isfinite(fit.validation_sse) else float("nan")
    return 1.0 - fit.validation_sse / sse0 if sse0 > 0 else float("nan")


SIGN_KINDS = ("input_sign", "output_sign")


def _stretched(fit: Fit, effect: str) -> str:
    """Why an effect is stretched to mimic something else ('' when it is not).

    A parameter of the effect that ends at a bound other than its neutral value
    (a sign at -1 excepted: that is a reversed sign), or whose 95 % interval is
    wider than its whole range, means the data use the effect for something
    it is not: a spring with a vanishing stiffness and its rest position at the
    bound, or anywhere within +-9 rad, is a constant force, not a spring.
    """
    info = effect_info(effect, fit.model)
    out = []
    for q in info.parameters:
        i = fit.model.parameter_index(q.name)
        std = fit.std_determined(i)  # Gauss-Newton: whether the data determine it at all
        if np.isfinite(std) and 2 * 1.96 * std > q.upper - q.lower:
            out.append(f"{q.name} is undetermined (95 % interval ±{1.96 * std:.3g} {q.unit}, wider than its range)")
            continue
        if not fit.at_bound[i]:
            v = fit.values[i]
            width = q.upper - q.lower
            if not (np.isfinite(width) and min(abs(v - q.lower), abs(q.upper - v)) <= 1e-6 * width):
                continue
        v = fit.values[i]
        if abs(v - q.nominal) <= 1e-9 * max(1.0, abs(q.nominal)):
            continue  # at its neutral bound: handled by _neutral
        if info.kind in SIGN_KINDS and v <= q.lower:
            continue
        side = "lower" if abs(v - q.lower) <= abs(q.upper - v) else "upper"
        out.append(f"{q.name} ends at its {side} bound {v:.4g} {q.unit}")
    if not out:
        return ""
    text = "stretched to mimic something else (" + "; ".join(out) + ")"
    if info.kind == "spring":
        text += ": a constant force on the joint, which the library does not have, would fit"
    return text


#: a refitted sign at or below this is a reversal (nearer -1 than 0); above it, not
REVERSED_SIGN = -0.5


def not_reversed(fit: Fit, effect: str) -> str:
    """Why a refitted sign effect is not a reversal ('' when it is: the sign at or below :data:`REVERSED_SIGN`).

    A sign refitted near 0 is a model that stops predicting the output (or
    stops driving the plant): what a fit does with an output it cannot
    follow (real QUBE runs simulated closed loop over 19 s, issue 14, gave
    ``y_sign_alpha`` = +0.0008), not a sensor wired the other way round.
    """
    info = effect_info(effect, fit.model)
    name = info.parameter_names[0]
    s = fit.value(name)
    if s <= REVERSED_SIGN:
        return ""
    if s < -REVERSED_SIGN:  # between -0.5 and +0.5: nearer 0 than either sign
        what = (f"the refit stops predicting {info.target}: a model that cannot follow it, not a reversed sensor"
                if info.kind == "output_sign" else
                "the refit stops driving the plant: a model that cannot follow the runs, not a reversed input")
        return f"the sign is not reversed ({name} = {s:+.2f}; {what})"
    return f"the sign is not reversed ({name} = {s:+.2f}: a gain, not a sign)"


def decide(ctx: Context, cand: Candidate, current: Fit, opts: DiagnoseConfig) -> None:
    fit = cand.fit
    base_v = current.validation_sse
    gain = 1.0 - fit.validation_sse / base_v if base_v > 0 and np.isfinite(base_v) else float("nan")
    if not np.isfinite(base_v) and np.isfinite(fit.validation_sse):
        gain = 1.0  # the current model diverged on validation, the extension does not
    cand.validation_gain = float(gain)
    cand.delta_criterion = float(criterion_value(fit, opts.criterion) - criterion_value(current, opts.criterion))
    reasons = []
    if fit.status.startswith("failed") or fit.status == "simulation diverged":
        reasons.append(f"the refit {fit.status}")
    if _neutral(fit, cand.name):
        reasons.append("the refit leaves it at its neutral value")
    info = effect_info(cand.name, fit.model)
    if info.kind in SIGN_KINDS:
        reason = not_reversed(fit, cand.name)
        if reason:
            reasons.append(reason)
    lost = unfollowed(fit)
    if lost:  # a model whose simulation still leaves the runs explains nothing, however much it rescues
        reasons.append(f"its simulation does not follow the runs either ({'; '.join(lost)})")
    stretched = _stretched(fit, cand.name)
    if stretched:
        reasons.append(stretched)
    # an unconverged or implausible refit is said wherever it is reported (pendid.diagnose.plausibility)
    cand.warnings = fit_warnings(ctx, fit, current)
    if not (np.isfinite(gain) and gain >= opts.min_validation_gain):
        if not np.isfinite(gain):
            reasons.append("validation SSE not finite")
        elif gain < 0:
            reasons.append(f"validation SSE rises by {-100 * gain:.2f} %")
        else:
            reasons.append(f"validation SSE falls by only {100 * gain:.2f} % (needs {100 * opts.min_validation_gain:g} %)")
    if not cand.delta_criterion < 0:
        reasons.append(f"{opts.criterion.upper()} rises by {cand.delta_criterion:.1f}")
    elif not cand.delta_criterion <= -opts.min_criterion_drop:
        reasons.append(
            f"{opts.criterion.upper()} falls by only {-cand.delta_criterion:.1f} (needs {opts.min_criterion_drop:g})"
        )
    if not reasons:
        cand.contribution = effect_contribution(ctx, fit, cand.name)
        if not (np.isfinite(cand.contribution) and cand.contribution >= opts.min_validation_gain):
            reasons.append(
                f"the effect itself lowers the validation SSE by only {100 * cand.contribution:.2f} % "
                f"(the rest of the gain is the base parameters moving)"
            )
    cand.kept = not reasons
    cand.reason = "; ".join(reasons) if reasons else (
        f"validation SSE -{100 * gain:.1f} %, {opts.criterion.upper()} {cand.delta_criterion:+.1f}"
    )
    if cand.warnings:
        cand.reason += " (note: " + "; ".join(cand.warnings) + ")"
