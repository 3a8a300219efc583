"""The diagnosis loop: score every candidate at the current fit, refit the promising, keep what helps.

One step, from the current rung of the ladder (first: the identified base model):

1. Residual analysis of the current fit (:mod:`pendid.diagnose.residuals`);
   after an effect was added, stop when every training residual is white
   (``stop_when_white``).  The base model's candidates are always scored:
   a score test aimed at one signature is more sensitive than the
   whiteness tests (a small stiction leaves the residuals white at 5 mrad
   of noise, and its score test still sees it).
2. Score test of every candidate effect that applies and is not yet in the
   model (:mod:`pendid.diagnose.score`), at the current fit, no refit.
3. Candidates with a Bonferroni-adjusted ``p < alpha`` (``p`` times the
   number of candidates tested at the step) whose linearised step is admissible are
   refitted in rounds of ``refit``, best p-value first; once one is kept,
   the rest of its round is refitted only if its evidence is comparable
   (``log10 p`` or the share of the residual it explains at least
   ``evidence_ratio`` times the kept one's) and its linearised likelihood
   gain could bring its criterion within ``tie_margin`` of the kept one's
   (:mod:`pendid.diagnose.screen`); a round
   that keeps none is followed by the next, up to ``max_refits``.
4. A refitted candidate is *kept* when the weighted SSE of the validation
   runs falls by at least ``min_validation_gain`` (relative), the
   information criterion (BIC, or AIC) falls by at least
   ``min_criterion_drop`` (10: "very strong" evidence on Kass and Raftery's
   scale for BIC), its refit did not fail, and
   its parameters left their neutral values.  Of the kept, the validation
   runs choose: the one that lowers the validation SSE most becomes the
   next rung, unless the criterion's choice validates within
   ``validation_margin`` of it (then the criterion chooses); a disagreement with the training criterion, and kept
   candidates within ``tie_margin`` of the chosen one's criterion, are
   recorded (:mod:`pendid.diagnose.choice`).  A chosen friction is refitted
   with its smoothing width free and keeps it when the data determine it.

The loop ends when the residuals are white, no candidate is kept, or
``max_effects`` effects were added.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from pendid import progress
from pendid.diagnose.choice import Choice, WidthRefit, choose, confounded_rivals, width_refit
from pendid.diagnose.config import DiagnoseConfig
from pendid.diagnose.keep import SIGN_KINDS, decide
from pendid.diagnose.plausibility import unfollowed
from pendid.diagnose.jobs import refit_candidate, refit_round, refit_start
from pendid.diagnose.refit import Context, Fit
from pendid.diagnose.residuals import ResidualAnalysis, residual_analysis
from pendid.diagnose.score import ScoreTest, base_linearization, mark_twins, score_test, score_tests
from pendid.diagnose.screen import screen_reason
from pendid.effects import candidate_effects, effect_info
from pendid.errors import PendidError

__all__ = ["Candidate", "Restart", "Step", "search"]


@dataclass
class Candidate:
    """A candidate effect at one step: its score test and, when refitted, the refit and the decision."""

    step: int
    name: str
    score: ScoreTest
    fit: Fit | None = None
    kept: bool = False
    chosen: bool = False
    reason: str = ""
    validation_gain: float = float("nan")
    contribution: float = float("nan")
    delta_criterion: float = float("nan")
    refit_error: str = ""
    warnings: list[str] = field(default_factory=list)


@dataclass
class Restart:
    """A base fit that did not follow its runs, replaced by the base refitted from a candidate's refit that does."""

    original: Fit
    donor: Candidate


@dataclass
class Step:
    """One step of the search: the fit it started from, its residual analysis and candidates."""

    index: int
    start: Fit
    analysis: ResidualAnalysis
    candidates: list[Candidate] = field(default_factory=list)
    chosen: Candidate | None = None
    stop_reason: str = ""
    seconds: float = 0.0
    choice: Choice | None = None
    width: WidthRefit | None = None
    discovery: object | None = None  # pendid.discover.Discovery, on the last step when it ran
    confounded: Candidate | None = None
    #: where the start fit's simulation does not follow its runs (pendid.diagnose.plausibility.unfollowed)
    unfollowed: list[str] = field(default_factory=list)
    #: on the first step: the base fit this search replaced, restarted from a refit that follows the runs
    restart: "Restart | None" = None

    @property
    def rung(self) -> Fit | None:
        """The fit this step adds to the ladder: the chosen candidate's (with its width freed when accepted)."""
        if self.chosen is None:
            return None
        if self.width is not None and self.width.accepted:
            return self.width.fit
        return self.chosen.fit


