"""Choosing among the kept candidates of a step, saying what the data cannot separate, and freeing a friction's width.

The winner
----------
Every kept candidate has passed both tests (validation SSE and information
criterion, :mod:`pendid.diagnose.engine`).  Among them the *validation runs*
decide: the candidate whose refit lowers the weighted validation SSE most is
chosen.  The training criterion (BIC or AIC) is fitted to the same data it
judges; the validation runs are not, so when the two disagree the
validation runs win and the disagreement is recorded (``Choice.agree``,
``Choice.note``) and said in the verdict.  The validation runs decide only
where they separate the candidates: when the criterion's choice validates
within ``validation_margin`` (1 %, relative) of the best validation SSE,
the validation runs cannot tell them apart and the criterion decides
(``basis: criterion``; two effects found together gave validation SSEs
0.2 % apart and BICs 2045 apart).  When the validation SSEs cannot rank the
kept candidates at all (no validation runs, or none finite), the choice
falls back to the criterion and says it was made on the training data only
(``basis: training``).

Near ties
---------
A kept candidate whose criterion lies within ``tie_margin`` (10 for BIC:
below "very strong" evidence on Kass and Raftery's scale) of the chosen
one's explains the training runs nearly as well: the verdict names both,
says that these runs cannot separate them, and which experiment would
(:data:`SEPARATING_EXPERIMENTS`, keyed by the pair of effect kinds, with a
generic fallback).

A friction's width
------------------
Coulomb friction and stiction smooth their sign as ``tanh(v / v_eps)``,
``v_eps`` fixed at 0.01 rad/s (m/s) by default (:mod:`pendid.effects`).
With ``friction_width: auto`` (the default), a kept friction effect that
was chosen is refitted once more with its width free, and the freed fit
replaces the fixed one only when the data determine the width
(:func:`width_refit`)::

    the refit neither failed nor diverged, the width is not at a bound,
    its Gauss-Newton 95 % interval is within +-50 % of its value
    (1.96 std_GN <= 0.5 v_eps: the fitter's covariance says the runs pin it),
    the criterion falls (the likelihood gain pays for the extra parameter),
    and the validation SSE does not rise.

On data whose friction has the default width the criterion rises (the
width's likelihood gain is chi-square with one degree of freedom, against
``log n``, about 8, for BIC), so the fixed width stays and the results do
not change.  ``friction_width: fixed`` never frees it; ``free`` frees it in
every friction candidate's refit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from pendid.effects import effect_info, get_effect
from pendid.errors import PendidError
from pendid.io import json_number as _num

if TYPE_CHECKING:  # pragma: no cover
    from pendid.diagnose.config import DiagnoseConfig
    from pendid.diagnose.engine import Candidate
    from pendid.diagnose.refit import Context, Fit

__all__ = ["Choice", "Tie", "WidthRefit", "choose", "confounded_rivals", "separating_experiment", "width_refit",
           "SEPARATING_EXPERIMENTS", "WIDTH_PRECISION"]

#: a chosen effect that lowers the validation SSE by at least this fraction has no confounded rivals
EXPLAINS_MOST = 0.5

#: a freed width is kept when its Gauss-Newton 95 % half-interval is at most this fraction of its value
WIDTH_PRECISION = 0.5

#: pair of effect kinds -> the experiment that tells them apart (``{target}``: the joint or signal of the first)
SEPARATING_EXPERIMENTS: dict[frozenset, str] = {
    frozenset({"coulomb_friction", "stiction"}):
        "a slow sweep of the {target} through zero velocity, or a reversal at low speed (stiction acts only "
        "below the Stribeck velocity, Coulomb friction at every speed)",
    frozenset({"coulomb_friction", "viscous_friction"}):
        "runs at clearly different speeds (dry friction does not grow with speed, viscous friction does)",
    frozenset({"stiction", "viscous_friction"}):
        "runs at clearly different speeds, slow ones among them (stiction acts only at low speed, viscous "
        "friction grows with it)",
    frozenset({"input_offset", "coulomb_friction"}):
        "a longer run in both directions (an offset pushes one way always, friction opposes the motion either way)",
    frozenset({"input_offset", "stiction"}):
        "a longer run in both directions (an offset pushes one way always, friction opposes the motion either way)",
    frozenset({"input_offset", "spring"}):
        "runs at other positions of the {target} (a spring's force changes with position, an offset's does not)",
    frozenset({"input_offset", "output_offset"}):
        "a run held at rest with zero input, then moved (an input offset drives the rig, a sensor offset does not)",
    frozenset({"input_delay", "viscous_friction"}):
        "a faster input (steps, or a chirp to higher frequencies): a delay shifts the phase in proportion to "
        "the frequency, a lag does not",
    frozenset({"input_delay", "input_saturation"}):
        "a faster input of small amplitude (a delay shifts every input, a saturation clips only large ones)",
    frozenset({"input_gain", "input_saturation"}):
        "inputs of several amplitudes, small ones among them (a gain scales every input, a saturation only "
        "the large ones)",
    frozenset({"input_gain", "input_deadzone"}):
        "inputs of several amplitudes, large ones among them (a dead zone removes a constant, a gain scales)",
    frozenset({"input_deadzone", "coulomb_friction"}):
        "a slow input ramp from zero while the {target} already moves (a dead zone ignores small inputs at "
        "any speed, friction does not depend on the input)",
    frozenset({"input_deadzone", "stiction"}):
        "a slow input ramp from zero while the joint already moves (a dead zone ignores small inputs at any "
        "speed, stiction only holds a joint at rest)",
    frozenset({"spring", "output_offset"}):
        "runs at other positions (a spring's force changes with position, a sensor offset only shifts the reading)",
}

#: when no entry fits: what usually separates two explanations of short runs
GENERIC_EXPERIMENT = ("a run that excites what tells them apart: other input amplitudes and speeds, both "
                      "directions, and a longer record")


@dataclass
class Tie:
    """A kept candidate that explains the runs nearly as well as the chosen one."""

    name: str
    delta: float  # its criterion minus the chosen one's
    experiment: str


@dataclass
class Choice:
    """How the chosen candidate of a step was chosen among the kept.

    Attributes
    ----------
    chosen : str
    basis : {"validation", "criterion", "training"}
        What chose: the validation runs; the training criterion because the
        validation runs do not separate the candidates (``validation_margin``);
        the training criterion because no validation SSE ranks them.
    by_criterion : str
        The kept candidate with the lowest training criterion.
    by_validation : str
        The kept candidate with the lowest validation SSE ('' when none ranks them).
    agree : bool
        The validation runs and the training criterion prefer the same.
    ties : list of Tie
    note : str
        The choice in words (empty when only one candidate was kept and the
        validation runs decided).
    """

    chosen: str
    basis: str
    by_criterion: str
    agree: bool
    ties: list[Tie] = field(default_factory=list)
    note: str = ""
    criterion: str = "bic"
    by_validation: str = ""

    def to_dict(self) -> dict:
        return {"chosen": self.chosen, "basis": self.basis, "criterion": self.criterion,
                "by_criterion": self.by_criterion, "by_validation": self.by_validation or None, "agree": self.agree,
                "ties": [{"name": t.name, "delta_criterion": _num(t.delta), "experiment": t.experiment}
                         for t in self.ties],
                "note": self.note}


@dataclass
class WidthRefit:
    """The refit of a chosen friction effect with its smoothing width free."""

    names: list[str]
    fit: "Fit | None" = None
    accepted: bool = False
    reason: str = ""
    delta_criterion: float = float("nan")
    validation_gain: float = float("nan")

    def to_dict(self) -> dict:
        out = {"parameters": list(self.names), "accepted": self.accepted, "reason": self.reason,
               "delta_criterion": _num(self.delta_criterion), "validation_gain": _num(self.validation_gain)}
        if self.fit is not None:
            out["values"] = {n: self.fit.parameter(n) for n in self.names}
        return out


def percent_pair(a: float, b: float) -> tuple[str, str]:
    """Two gains in percent, with as many decimals as it takes to show them different (one to three)."""
    for digits in (1, 2, 3):
        ta, tb = f"{100 * a:.{digits}f}", f"{100 * b:.{digits}f}"
        if ta != tb:
            break
    return ta, tb


def _criterion(fit: "Fit", which: str) -> float:
    return fit.bic if which == "bic" else fit.aic


def separating_experiment(a: str, b: str) -> str:
    """The experiment that would tell effects ``a`` and ``b`` apart (table by kind pair, else generic)."""
    ia, ib = effect_info(a), effect_info(b)
    if ia.kind == ib.kind:
        what = {"joint": "joint", "input": "input", "output": "sensor"}.get(get_effect(ia.kind).target_type, "signal")
        return f"a run that exercises one {what} while the other stays still ({ia.target} against {ib.target})"
    text = SEPARATING_EXPERIMENTS.get(frozenset({ia.kind, ib.kind}), GENERIC_EXPERIMENT)
    return text.format(target=ia.target or ib.target or "rig")


def choose(ctx: "Context", kept: Sequence["Candidate"], opts: "DiagnoseConfig") -> Choice:
    """The chosen one of the ``kept`` candidates of a step (see the module docstring); marks it ``chosen``."""
    which = opts.criterion.upper()
    by_crit = min(kept, key=lambda c: _criterion(c.fit, opts.criterion))
    finite = [c for c in kept if np.isfinite(c.fit.validation_sse)]
    by_val = None
    if ctx.validation and len(finite) == len(kept):
        by_val = min(kept, key=lambda c: (c.fit.validation_sse, _criterion(c.fit, opts.criterion)))
        best, basis = by_val, "validation"
        if by_val is not by_crit and \
                by_crit.fit.validation_sse <= (1.0 + opts.validation_margin) * by_val.fit.validation_sse:
            best, basis = by_crit, "criterion"  # the validation runs do not separate them
    else:
        best, basis = by_crit, "training"
    best.chosen = True
    out = Choice(chosen=best.name, basis=basis, by_criterion=by_crit.name, agree=by_val is None or by_val is by_crit,
                 criterion=opts.criterion, by_validation=by_val.name if by_val is not None else "")
    if basis == "criterion":
        a, b = percent_pair(by_val.validation_gain, best.validation_gain)
        out.note = (f"the validation runs do not separate {by_val.name} (validation SSE -{a} %) from {best.name} "
                    f"(-{b} %: within {100 * opts.validation_margin:g} %), so the training {which} chose {best.name}")
    elif basis == "training":
        why = "no validation runs" if not ctx.validation else "their validation SSE is not finite"
        out.note = (f"{best.name} was chosen on the training data only ({which}; {why}), "
                    "so the validation runs did not check the choice")
    elif not out.agree:
        d = _criterion(best.fit, opts.criterion) - _criterion(by_crit.fit, opts.criterion)
        a, b = percent_pair(best.validation_gain, by_crit.validation_gain)
        out.note = (f"the validation runs chose {best.name} (validation SSE -{a} %) over {by_crit.name} (-{b} %), "
                    f"which the training {which} preferred by {d:.1f}")
    elif len(kept) > 1:
        out.note = f"the validation runs and the training {which} both chose {best.name} of {len(kept)} kept"
    c_best = _criterion(best.fit, opts.criterion)
    for c in kept:
        if c is best:
            continue
        d = _criterion(c.fit, opts.criterion) - c_best
        if abs(d) < opts.tie_margin:
            out.ties.append(Tie(c.name, float(d), separating_experiment(best.name, c.name)))
    return out


def confounded_rivals(candidates: Sequence["Candidate"], chosen: "Candidate", opts: "DiagnoseConfig") -> list["Candidate"]:
    """Significant candidates the runs cannot tell from base parameters, with evidence comparable to ``chosen``'s.

    When the score test's strong evidence at a step belongs to an effect
    whose signature the base parameters reproduce (``confounded_with``,
    :data:`pendid.diagnose.score.CONFOUND_TOLERANCE`: a gain error on the
    voltage and a motor resistance, or with Rm fixed the arm inertia), the
    effect the refits keep instead may only stand in for it.  Returns such
    candidates, strongest first, when significant (``p_adjusted < alpha``),
    their evidence is comparable to ``chosen``'s (``log10 p`` at most
    ``evidence_ratio`` times the chosen's: on real QUBE runs with the voltage
    scaled by 0.8 and Rm fixed, the gain's log10 p is -51, a spring's on the
    pendulum -71), their own refit was not kept (a kept refit shows the runs
    determine it despite the likeness: a gain planted in the virtual lab is
    96 % Jarm, Br, Bp and Jp and still comes back) and they are not twins of
    ``chosen``.  A chosen effect that removes at least
    :data:`EXPLAINS_MOST` of the validation SSE explains the runs rather than
    standing in for something (the pendulum sign reversed with its
    controller, closed loop on real QUBE runs, beside a spring on the arm
    confounded with Rm; the spring that stood in for the gain error above
    removed 18 %): then there are no rivals.  The engine then tests each again at the chosen fit: one
    still significant there is something the chosen effect does not explain,
    and the step names that pair and no third effect
    (:func:`pendid.diagnose.engine.search`).
    """
    if np.isfinite(chosen.validation_gain) and chosen.validation_gain >= EXPLAINS_MOST:
        return []
    rivals = [c for c in candidates if c is not chosen and c.score.status == "tested" and c.score.confounded_with
              and c.score.p_adjusted < opts.alpha and c.score.log10_p <= opts.evidence_ratio * chosen.score.log10_p
              and not c.kept and chosen.name not in c.score.twins]
    return sorted(rivals, key=lambda c: c.score.log10_p)


def _width_decision(wr: WidthRefit, fixed: "Fit", opts: "DiagnoseConfig") -> None:
    """Accept the freed width or say why not (the rule of the module docstring)."""
    fit = wr.fit
    reasons = []
    if fit.status.startswith("failed") or fit.status == "simulation diverged":
        reasons.append(f"the refit {fit.status}")
    for name in wr.names:
        i = fit.model.parameter_index(name)
        q = fit.model.parameters[i]
        v = float(fit.values[i])
        std = fit.std_determined(i)
        if fit.at_bound[i] or min(v - q.lower, q.upper - v) <= 1e-6 * (q.upper - q.lower):
            reasons.append(f"{name} ends at a bound ({v:.4g} {q.unit})")
        elif not (np.isfinite(std) and 1.96 * std <= WIDTH_PRECISION * v):
            reasons.append(f"the runs do not determine {name} ({v:.3g} ± {1.96 * std:.2g} {q.unit} at 95 %, "
                           f"needs ±{100 * WIDTH_PRECISION:.0f} %)")
    wr.delta_criterion = float(_criterion(fit, opts.criterion) - _criterion(fixed, opts.criterion))
    base_v = fixed.validation_sse
    wr.validation_gain = float(1.0 - fit.validation_sse / base_v) if base_v > 0 and np.isfinite(base_v) else float("nan")
    if not wr.delta_criterion < 0:
        reasons.append(f"{opts.criterion.upper()} rises by {wr.delta_criterion:.1f} with it free")
    if not (np.isfinite(wr.validation_gain) and wr.validation_gain >= 0):
        reasons.append("the validation SSE rises")
    wr.accepted = not reasons
    if wr.accepted:
        vals = ", ".join(f"{n} = {fit.value(n):.3g}" for n in wr.names)
        wr.reason = (f"freed: {vals} ({opts.criterion.upper()} {wr.delta_criterion:+.1f}, validation SSE "
                     f"-{100 * wr.validation_gain:.1f} %)")
    else:
        wr.reason = "kept at its fixed value: " + "; ".join(reasons)


def width_refit(ctx: "Context", cand: "Candidate", opts: "DiagnoseConfig",
                say: Callable[[str], None] | None = None) -> WidthRefit | None:
    """Refit the chosen friction ``cand`` with its smoothing width free; None when there is none to free.

    The refit starts from the candidate's fit (every free parameter free again)
    with the widths added to the free parameters; the same fitter as every
    refit (:func:`pendid.diagnose.refit.refit`'s, or the delay refit's on a
    model with an input delay).
    """
    from pendid.diagnose.refit import refit_freeing

    fit = cand.fit
    names = [n for n in effect_info(cand.name, fit.model).smoothing if n not in fit.free]
    if opts.friction_width != "auto" or not names:
        return None
    t0 = time.perf_counter()
    wr = WidthRefit(names=names)
    try:
        wr.fit = refit_freeing(ctx, fit, names, cand.name)
    except (PendidError, RuntimeError, np.linalg.LinAlgError, ValueError) as exc:
        wr.reason = f"kept at its fixed value: the refit with it free failed: {str(exc).splitlines()[0][:200]}"
        return wr
    _width_decision(wr, fit, opts)
    if say is not None:
        say(f"refit {cand.name} with {', '.join(names)} free: {wr.reason} ({time.perf_counter() - t0:.1f} s)")
    return wr
