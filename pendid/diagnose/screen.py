"""The refit screen: a candidate whose linearised likelihood gain cannot reach the kept one's is not refitted.

A step refits its ranked candidates in rounds (:func:`pendid.diagnose.engine.search`).
Once a candidate of the round is kept, with the criterion's fall ``D*``
(the largest of the kept: BIC or AIC of the rung minus that of the refit),
a further candidate ``c`` of the round is refitted only if it could still
win on the criterion or come within the near-tie window of the kept one
(``tie_margin``, 10 for BIC: :mod:`pendid.diagnose.choice`, whose ties feed
the ambiguity notes).  Its score test predicts the fall of ``-2 log L`` that
its linearised step gives, ``LR_c`` (:func:`pendid.diagnose.score.linearised_lr`,
the criteria's likelihood with one variance per training (run, output)
group); the refit's own fall approximates it.  The rule::

    refit c   unless   MARGIN * LR_c - q_c * penalty  <  D* - tie_margin

with ``q_c`` the score test's degrees of freedom (at most the parameters the
refit frees, so the bound errs towards refitting) and ``penalty`` the
criterion's price of one parameter (``log n`` for BIC, 2 for AIC).
:data:`MARGIN` is 5: over the 143 refits of the test suite's diagnoses
(``tests/diagnose``, 2026-12-18, before the screen) the refit's fall was at
most 4.23 times the linearised one from a converged rung (the shipped SRV02's
Coulomb friction, its base fit with five parameters at their bounds; a
planted stiction on the cart pendulum 4.14, whose Stribeck velocity the
linearisation holds fixed), and at most 2.46 times for a candidate that was
not kept.  Not screened: a step whose rung did not converge (the score test
linearises at an optimum: from a base fit stopped after two iterations a
Coulomb friction's refit fell 20.8 times the linearised), a reversed sign
(a jump to -1, where the tangent at +1 says little: 10.4 times on the
Furuta's reversed theta sensor), and a candidate whose linearised fall is
not positive (the linearised step then says nothing about the refit).
A screened candidate is reported with its reason, and
is not refitted on any worker count (on parallel workers the round's refits
run at once, so a screened one is computed and dropped, as one that
``evidence_ratio`` skips): the diagnosis is the same on 1 or N workers.

What the screen cannot bound: the validation runs choose among the kept
(:func:`pendid.diagnose.choice.choose`), and a screened candidate could in
principle have validated better than the kept one while fitting the training
runs worse by more than the window.  Where the validation runs overruled the
criterion in the test suite, the two candidates' falls were within 6 % of
each other (Coulomb friction against stiction), far inside the margin.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Sequence

if TYPE_CHECKING:  # pragma: no cover
    from pendid.diagnose.config import DiagnoseConfig
    from pendid.diagnose.engine import Candidate
    from pendid.diagnose.refit import Fit

__all__ = ["MARGIN", "optimistic_drop", "screen_reason"]

#: the refit's fall of -2 log L is taken to be at most this times the linearised one (see the module docstring)
MARGIN = 5.0


def _penalty(current: "Fit", criterion: str) -> float:
    """The criterion's price of one estimated quantity: ``log n`` (BIC) or 2 (AIC)."""
    return math.log(max(current.n_residuals, 1)) if criterion == "bic" else 2.0


def optimistic_drop(cand: "Candidate", current: "Fit", opts: "DiagnoseConfig") -> float:
    """The largest fall of the criterion ``cand``'s refit is expected to give: ``MARGIN LR_c - q_c penalty``.

    Infinite (always refitted) for a sign, and when the score test has no finite, positive linearised gain.
    """
    from pendid.diagnose.keep import SIGN_KINDS
    from pendid.effects import effect_info

    lr = cand.score.lr_linear
    if not (math.isfinite(lr) and lr > 0) or effect_info(cand.name).kind in SIGN_KINDS:
        return math.inf
    return MARGIN * lr - cand.score.dof * _penalty(current, opts.criterion)


def _acts_on(name: str) -> tuple[str, str | None]:
    """What an effect acts on: ``("joint", "trolley")``, ``("input", None)`` (the input, named or the only one;
    the input delay, whose effect has no target, acts on it too), ``("output", "alpha")``."""
    from pendid.effects import effect_info, get_effect

    info = effect_info(name)
    kind = get_effect(info.kind).target_type or "input"
    return kind, None if kind == "input" else info.target


def screen_reason(cand: "Candidate", kept: Sequence["Candidate"], current: "Fit", opts: "DiagnoseConfig") -> str:
    """Why ``cand`` need not be refitted after the ``kept`` of its round ('' when it must be refitted).

    A rival of a kept candidate (acting on the same joint, the input, or the
    same output: Coulomb friction beside stiction on one joint, a dead zone
    beside a saturation) is always refitted: those are the alternatives the
    choice and its near-tie notes weigh, and a large dry friction's refit
    from a base without it falls far more than its linearised step says (60 N
    on the gantry crane of tests/models/test_user_rig.py: screened after
    stiction at the margin of 5, the stiction was named first).
    """
    if not kept or current.status != "converged":
        return ""
    if any(_acts_on(cand.name) == _acts_on(k.name) for k in kept):
        return ""
    best = max(-c.delta_criterion for c in kept)
    bound = optimistic_drop(cand, current, opts)
    if not bound < best - opts.tie_margin:
        return ""
    which = opts.criterion.upper()
    lead = max(kept, key=lambda c: -c.delta_criterion)
    return (f"not refitted: it cannot come within {opts.tie_margin:g} of the kept {lead.name}'s {which} "
            f"(its linearised fall of -2 log L, {cand.score.lr_linear:.1f}, x {MARGIN:g}, less its "
            f"{cand.score.dof} parameter(s): at most {bound:.1f}, against {best:.1f})")