def _flip_checks(ctx: Context, current: Fit, candidates: list[Candidate]) -> set[str]:
    """Sign candidates whose reversal, with the current parameters, lowers the training SSE.

    The score test looks at an infinitesimal change of a sign; a reversed
    sensor or actuator is a jump to -1, and a base fitted to reversed data
    can be so far off that the tangent says little.  Two simulations per sign
    candidate settle it (reversed with the current parameters, and with the
    config's start values); those that help are refitted first.
    """
    from pendid.diagnose.refit import residual_groups, reconcile_x0, simulate_fit
    from pendid.effects import apply_effects

    out: set[str] = set()
    for cand in candidates:
        info = effect_info(cand.name, current.model)
        if info.kind not in SIGN_KINDS or cand.score.status == "duplicate":
            continue
        try:
            model = apply_effects(current.model, [cand.name])
        except PendidError:
            continue
        trials = [np.concatenate([current.values, [-1.0]])]
        if ctx.p_start is not None:
            # the config's start values: a base fitted to reversed data may have wandered far from them
            start = current.values.copy()
            start[: ctx.p_start.size] = ctx.p_start
            trials.append(np.concatenate([start, [-1.0]]))
        sse = np.inf
        for values in trials:
            try:
                y_sim = simulate_fit(ctx, model, values, reconcile_x0(ctx, model, values, current.x0), ctx.train)
            except (RuntimeError, ValueError):
                continue
            trial = float(sum(g[3] for g in residual_groups(model, ctx.train, y_sim, ctx.weights)))
            if np.isfinite(trial):
                sse = min(sse, trial)
        if np.isfinite(sse) and sse < current.train_sse:
            out.add(cand.name)
            gain = 1.0 - sse / current.train_sse
            cand.score.note = (cand.score.note + "; " if cand.score.note else "") + (
                f"reversing it lowers the training SSE by {100 * gain:.1f} % with the current parameters")
    return out


def _candidate_names(model, opts: DiagnoseConfig) -> list[str]:
    names = candidate_effects(model)
    if opts.candidates is not None:
        names = [n for n in names if n in opts.candidates]
    return [n for n in names if n not in opts.exclude]


def _admissible(t: ScoreTest, alpha: float) -> bool:
    return t.status == "tested" and t.p_adjusted < alpha


def _evidence(ctx: Context, current: Fit, opts: DiagnoseConfig, step: Step,
              say: Callable[[str], None]) -> tuple[list[Candidate], int]:
    """Score-test the candidates at ``current``; returns those to refit, best first, and how many were tested.

    When the simulation of ``current`` does not follow its runs
    (:func:`pendid.diagnose.plausibility.unfollowed`) it is kept on
    ``step.unfollowed``: the candidates are scored and refitted as ever (a
    sensor wired the other way round makes a base model fail that badly, and
    its refit follows the runs), but a refit is kept only if its own
    simulation follows them (:func:`pendid.diagnose.keep.decide`): an effect that only rescues
    part of a lost simulation is not named.
    """
    k = step.index
    lost = unfollowed(current)
    if lost:
        step.unfollowed = lost
        say(f"step {k}: the simulation does not follow the runs ({'; '.join(lost)})")
    with progress.phase(f"step {k}: scoring candidates", unit="candidates"):
        _score_candidates(ctx, current, opts, step, say)
    # a reversed sign is a discrete alternative: try it directly (one simulation each)
    flips = _flip_checks(ctx, current, step.candidates) if current.objective != "prediction_error" else set()
    # Bonferroni over the candidates tested at this step: family-wise level alpha
    n_tested = sum(1 for c in step.candidates if c.score.status == "tested")
    for c in step.candidates:
        if c.score.status == "tested":
            c.score.p_adjusted = min(1.0, c.score.p_value * n_tested)
    ranked = sorted(
        (c for c in step.candidates if _admissible(c.score, opts.alpha) or c.name in flips),
        key=lambda c: (c.name not in flips, c.score.log10_p, -c.score.explained),
    )
    return ranked, n_tested


