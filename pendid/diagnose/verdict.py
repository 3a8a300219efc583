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

__all__ = ["symptom", "effect_phrase", "effect_sentence", "choice_sentences", "no_cause_sentence", "format_value",
           "confound_text", "unseen_items", "unseen_sentence", "caution_sentences", "confounded_sentence"]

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
    if getattr(after, "objective", "") == "prediction_error" and before.validation_sse > 0:
        fall = 100.0 * (1.0 - after.validation_sse / before.validation_sse)
        gain = (f"the validation runs' one-step prediction error falls by {fall:.1f} % (weighted SSE"
                + (f"; one-step fit {fb:.1f} % to {fa:.1f} % on {out}" if out and math.isfinite(fb) and math.isfinite(fa)
                   else "") + ")")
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


def no_cause_sentence(steps, alpha: float, *, missing: bool = False) -> str:
    """The sentence when no effect is kept at the first step.

    ``missing``: something beyond the library says a force is missing (a
    discovered term, a located force, or, by prediction error, a process
    noise that hides one), so white residuals do not mean the base model
    explains the runs.
    """
    step = steps[0]
    if step.unfollowed:
        return unfollowed_sentence(step)
    if step.analysis.white:
        if missing:
            return ("No effect of the library is needed by the training residuals, which are white; but the base "
                    "model does not explain the runs (below).")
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


def unfollowed_sentence(step) -> str:
    """The verdict when the base model's simulation does not follow the runs (``step.unfollowed``): nothing named, and why.

    Said before anything else: an effect refitted to a simulation that has
    left the data is judged by how much of the simulation it rescues, not by
    what the rig does (a sign refitted to 0, a spring at its bound).
    """
    refitted = [c.name for c in step.candidates if c.fit is not None]
    tried = (f" No refitted candidate ({', '.join(refitted)}) makes it follow." if refitted else "")
    return (f"The base model does not follow these runs: its simulation leaves the recorded motion "
            f"({'; '.join(step.unfollowed)}), so no effect is named from them: an effect refitted to such a "
            f"simulation is judged by how much of it it rescues, not by what the rig does.{tried} Fit shorter "
            f"pieces of the runs (runs[].split, or a shorter runs[].window), over which the simulation stays "
            f"with the data, or fit by prediction error (identify.objective: prediction_error), which follows "
            f"the runs one step at a time; then diagnose again.")


# ------------------------------------------------------------------ what the runs cannot show
def _subject(name: str, model) -> str:
    """The effect as the thing a control engineer would check: ``a gain error on the motor voltage V``."""
    info = effect_info(name, model)
    if info.kind in ("input_gain", "input_offset", "input_sign") and model is not None and model.nu:
        sig = model.inputs[model.input_index(info.target)] if info.target else model.inputs[0]
        what = f"the {sig.description} {sig.name}" if sig.description else f"the input {sig.name}"
        return {"input_gain": f"a gain error on {what}", "input_offset": f"an offset on {what}",
                "input_sign": f"a reversed sign of {what}"}[info.kind]
    return effect_phrase(name)


def confound_text(name: str, who, model) -> str:
    """``a gain error on the motor voltage V or a wrong Rm (...): these runs cannot tell them apart; ...``.

    ``who``: the base columns that reproduce the effect's signature (labels of
    :attr:`pendid.diagnose.score.BaseLinearization.labels`): parameter names,
    or ``state(0) of run`` for an estimated initial state.
    """
    params = [w for w in who if " of " not in w]
    states = sorted({w.split(" of ")[0] for w in who if " of " in w})
    parts = []
    for n in params:
        desc = ""
        if model is not None and n in model.parameter_names:
            desc = model.parameters[model.parameter_index(n)].description
        parts.append(f"a wrong {n}" + (f" ({desc})" if desc else ""))
    if states:
        parts.append("a different start value " + " or ".join(states) + " (estimated per run)")
    if not parts:
        return f"{_subject(name, model)} does what the base model already does in these runs"
    text = f"{_subject(name, model)} or {' or '.join(parts)}: these runs cannot tell them apart"
    if params:
        text += "; measure one of them on the bench"
    if states:
        text += "; a run that starts from a known, measured " + " and ".join(s.removesuffix("(0)") for s in states) + \
            " would tell"
    return text


