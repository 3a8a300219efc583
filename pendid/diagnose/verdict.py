"""The plain sentence: what the rig does that the model does not, its cause, its size, the gain.

One sentence per kept effect::

    The arm stops early after each pulse: Coulomb friction on the arm joint
    (0.0200 ± 0.0001 N m) explains it; validation fit rises from 87 % to 100 % on theta.

The symptom (before the colon) and the physical phrase come from the
effect's kind and target; the number is the effect's main parameter with its
standard deviation from the refit; the fits are the validation fits (mean
over validation runs) of the output whose fit rises most, before and after.
When nothing is kept, the sentence says so and what remains.  After an
effect's sentence, :func:`choice_sentences` says how it was chosen when that
matters: that the validation runs overruled the training criterion, that
the choice rests on the training data only, or that another kept candidate
explains the runs nearly as well (both named, with the experiment that
would separate them, :mod:`pendid.diagnose.choice`).
"""

from __future__ import annotations

import math

from pendid.diagnose.choice import percent_pair
from pendid.effects import effect_info

__all__ = ["symptom", "effect_phrase", "effect_sentence", "choice_sentences", "no_cause_sentence", "format_value"]

_SYMPTOMS = {
    "coulomb_friction": "The {target} stops earlier than the model predicts once the drive stops pushing it",
    "viscous_friction": "The {target}'s motion dies out faster than the model predicts",
    "stiction": "The {target} sticks when it slows down, and small forces do not start it again",
    "spring": "The {target} is pulled back towards a rest position that the model does not know",
    "input_saturation": "Large inputs move the rig less than the model predicts",
    "input_deadzone": "Small inputs move the rig less than the model predicts",
    "input_delay": "The rig responds later than the model to every input",
    "input_gain": "The rig responds to the input more or less strongly than the model, by a constant factor",
    "input_offset": "The rig drifts as if a constant were added to the recorded input",
    "input_sign": "The rig moves the opposite way to what the input asks",
    "output_offset": "The recorded {target} is shifted by a constant from what the model simulates",
    "output_sign": "The recorded {target} runs the opposite way to the model's",
}

_PHRASES = {
    "coulomb_friction": "Coulomb friction on the {target} joint",
    "viscous_friction": "extra viscous friction on the {target} joint",
    "stiction": "stiction on the {target} joint",
    "spring": "a spring (cable) on the {target} joint",
    "input_saturation": "saturation of the input",
    "input_deadzone": "a dead zone of the input",
    "input_delay": "an input delay",
    "input_gain": "an input gain",
    "input_offset": "an offset of the input",
    "input_sign": "a reversed input",
    "output_offset": "an offset of the {target} sensor",
    "output_sign": "a reversed {target} sensor",
}


def format_value(value: float, std: float | None, unit: str) -> str:
    """``0.01998 ± 0.00003 N m``: two significant digits on the std, the value to match."""
    unit = "" if unit in ("", "1") else f" {unit}"
    if std is None or not math.isfinite(std) or std <= 0:
        return f"{value:.4g}{unit}"
    digits = max(0, 1 - int(math.floor(math.log10(std))))
    digits = min(digits, 10)
    return f"{value:.{digits}f} ± {std:.{digits}f}{unit}"


def symptom(name: str) -> str:
    info = effect_info(name)
    text = _SYMPTOMS.get(info.kind, "The model misses an effect")
    return text.format(target=info.target or "")


def effect_phrase(name: str) -> str:
    info = effect_info(name)
    return _PHRASES.get(info.kind, info.kind.replace("_", " ") + (f" on {info.target}" if info.target else "")).format(
        target=info.target or ""
    )


def _main_value(fit, name: str) -> str:
    info = effect_info(name, fit.model)
    kind = info.kind
    q = info.parameters[0]
    entry = fit.parameter(q.name)
    value, std = entry["value"], entry["std"]
    if kind in ("input_sign", "output_sign"):
        return f"{q.name} = {value:+.2f}, reversed" if value < 0 else f"{q.name} = {value:+.2f}"
    if kind == "input_saturation":
        if value > 0:
            umax = 1.0 / value
            sd = std / value**2 if std is not None and math.isfinite(std) else None
            unit = fit.model.inputs[0].unit if fit.model.nu == 1 else ""
            return f"u_max = {format_value(umax, sd, unit)}"
    if kind == "input_delay":
        sd = std * 1e3 if std is not None and math.isfinite(std) else None
        return format_value(value * 1e3, sd, "ms")
    text = format_value(value, std, entry["unit"])
    if kind in ("stiction", "spring") and len(info.parameters) > 1:
        q2 = info.parameters[1]
        e2 = fit.parameter(q2.name)
        text += f", {q2.name} = {format_value(e2['value'], e2['std'], e2['unit'])}"
    for name in info.smoothing:
        if name in fit.free:  # a freed width: its value belongs to the friction's size
            e = fit.parameter(name)
            text += f", its sign smoothed over {name} = {format_value(e['value'], e['std'], e['unit'])}"
    return text