def _score_candidates(ctx: Context, current: Fit, opts: DiagnoseConfig, step: Step, say: Callable[[str], None]) -> None:
    """Score-test every candidate effect at the fit ``current``; appends one :class:`Candidate` each to ``step``."""
    names = _candidate_names(current.model, opts)
    if current.objective == "prediction_error":  # LM tests from the likelihood's gradient and information
        from pendid.diagnose.likelihood import likelihood_score_tests

        _record_scores(step, likelihood_score_tests(ctx, current, names), names, say)
        return
    lin = base_linearization(
        current.model, current.values, ctx.train, free=current.free,
        estimated_states=ctx.identify.estimate_initial_state, x0=current.x0, weights=ctx.weights,
        at_bound=[n for n in current.free if current.at_bound[current.model.parameter_index(n)]],
        controller=ctx.controller, simulation=ctx.simulation,
    )
    try:
        tests = score_tests(names, lin, correction=opts.correction)
    except (PendidError, RuntimeError, np.linalg.LinAlgError, ValueError):
        tests = {}  # fall back to one at a time, so that one failing candidate does not stop the others
        for name in names:
            try:
                tests[name] = score_test(name, lin, correction=opts.correction)
            except (PendidError, RuntimeError, np.linalg.LinAlgError, ValueError) as exc:
                tests[name] = ScoreTest(name, status="failed", note=str(exc).splitlines()[0][:200])
    _record_scores(step, tests, names, say)


def _record_scores(step: Step, tests: dict, names: list[str], say: Callable[[str], None]) -> None:
    """One :class:`Candidate` per score test on ``step``, twins marked, each said."""
    k = step.index
    mark_twins(tests)  # candidates that these runs cannot tell from each other
    for name in names:
        test = tests[name]
        step.candidates.append(Candidate(step=k, name=name, score=test))
        progress.update(info=f"{name}: {test.status}")
        say(f"step {k}: score {name}: {test.status} p = {test.p_value:.3g} ({test.note or test.variant})")


def _refit_ranked(
    ctx: Context, current: Fit, opts: DiagnoseConfig, ranked: list[Candidate], k: int, say: Callable[[str], None],
    executor=None, source: dict | None = None,
) -> list[Candidate]:
    """Refit the ranked candidates in batches until one is kept (or the refit budget is spent); returns the kept.

    With a parallel ``executor`` each batch is refitted at once
    (:func:`pendid.diagnose.jobs.refit_round`); the decisions are the same.
    """
    kept: list[Candidate] = []
    done = 0
    while ranked and done < opts.max_refits and not kept:
        batch = ranked[: min(opts.refit, opts.max_refits - done)]
        ranked = ranked[len(batch):]
        ahead = refit_round(ctx, current, opts, batch, executor, source)
        for cand in batch:
            if kept and cand.score.log10_p > opts.evidence_ratio * min(c.score.log10_p for c in kept) \
                    and cand.score.explained < opts.evidence_ratio * max(c.score.explained for c in kept):
                cand.reason = (f"not refitted: far less evidence than the kept {kept[0].name} "
                               f"(log10 p {cand.score.log10_p:.1f} against {kept[0].score.log10_p:.1f}, "
                               f"explains {100 * cand.score.explained:.0f} % against "
                               f"{100 * kept[0].score.explained:.0f} %)")
                continue
            screened = screen_reason(cand, kept, current, opts)  # pendid.diagnose.screen
            if screened:
                cand.reason = screened
                say(f"step {k}: {cand.name}: {screened}")
                continue
            progress.update(0, f"refitting {cand.name}")
            if cand.name in ahead:
                fit, error = ahead[cand.name]
            else:
                fit, error = refit_candidate(ctx, current, cand.name, *refit_start(ctx, current, cand, opts))
            if fit is None:
                cand.refit_error = error
                cand.reason = f"refit failed: {cand.refit_error}"
                progress.update(1, f"{cand.name}: refit failed")
                continue
            cand.fit = fit
            decide(ctx, cand, current, opts)
            progress.update(1, f"{cand.name}: {'kept' if cand.kept else 'not kept'}")
            say(f"step {k}: refit {cand.name}: {cand.reason} ({cand.fit.seconds:.1f} s)")
            done += 1
            if cand.kept:
                kept.append(cand)
    return kept


