"""Score (Lagrange-multiplier) tests of candidate effects at the base fit, corrected for correlated residuals.

The test needs no refit.  At the base estimate ``theta`` (free base
parameters and estimated initial states) the extended model with the
candidate's parameters ``beta`` at their neutral values *is* the base model,
so its simulation is the base simulation.  With ``r`` the weighted residual
rows of the training runs, ``J_theta`` and ``J_beta`` the Jacobians of the
weighted simulated outputs (:func:`pendid.identify.seeds.run_sensitivities`,
forward AD through the rollout), the candidate's evidence is the part of ``J_beta`` the
base parameters cannot reproduce::

    Jt = (I - P_theta) J_beta,      P_theta: projection onto span(J_theta)
    s  = Jt^T r                     (the score; J_theta^T r = 0 at the optimum)
    LM = s^T V^-1 s  ~  chi2(q)     q = number of columns

For white residuals of variance ``s2``, ``V = s2 Jt^T Jt`` gives the textbook
LM statistic.  Simulation-error residuals are not white (a misfit, slow
noise, encoder quantisation at rest), which would make that statistic, and
every p-value, far too large.  Two corrections are available:

``prewhiten`` (default): feasible GLS with an AR model of the residuals.
    Per run and output an AR model (Yule-Walker, order by BIC up to 20) is
    fitted to the residual that remains after the candidate's linearised
    step ``r - Jt c``, ``c = (Jt^T Jt)^-1 s``; residual and columns are
    filtered with it (``e[k] - sum_i a_i e[k - i]``) and scaled by the filtered
    remaining residual's standard deviation, and the iid statistic of the
    filtered data is chi-square with ``q`` degrees of freedom under the null.
    Fitting the AR model to the residual *after* the candidate (the
    Cochrane-Orcutt way) keeps a slow signature -- an offset, a drift -- from
    being taken for correlated noise and filtered away; under the null the
    two residuals coincide.
``hac``: the variance of ``s`` under residuals with the autocovariance
    estimated from ``r`` itself::

        V = sum_runs sum_{|l| <= L} w_l sum_{o, o'} gamma_{o o'}(l) C^{o o'}(l)
        C^{o o'}(l) = sum_k Jt[k + l, o] Jt[k, o']^T

    ``gamma`` is the (uncentred, biased) residual cross-covariance between
    outputs ``o``, ``o'`` at lag ``l`` within a run, ``w_l = 1 - |l| / (L + 1)``
    the Bartlett taper (which keeps ``V`` positive semi-definite), and ``L``
    the bandwidth of Andrews' (1991) AR(1) plug-in rule for the Bartlett
    kernel (:func:`pendid.identify.uncertainty.bartlett_bandwidth`, the rule
    of the robust parameter intervals), ``L = 1.1447 (a N)^(1/3)``, ``a = 4 rho^2 / ((1 - rho)^2 (1 + rho)^2)``
    with ``rho`` the residuals' lag-one autocorrelation (capped at ``N / 4``).
    A Newey-West long-run variance built from the residual's
    autocovariance rather than from the score contributions ``Jt_k r_k``
    (which contain the alternative's own signature and cancel the
    statistic); for white residuals it reduces to ``s2 Jt^T Jt``.  It is
    conservative when the residual is mostly misfit: on the shipped SRV02
    runs (datasets/furuta_srv02) it leaves the arm's Coulomb friction at
    p = 0.0065, 0.08 after Bonferroni over 13 candidates, where ``prewhiten``
    gives about 1e-719.

Both are calibrated on clean data (``scripts/bench_diagnose.py``).

Effects whose parameters sit at a bound at their neutral value (a friction
coefficient cannot be negative) are tested one-sided: when the linearised
step ``(Jt^T Jt)^-1 s`` points out of the admissible side the p-value is 1,
otherwise ``P(chi2(1) > LM) / 2`` (the chi-bar-square mixture).

Parameters whose Jacobian vanishes at the neutral point are handled per
effect (see :func:`designs`): ``q_rest`` while ``k_spring = 0`` (two columns:
the stiffness derivative at two rest positions, spanning "force ``-q``" and
"constant force"), ``vs`` while ``Fst = 0`` (the ``Fst`` derivative at a grid
of Stribeck velocities, Bonferroni over the grid), ``u_sat_inv`` (secants
``yhat(c_k) - yhat(0)`` at limits ``u_max = f max|u|``, Bonferroni), and the
input delay (its one-sided derivative, evaluated at ``tau = 1e-6 dt``).

A candidate whose columns lie in the span of the base columns (relative
residual below :data:`DUPLICATE_TOLERANCE`) duplicates free base parameters
(``viscous_friction:arm`` and a free ``Br``; ``input_gain`` and a free ``Rm``
with ``km``) and is not tested; one whose columns are zero is not testable
from these runs.

The pieces live beside this module: the base residuals and Jacobian in
:mod:`pendid.diagnose.linearization`, the two corrections in
:mod:`pendid.diagnose.covariance`, the variants of each effect in
:mod:`pendid.diagnose.designs`; their names are re-exported here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy import stats as _stats

from pendid.diagnose.confounding import CONFOUND_TOLERANCE, confounders, mark_twins
from pendid.diagnose.covariance import bartlett_bandwidth, lm_prewhitened, long_run_covariance
from pendid.diagnose.designs import Variant, designs
from pendid.diagnose.linearization import BaseLinearization, base_linearization
from pendid.effects import apply_effects
from pendid.models.base import PlantModel

__all__ = [
    "DUPLICATE_TOLERANCE",
    "CONFOUND_TOLERANCE",
    "confounders",
    "mark_twins",
    "BaseLinearization",
    "Variant",
    "ScoreTest",
    "base_linearization",
    "designs",
    "linearised_lr",
    "score_test",
    "long_run_covariance",
    "bartlett_bandwidth",
]

#: a candidate column whose part outside span(J_theta) is below this fraction of its norm is a duplicate
DUPLICATE_TOLERANCE = 1e-6
#: a column below this fraction of the residual norm (per unit parameter scale) does not act on the outputs
ZERO_TOLERANCE = 1e-12


# ------------------------------------------------------------ the test
@dataclass
class ScoreTest:
    """Result of the score test of one candidate.

    Attributes
    ----------
    name : str
    statistic : float
        LM statistic of the best variant (NaN when not tested).
    dof : int
    p_value : float
        Of the best variant, one-sided where the effect's parameter is bounded
        at neutral, Bonferroni-corrected over the variants.
    explained : float
        Share of the training residual sum of squares the linearised candidate
        explains (``r^T P_Jt r / r^T r``; no correction for correlation).
    variant : str
    start : dict
        Start values of the effect's parameters for the refit (linearised step, clipped to bounds).
    starts : list of dict
        The start of every variant with admissible evidence (the stiction
        grid of Stribeck velocities, the saturation limits): the refit
        starts from the one whose simulation fits the training runs best.
    status : str
        ``tested``, ``duplicate`` (with ``note`` naming the base parameters),
        ``not testable`` or ``failed``.
    note : str
    bandwidth : int
        Largest Bartlett bandwidth used, samples.
    direction : list of ndarray
        Per training run, the linearised change of the simulated outputs the
        candidate predicts (N, ny), unweighted (for the signature figures).
    lr_linear : float
        The fall of ``-2 log L`` (the criteria's likelihood, one variance per
        training (run, output) group, :mod:`pendid.diagnose.refit`) that the
        linearised step predicts, :func:`linearised_lr`; the refit's own fall
        approximates it (the screen of :func:`pendid.diagnose.engine.search`).
    """

    name: str
    statistic: float = float("nan")
    dof: int = 0
    p_value: float = 1.0
    explained: float = 0.0
    variant: str = ""
    start: dict = field(default_factory=dict)
    status: str = "tested"
    note: str = ""
    bandwidth: int = 0
    log10_p: float = 0.0
    p_adjusted: float = 1.0
    direction: list = field(default_factory=list)
    starts: list = field(default_factory=list)
    independent: float = float("nan")
    lr_linear: float = float("nan")
    confounded_with: list = field(default_factory=list)
    twins: list = field(default_factory=list)
    signature: np.ndarray | None = field(default=None, repr=False)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "statistic": self.statistic,
            "dof": self.dof,
            "p_value": self.p_value,
            "p_adjusted": self.p_adjusted,
            "log10_p": self.log10_p,
            "explained": self.explained,
            "variant": self.variant,
            "status": self.status,
            "note": self.note,
            "start": dict(self.start),
            "bandwidth": self.bandwidth,
            "independent": self.independent if math.isfinite(self.independent) else None,
            "lr_linear": self.lr_linear if math.isfinite(self.lr_linear) else None,
            "confounded_with": list(self.confounded_with),
            "twins": list(self.twins),
        }


def _evaluate_columns(base: BaseLinearization, ext: PlantModel, p_ext: np.ndarray, plan: dict) -> dict:
    """Columns of every (candidate, variant) of ``plan`` on the model ``ext`` that carries them all.

    ``plan`` maps candidate name -> list of Variant.  The tangent columns of
    all candidates are computed together: the ``j``-th evaluation point of
    every candidate is set at once (they all leave the model at the base
    model) and one rollout gives all their tangents, differentiated along
    the tangent parameters of that slot's points (slots with the same
    tangents share their compiled functions).  Returns
    ``{(name, variant index): per-run arrays (N, ny, q)}``.
    """
    nx = ext.nx
    nz = nx + ext.np_
    # flatten each candidate's points: slot j -> [(name, variant index, point index, values, tangents)]
    slots: dict[int, list] = {}
    for name, variants in plan.items():
        j = 0
        for vi, var in enumerate(variants):
            for pi, (values, tangents) in enumerate(var.points):
                slots.setdefault(j, []).append((name, vi, pi, values, tangents))
                j += 1
    parts: dict[tuple, dict[int, list]] = {}
    for j, entries in sorted(slots.items()):
        # the slot's own tangents only: the later slots hold a few candidates (stiction's Stribeck velocities, a
        # spring's second rest position), and a rollout's cost grows with its seed directions
        seeds = sorted({ext.parameter_index(t) for *_, tangents in entries for t in tangents})
        if not seeds:
            continue
        D = np.zeros((nz, len(seeds)))
        D[[nx + i for i in seeds], np.arange(len(seeds))] = 1.0
        _consistent_starts(base, ext, p_ext, D)
        p_pt = p_ext.copy()
        cols = []
        for name, vi, pi, values, tangents in entries:
            for k, v in values.items():
                p_pt[ext.parameter_index(k)] = v
            for t in tangents:
                cols.append((name, vi, pi, seeds.index(ext.parameter_index(t))))
        sens = base.sensitivities(ext, p_pt, D)
        for name, vi, pi, c in cols:
            parts.setdefault((name, vi), {}).setdefault(pi, []).append([s.dy[:, :, c : c + 1] for s in sens])
    out: dict[tuple, list[np.ndarray]] = {}
    for name, variants in plan.items():
        for vi, var in enumerate(variants):
            blocks = []  # list of per-run lists
            for pi in range(len(var.points)):
                blocks.extend(parts.get((name, vi), {}).get(pi, []))
            for pname, trial in var.secants:
                p2 = p_ext.copy()
                i = ext.parameter_index(pname)
                p2[i] = trial
                sens = base.sensitivities(ext, p2, np.zeros((nz, 0)))
                neutral = ext.parameters[i].nominal
                blocks.append([((s.y - b.y) / (trial - neutral))[:, :, None] for s, b in zip(sens, base.sens)])
            if blocks:
                out[(name, vi)] = [np.concatenate([blk[r] for blk in blocks], axis=2) for r in range(len(base.runs))]
    return out


def _consistent_starts(base: BaseLinearization, ext: PlantModel, p_ext: np.ndarray, D: np.ndarray) -> None:
    """Add to each seed of ``D`` the change of the initial state that keeps the first sample where it was recorded.

    A run's initial state takes a state that an output measures from that
    output's first sample (:func:`pendid.diagnose.refit.consistent_runs` does
    the same for a refit): an output effect's parameter then moves the start
    too, ``dx_j = -(dh_o/dp) / (dh_o/dx_j)``.  Without it a theta sensor offset
    in closed loop looks testable, when its start moves with it and the
    controller, seeing the same reading, does the same: no output changes.
    Applied where every training run agrees on that change (an offset; a
    sign's change depends on each run's start) and the state is not
    estimated (then its own column takes it).
    """
    import casadi as ca

    from pendid.identify.runs import output_state_map

    smap = output_state_map(base.model)
    estimated = {base.model.state_index(n) for n in base.estimated_states}
    if not smap or not base.runs:
        return
    nx = ext.nx
    jac = ca.Function("hjac", [ext.x, ext.p], [ca.jacobian(ext.y, ext.x), ca.jacobian(ext.y, ext.p)])
    for j, o in smap.items():
        if j in estimated:
            continue
        change = None
        for run in base.runs:
            x0 = np.asarray(base.x0.get(run.name, run.x0), dtype=float)
            y0 = run.y[0, o]
            if ext.output_names[o] not in run.measured or not np.isfinite(y0) or \
                    abs(run.x0[j] - y0) > 1e-12 * max(1.0, abs(y0)):
                change = None  # this run's start was not read from the first sample
                break
            hx, hp = (np.array(v) for v in jac(x0, p_ext))
            if abs(hx[o, j]) < 1e-12:
                change = None
                break
            c = -(hp[o] @ D[nx:, :]) / hx[o, j]
            if change is not None and not np.allclose(c, change, rtol=1e-9, atol=1e-12):
                change = None
                break
            change = c
        if change is not None:
            D[j, :] += change


def _rows(base: BaseLinearization, cols_runs: list[np.ndarray]) -> np.ndarray:
    sw = np.sqrt(np.where(base.weights > 0, base.weights, 0.0))
    blocks = []
    for idx, dy in zip(base.index, cols_runs):
        blocks.append(dy[idx[:, 0], idx[:, 1], :] * sw[idx[:, 1]][:, None])
    return np.vstack(blocks)


def _lm(base: BaseLinearization, Jt: np.ndarray, signs: Sequence[int], correction: str):
    """LM statistic and p-value; returns (stat, p, log10 p, explained, coefficients, bandwidth or AR order)."""
    r = base.r_all
    s = Jt.T @ r
    if correction == "prewhiten":
        stat_w, coef_w, order = lm_prewhitened(base, Jt)
    ny = base.model.ny
    V = np.zeros((Jt.shape[1], Jt.shape[1]))
    Lmax = 0
    row = 0
    for run, idx, rr in zip(base.runs, base.index, base.r):
        n = run.n_samples
        E = np.zeros((n, ny))
        G = np.zeros((n, ny, Jt.shape[1]))
        m = rr.size
        E[idx[:, 0], idx[:, 1]] = rr
        G[idx[:, 0], idx[:, 1], :] = Jt[row : row + m]
        row += m
        if correction != "prewhiten":
            Vr, L = long_run_covariance(E, G)
            V += Vr
            Lmax = max(Lmax, L)
    H = Jt.T @ Jt
    try:
        coef = np.linalg.lstsq(H, s, rcond=None)[0]
        if correction == "prewhiten":
            stat, Lmax = stat_w, order
        else:
            stat = float(s @ np.linalg.lstsq(V, s, rcond=None)[0])
        explained = float(s @ coef) / max(float(r @ r), 1e-300)
    except np.linalg.LinAlgError:
        return float("nan"), 1.0, 0.0, 0.0, np.zeros(Jt.shape[1]), Lmax
    q = Jt.shape[1]
    stat = max(stat, 0.0)
    if q == 1 and signs and signs[0] != 0:
        if np.sign(coef[0]) != signs[0]:
            return stat, 1.0, 0.0, explained, coef, Lmax
        logsf = _chi2_logsf(stat, 1) + math.log(0.5)
    else:
        logsf = _chi2_logsf(stat, q)
    return stat, float(math.exp(logsf)), logsf / math.log(10), explained, coef, Lmax


def linearised_lr(base: BaseLinearization, step: np.ndarray) -> float:
    """Fall of ``-2 log L = sum_g n_g log(RSS_g / n_g)`` when the weighted residual rows become ``r - step``.

    ``step`` (rows of ``base.r_all``) is a linearised change of the weighted
    simulated outputs; ``g`` runs over the (training run, output) groups, as
    in the criteria of :class:`pendid.diagnose.refit.Fit`.  Infinite when a
    group's residual would vanish.
    """
    out, row = 0.0, 0
    for rr, idx in zip(base.r, base.index):
        new = rr - step[row : row + rr.size]
        row += rr.size
        for o in np.unique(idx[:, 1]):
            sel = idx[:, 1] == o
            rss0, rss1 = float(rr[sel] @ rr[sel]), float(new[sel] @ new[sel])
            if rss0 > 0:
                out += int(sel.sum()) * (math.log(rss0 / rss1) if rss1 > 0 else math.inf)
    return out


def _chi2_logsf(x: float, q: int) -> float:
    """``log P(chi2(q) > x)``, finite for large ``x`` (leading term of the asymptotic series beyond scipy's range)."""
    value = float(_stats.chi2.logsf(x, q))
    if math.isfinite(value) or not math.isfinite(x):
        return value
    return -x / 2 + (q / 2 - 1) * math.log(x / 2) - math.lgamma(q / 2)


def score_tests(names: Sequence[str], base: BaseLinearization, *, correction: str = "prewhiten") -> dict[str, ScoreTest]:
    """Score tests of the effects ``names`` at the base fit (see the module docstring).

    All candidates are put on one extended model (at their neutral values it
    is the base model, and each one's derivative is its own), so one rollout
    per evaluation point gives every candidate's columns.  A candidate that
    cannot go on the model together with the others is tested on its own.

    ``correction``: ``prewhiten`` (AR filter of each residual, the default)
    or ``hac`` (long-run variance from the residual autocovariance).

    Returns
    -------
    dict
        Name -> :class:`ScoreTest`, in the order of ``names``.
    """
    results: dict[str, ScoreTest] = {}
    plan: dict[str, list[Variant]] = {}
    for name in names:
        try:
            apply_effects(base.model, [name])
            variants = designs(name, base)
        except Exception as exc:  # an effect that cannot be applied to this model
            results[name] = ScoreTest(name, status="not testable", note=str(exc).splitlines()[0][:200])
            continue
        if not variants:
            results[name] = ScoreTest(name, status="not testable", note="the runs give nothing to test it with (zero input?)")
            continue
        plan[name] = variants
    groups: list[list[str]] = [list(plan)] if plan else []
    try:
        ext = apply_effects(base.model, list(plan)) if plan else None
    except Exception:  # effects that cannot be combined: one model each
        groups = [[n] for n in plan]
        ext = None
    for group in groups:
        model = ext if ext is not None else apply_effects(base.model, group)
        neutral = [q.nominal for q in model.parameters[base.model.np_ :]]
        p_ext = np.concatenate([base.p, neutral])
        columns = _evaluate_columns(base, model, p_ext, {n: plan[n] for n in group})
        for name in group:
            results[name] = _test_one(name, base, plan[name], columns, correction)
    return {n: results[n] for n in names}


def score_test(name: str, base: BaseLinearization, *, correction: str = "prewhiten") -> ScoreTest:
    """Score test of one effect ``name`` at the base fit (:func:`score_tests` for several at once)."""
    return score_tests([name], base, correction=correction)[name]


def _test_one(name: str, base: BaseLinearization, variants: list[Variant], columns: dict, correction: str) -> ScoreTest:
    best: ScoreTest | None = None
    n_var = len(variants)
    rnorm = float(np.linalg.norm(base.r_all))
    notes = []
    starts: list[dict] = []
    for vi, variant in enumerate(variants):
        cols = columns.get((name, vi))
        if cols is None:
            continue
        J = _rows(base, cols)
        if not np.all(np.isfinite(J)):
            notes.append(f"{variant.label}: the sensitivities are not finite")
            continue
        norms = np.linalg.norm(J, axis=0)
        scale = np.where(norms > 0, norms, 1.0)
        Js = J / scale
        Jt = base.project_out(Js)
        zero = norms <= ZERO_TOLERANCE * max(rnorm, 1.0)
        if np.all(zero):
            notes.append("the outputs of these runs do not depend on it")
            continue
        # duplicates: in the span of every base column, bounded ones included
        Qa = base.Q_all
        left_all = np.linalg.norm(Js - Qa @ (Qa.T @ Js), axis=0)
        dup = (left_all < DUPLICATE_TOLERANCE) & ~zero
        if np.all(dup | zero):
            who = confounders(base, Js[:, np.argmax(norms)])
            return ScoreTest(name, status="duplicate", independent=float(np.max(left_all)), confounded_with=who,
                             note="duplicates free base parameter(s) " + ", ".join(who) if who else "duplicates the base model")
        keep = ~(dup | zero)
        independent = float(np.max(left_all[keep]))
        signs = tuple(np.array(variant.signs)[keep]) if variant.signs else ()
        stat, p, lp, explained, coef_s, L = _lm(base, Jt[:, keep], signs, correction)
        # coefficients in parameter units: Jt columns were scaled by 1/norm; the coefficient of the
        # projected columns is that of the raw columns with the base parameters refitted (Frisch-Waugh)
        coef = np.zeros(J.shape[1])
        coef[keep] = coef_s / scale[keep]
        p_adj = min(1.0, p * n_var)
        lp_adj = min(0.0, lp + math.log10(n_var))
        cand = ScoreTest(
            name, statistic=stat, dof=int(keep.sum()), p_value=p_adj, log10_p=lp_adj, explained=explained,
            variant=variant.label, bandwidth=L, independent=independent,
        )
        if independent < CONFOUND_TOLERANCE:
            cand.confounded_with = confounders(base, Js[:, keep][:, int(np.argmax(left_all[keep]))])
        # the signature the base parameters cannot reproduce, unit norm (comparing candidates with each other)
        sig = Jt[:, keep] @ coef_s if np.any(coef_s) else Jt[:, keep][:, 0]
        cand.lr_linear = linearised_lr(base, Jt[:, keep] @ coef_s)
        nrm = float(np.linalg.norm(sig))
        cand.signature = sig / nrm if nrm > 0 else None
        if variant.starts is not None:
            try:
                cand.start = {k: float(v) for k, v in variant.starts(coef).items()}
            except Exception:  # a start that cannot be formed: start from neutral
                cand.start = {}
        # the linearised change of the outputs the candidate predicts, per run (unweighted)
        cand.direction = [np.einsum("nyq,q->ny", dy, coef) for dy in cols]
        if cand.start and cand.p_value < 1.0:
            starts.append(dict(cand.start))
        if best is None or (cand.log10_p, -cand.explained) < (best.log10_p, -best.explained):
            best = cand
    if best is None:
        return ScoreTest(name, status="not testable", note="; ".join(notes))
    best.starts = starts or ([dict(best.start)] if best.start else [])
    return best