def _gain(before, after) -> tuple[str, float, float]:
    """Output with the largest rise of mean validation fit, and its fit before and after."""
    b, a = before.mean_fit("validation"), after.mean_fit("validation")
    best, rise = None, -math.inf
    for out, va in a.items():
        vb = b.get(out, float("nan"))
        d = (va - vb) if math.isfinite(va) and math.isfinite(vb) else (math.inf if math.isfinite(va) else -math.inf)
        if d > rise:
            best, rise = out, d
    if best is None:
        return "", float("nan"), float("nan")
    return best, b.get(best, float("nan")), a[best]


def _pct(v: float) -> str:
    return f"{v:.0f} %" if math.isfinite(v) else "a diverging simulation"


def effect_sentence(before, after, name: str, final=None) -> str:
    """The sentence for one kept effect.

    ``before``: the fit it extends, ``after``: with it (the fits quoted);
    ``final``: the last fit of the ladder, whose estimate of the effect is
    quoted (default ``after``).
    """
    out, fb, fa = _gain(before, after)
    gain = f"validation fit rises from {_pct(fb)} to {_pct(fa)} on {out}" if out else "it improves the validation runs"
    return f"{symptom(name)}: {effect_phrase(name)} ({_main_value(final or after, name)}) explains it; {gain}."


def choice_sentences(step) -> list[str]:
    """How ``step``'s chosen effect was chosen, when the verdict must say it (empty: nothing to add)."""
    choice = step.choice
    if choice is None:
        return []
    by_name = {c.name: c for c in step.candidates}
    chosen = by_name[choice.chosen]
    which = choice.criterion.upper()
    out = []
    if choice.basis == "training":
        out.append(f"{_cap(effect_phrase(chosen.name))} was chosen on the training data only: no validation run "
                   f"could rank the kept candidates.")
    elif choice.basis == "criterion":
        other = by_name[choice.by_validation]
        a, b = percent_pair(other.validation_gain, chosen.validation_gain)
        out.append(f"The validation runs do not separate it from {effect_phrase(other.name)} (validation SSE -{b} % "
                   f"against -{a} %), so the training {which} chose it.")
    elif not choice.agree:
        other = by_name[choice.by_criterion]
        d = other.delta_criterion - chosen.delta_criterion  # both from the step's start: the criteria's difference
        a, b = percent_pair(chosen.validation_gain, other.validation_gain)
        out.append(f"The validation runs chose it over {effect_phrase(other.name)} (validation SSE -{a} % against "
                   f"-{b} %), which fits the training runs better ({which} lower by {-d:.1f}).")
    for tie in choice.ties:
        side = "lower" if tie.delta < 0 else "higher"
        out.append(f"{_cap(effect_phrase(tie.name))} explains these runs nearly as well (its {which} {abs(tie.delta):.1f} "
                   f"{side} than {effect_phrase(chosen.name)}'s): the data cannot separate the two; "
                   f"{tie.experiment} would.")
    if step.width is not None and step.width.accepted:
        out.append(f"The runs determine the speed band over which the friction changes sign, so it was freed "
                   f"from its default 0.01: {step.width.reason.removeprefix('freed: ')}.")
    return out


def _cap(text: str) -> str:
    return text[:1].upper() + text[1:]


def no_cause_sentence(steps, alpha: float) -> str:
    """The sentence when no effect is kept at the first step."""
    step = steps[0]
    if step.analysis.white:
        return ("The base model explains the runs: the training residuals are white, so no effect of the library "
                "is needed.")
    tested = [c for c in step.candidates if c.score.status == "tested"]
    refitted = [c for c in step.candidates if c.fit is not None]
    worst = max((o for o in step.analysis.outputs if o.role == "train"), key=lambda o: o.auto_outside, default=None)
    remains = ""
    if worst is not None:
        remains = (f"; what remains on {worst.output} has {100 * worst.auto_outside:.0f} % of its autocorrelation "
                   f"lags outside the 99 % band")
    if not refitted:
        return (f"No effect of the library is needed: none of the {len(tested)} candidates is significant at the "
                f"{alpha:g} level (Bonferroni){remains}.")
    best = min(refitted, key=lambda c: c.delta_criterion if math.isfinite(c.delta_criterion) else math.inf)
    return (f"No effect of the library explains the misfit: of {len(refitted)} refitted candidates none both "
            f"improves the validation runs and lowers the information criterion (closest: {best.name}: "
            f"{best.reason}){remains}.")