def _confounded_lead(ctx: Context, step: Step, best: Candidate, opts: DiagnoseConfig, n_tested: int) -> Candidate | None:
    """The confounded rival of ``best`` (:func:`pendid.diagnose.choice.confounded_rivals`) still significant at its fit.

    Each rival is score-tested again at ``best``'s refit (Bonferroni over the
    step's ``n_tested``): if ``best`` explains what the rival saw, the rival's
    evidence is gone; if not, ``best`` may only stand in for it.
    """
    rivals = confounded_rivals(step.candidates, best, opts)
    if not rivals:
        return None
    fit = best.fit
    lin = base_linearization(
        fit.model, fit.values, ctx.train, free=fit.free, estimated_states=ctx.identify.estimate_initial_state,
        x0=fit.x0, weights=ctx.weights, at_bound=[n for n in fit.free if fit.at_bound[fit.model.parameter_index(n)]],
        controller=ctx.controller, simulation=ctx.simulation,
    )
    for rival in rivals:
        try:
            again = score_test(rival.name, lin, correction=opts.correction)
        except (PendidError, RuntimeError, np.linalg.LinAlgError, ValueError):
            continue
        p = min(1.0, again.p_value * n_tested)
        rival.score.note = (rival.score.note + "; " if rival.score.note else "") + (
            f"at the fit with {best.name}: p = {again.p_value:.3g} (x {n_tested} = {p:.3g})")
        if again.status == "tested" and p < opts.alpha:
            return rival
    return None


def _restarted_base(ctx: Context, step: Step, say: Callable[[str], None]) -> tuple[Fit, Candidate] | None:
    """The base refitted from the best refit of ``step`` whose simulation follows the runs, if the base then follows.

    A base fit can stay stuck where its simulation leaves the runs (four
    real 19 s QUBE-Servo 2 runs closed loop: from the maker's values
    Gauss-Newton did not move) while a candidate's refit, from another start,
    finds a model that follows them: the sign refits start with the sign
    reversed and fixed (the theta sign came back at +0.98, validation 92 %
    and 90 %, issue 14), and a spring's refit got there too.  Whether the
    effect or only the new start did it is settled by refitting the base
    model from that refit's base parameters: when the base then follows, the
    search starts again from it, and every effect must prove itself against
    a base that follows; when it does not (a sensor that is reversed), the
    effect is needed to follow the runs and the step's decision stands.
    """
    from pendid.diagnose.refit import refit_base_from

    donors = [c for c in step.candidates if c.fit is not None and not unfollowed(c.fit)]
    if not donors:
        return None
    donor = min(donors, key=lambda c: c.fit.validation_sse)
    try:
        fit = refit_base_from(ctx, step.start, donor.fit)
    except PendidError as exc:
        say(f"step {step.index}: the base restarted from the {donor.name} refit failed: {exc}")
        return None
    if unfollowed(fit):
        return None
    say(f"step {step.index}: the base restarted from the {donor.name} refit follows the runs")
    return fit, donor


def _no_gain_reason(step: Step, opts: DiagnoseConfig) -> str:
    """Why a step that kept no candidate ends the search."""
    if step.unfollowed:
        refitted = [c.name for c in step.candidates if c.fit is not None]
        tried = (f"no refitted candidate ({', '.join(refitted)}) makes it follow" if refitted
                 else "no candidate was refitted")
        return (f"the model's simulation does not follow the runs ({'; '.join(step.unfollowed)}); "
                f"no effect is named from a simulation that has left the data, and {tried}")
    tested = [c for c in step.candidates if c.score.status == "tested"]
    if not any(_admissible(c.score, opts.alpha) for c in step.candidates):
        return (
            f"no candidate is significant at the {opts.alpha:g} level (Bonferroni over {len(tested)})"
            if tested else "no candidate could be tested"
        )
    return "no refitted candidate improves the validation runs and the criterion together"