def unseen_items(step, model) -> list[dict]:
    """Candidates of ``step`` these runs cannot show, each ``{name, why, p_value}``, in the step's order.

    A duplicate (its signature lies in the base parameters' span), a
    candidate confounded with base parameters (:data:`pendid.diagnose.score.CONFOUND_TOLERANCE`:
    significant or not, the base parameters reproduce 99.5 % of it), one the
    outputs of these runs do not depend on, and twins (two candidates with the
    same signature).
    """
    out = []
    for c in step.candidates:
        t = c.score
        if c.kept:
            continue  # its refit determined it: the runs did tell it apart
        if t.status == "duplicate" or (t.status == "tested" and t.confounded_with):
            why = confound_text(c.name, t.confounded_with, model)
            if t.status == "tested":
                why += f" (the score test sees it, p = {t.p_value:.2g}, but {' and '.join(t.confounded_with)} " \
                       f"reproduce its signature to within {100 * t.independent:.2g} %)"
            out.append({"name": c.name, "why": why, "p_value": t.p_value if t.status == "tested" else None,
                        "p_adjusted": t.p_adjusted if t.status == "tested" else None})
        elif t.status == "not testable":
            out.append({"name": c.name, "why": f"{_subject(c.name, model)} cannot be seen: {t.note or 'no design'}",
                        "p_value": None, "p_adjusted": None})
        elif t.status == "tested" and t.twins:
            twins = " or ".join(effect_phrase(n) for n in t.twins)
            out.append({"name": c.name, "why": f"{_subject(c.name, model)} or {twins}: the same signature in "
                        "these runs, so they cannot tell them apart", "p_value": t.p_value, "p_adjusted": t.p_adjusted})
    return out


def unseen_sentence(items, alpha: float = 1.0) -> str:
    """One sentence over :func:`unseen_items` ('' when the runs can see every candidate).

    Duplicates and candidates that cannot be seen are always said; a tested
    candidate (confounded, twin) only when its Bonferroni p-value is below ``alpha``.
    """
    items = [i for i in items if i["p_value"] is None or i.get("p_adjusted", 0.0) < alpha]
    if not items:
        return ""
    return "What these runs cannot show: " + "; ".join(f"{i['name']}: {i['why']}" for i in items) + "."


def caution_sentences(step, model) -> list[str]:
    """After a chosen effect's sentence: what the runs cannot tell it from, and a refit not to be trusted as it stands."""
    out = []
    chosen = step.chosen
    if chosen is None:
        return out
    if chosen.score.confounded_with:
        who = " and ".join(chosen.score.confounded_with)
        out.append(f"Its signature in these runs is all but {100 * chosen.score.independent:.2g} % what {who} do: "
                   f"its value rests on that remainder, and a bench measurement of {chosen.score.confounded_with[0]} "
                   "would confirm it.")
    if chosen.warnings:
        out.append(f"Treat its refit's numbers with care: {'; '.join(chosen.warnings)}.")
    return out


def confounded_sentence(step, model) -> str:
    """The step's conclusion when its strongest evidence is an effect the runs cannot tell from base parameters."""
    c = step.confounded
    t = c.score
    return (f"The strongest evidence in these runs (score test p = {t.p_value:.2g}) is for "
            f"{confound_text(c.name, t.confounded_with, model)}. No other effect is named in its place: "
            f"{' and '.join(t.confounded_with)} reproduce its signature to within {100 * t.independent:.2g} %, so an "
            f"effect kept instead may only stand in for it.")