def discovery_wanted(ctx: Context, steps: list[Step], opts: DiagnoseConfig) -> bool:
    """Whether the search beyond the library runs after ``steps`` (``diagnose.discover``).

    ``auto``: when the last rung's training residuals still alarm and no
    library effect was kept anywhere on the ladder; they alarm when not
    white, and by prediction error also when a process noise stands far
    above its floor (:func:`pendid.diagnose.likelihood.noise_alarms`: the
    filter's innovations stay white while the noise carries the missing
    force).  ``True``: always (:func:`pendid.discover.discover_after_ladder`
    then runs it when the last step kept nothing); ``False``: never.
    """
    if opts.discover != "auto":
        return bool(opts.discover)
    if any(s.chosen is not None for s in steps):
        return False
    last = steps[-1]
    if last.unfollowed:  # a force fitted to a simulation that has left the data would be its rescue, not the rig's
        return False
    if not last.analysis.white:
        return True
    from pendid.diagnose.likelihood import noise_alarms

    return bool(noise_alarms(ctx, last.start))


def search(
    ctx: Context,
    base: Fit,
    opts: DiagnoseConfig,
    *,
    log: Callable[[str], None] | None = None,
    executor=None,
    restart: bool = True,
) -> list[Step]:
    """Run the diagnosis loop from the base fit; returns the steps (the ladder is each step's start + the last chosen).

    ``executor`` (a :class:`pendid.executor.Executor`) runs each round's
    candidate refits (:mod:`pendid.diagnose.jobs`); default: in this process.
    ``restart``: when a step's start does not follow its runs and a refit
    does, the base refitted from that refit's base parameters
    (:func:`_restarted_base`) replaces it if it follows, and the search
    starts again from there (once); the first step's ``restart`` then records
    the base fit it replaced.
    """
    from pendid.diagnose.jobs import job_source

    say = log or progress.note  # each score and refit: a detail line of the open phase (shown by -v)
    source = job_source(ctx) if executor is not None and executor.kind != "serial" else None
    steps: list[Step] = []
    current = base
    for k in range(1, opts.max_effects + 2):
        t0 = time.perf_counter()
        analysis = residual_analysis(ctx, current, max_lag=opts.max_lag)
        step = Step(index=k, start=current, analysis=analysis)
        steps.append(step)
        if opts.stop_when_white and analysis.white and k > 1:
            step.stop_reason = "the training residuals are white"
            break
        if k > opts.max_effects:
            step.stop_reason = f"max_effects = {opts.max_effects} effects added"
            break
        ranked, n_tested = _evidence(ctx, current, opts, step, say)
        with progress.phase(f"step {k}: refitting candidates", total=min(len(ranked), opts.max_refits),
                            unit="candidates") as ph:
            kept = _refit_ranked(ctx, current, opts, ranked, k, say, executor, source)
            ph.summary = f"{ph.done} refitted, {', '.join(c.name for c in kept) or 'none'} improving the fit"
            ph.total = ph.done  # the rest of the ranking was not needed
        step.seconds = time.perf_counter() - t0
        if step.unfollowed and restart:  # stuck where its simulation leaves the runs, or in need of the effect?
            rebased = _restarted_base(ctx, step, say)
            if rebased is not None:
                fit, donor = rebased
                again = search(ctx, fit, opts, log=log, executor=executor, restart=False)
                again[0].restart = Restart(original=base, donor=donor)
                return again
        if not kept:
            step.stop_reason = _no_gain_reason(step, opts)
            break
        step.choice = choose(ctx, kept, opts)
        best = next(c for c in kept if c.chosen)
        step.confounded = _confounded_lead(ctx, step, best, opts, n_tested)
        if step.confounded is not None:  # the strongest evidence is a pair the runs cannot separate: no third name
            best.chosen = False
            who = ", ".join(step.confounded.score.confounded_with)
            step.stop_reason = (f"the strongest evidence ({step.confounded.name}, p = {step.confounded.score.p_value:.2g}) "
                                f"is for an effect these runs cannot tell from {who}; {best.name} is not named for it")
            say(f"step {k}: {step.stop_reason}")
            break
        step.chosen = best
        if step.choice.note:
            say(f"step {k}: choice: {step.choice.note}")
        with progress.phase(f"step {k}: width refit") as ph:
            step.width = width_refit(ctx, best, opts, lambda m: say(f"step {k}: {m}"))
            ph.summary = f"{best.name} refitted with its width free" if step.width is not None else "not needed"
        step.seconds = time.perf_counter() - t0
        current = step.rung
    if discovery_wanted(ctx, steps, opts):  # beyond the library: the force the last rung lacks (pendid.discover)
        from pendid.discover import discover_after_ladder

        steps[-1].discovery = discover_after_ladder(ctx, steps, opts, log=say)
    return steps
