"""Score (Lagrange-multiplier) tests of candidate effects at the base fit, corrected for correlated residuals.

The test needs no refit.  At the base estimate ``theta`` (free base
parameters and estimated initial states) the extended model with the
candidate's parameters ``beta`` at their neutral values *is* the base model,
so its simulation is the base simulation.  With ``r`` the weighted residual
rows of the training runs, ``J_theta`` and ``J_beta`` the Jacobians of the
weighted simulated outputs (:mod:`pendid.diagnose.sensitivity`, forward AD
through the rollout), the candidate's evidence is the part of ``J_beta`` the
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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np
from scipy import signal as _signal
from scipy import stats as _stats

from pendid.config import SimulationConfig
from pendid.data import Run
from pendid.diagnose.sensitivity import RunSensitivity, run_sensitivities, weighted_rows
from pendid.effects import apply_effects, effect_info
from pendid.identify.uncertainty import bartlett_bandwidth
from pendid.models.base import PlantModel

if TYPE_CHECKING:  # pragma: no cover
    from pendid.controllers import Controller

__all__ = [
    "DUPLICATE_TOLERANCE",
    "BaseLinearization",
    "Variant",
    "ScoreTest",
    "base_linearization",
    "designs",
    "score_test",
    "long_run_covariance",
    "bartlett_bandwidth",
]

#: a candidate column whose part outside span(J_theta) is below this fraction of its norm is a duplicate
DUPLICATE_TOLERANCE = 1e-6
#: a column below this fraction of the residual norm (per unit parameter scale) does not act on the outputs
ZERO_TOLERANCE = 1e-12
#: delay at which the input-delay derivative is taken, in samples (one-sided derivative at zero)
DELAY_PROBE = 1e-6
#: Stribeck velocities (rad/s or m/s) at which the stiction derivative is taken
STRIBECK_GRID = (0.03, 0.1, 0.3, 1.0)
#: saturation limits tried, as fractions of the largest input magnitude
SATURATION_FRACTIONS = (0.5, 0.7, 0.9)


# ----------------------------------------------------------------- the base
@dataclass
class BaseLinearization:
    """Residuals and base Jacobian at the base fit, training runs.

    Attributes
    ----------
    model : PlantModel
    p : ndarray, shape (np,)
    runs : list of Run
        Training runs.
    x0 : dict
        Run name -> initial state used (estimated where asked).
    weights : ndarray, shape (ny,)
    r : list of ndarray
        Weighted residual rows per run.
    index : list of ndarray, shape (m, 2)
        (sample, output) of each row.
    J : ndarray, shape (m_total, n_base)
        Base columns (free parameters, then estimated initial states per run), scaled to unit norm.
    labels : list of str
        Name of each base column.
    sens : list of RunSensitivity
    Q : ndarray, shape (m_total, rank)
        Orthonormal basis of the span of the columns projected out (interior parameters, initial states).
    Q_all : ndarray, shape (m_total, rank)
        Orthonormal basis of span(J), bounded parameters included (duplicate test).
    """

    model: PlantModel
    p: np.ndarray
    runs: list[Run]
    x0: dict
    weights: np.ndarray
    r: list[np.ndarray]
    index: list[np.ndarray]
    J: np.ndarray
    labels: list[str]
    sens: list[RunSensitivity]
    Q: np.ndarray
    Q_all: np.ndarray
    controller: object = None
    simulation: SimulationConfig = field(default_factory=SimulationConfig)

    @property
    def r_all(self) -> np.ndarray:
        return np.concatenate(self.r) if self.r else np.zeros(0)

    def project_out(self, M: np.ndarray) -> np.ndarray:
        """``(I - P_theta) M``."""
        if self.Q.shape[1] == 0:
            return M.copy()
        return M - self.Q @ (self.Q.T @ M)


def base_linearization(
    model: PlantModel,
    p: np.ndarray,
    runs: Sequence[Run],
    *,
    free: Sequence[str],
    estimated_states: Sequence[str],
    x0: dict,
    weights: np.ndarray,
    at_bound: Sequence[str] = (),
    controller: "Controller | None" = None,
    simulation: SimulationConfig | None = None,
) -> BaseLinearization:
    """Residual rows and base Jacobian of the training ``runs`` at parameters ``p``.

    ``free`` are the base model's free parameters, ``estimated_states`` the
    states whose initial value was estimated per run (each run gets its own
    columns for them).  Free parameters in ``at_bound`` stopped at a bound:
    the base fit could not move them further, so they are not projected out
    of a candidate's columns (the constrained score test: an active bound is
    a fixed parameter), but a candidate duplicating one is still a duplicate.
    """
    sim = simulation or SimulationConfig()
    nx = model.nx
    nz = nx + model.np_
    pidx = [model.parameter_index(n) for n in free]
    sidx = [model.state_index(n) for n in estimated_states]
    nb = len(pidx) + len(sidx)
    D = np.zeros((len(runs), nz, nb))
    for k in range(len(runs)):
        for j, i in enumerate(pidx):
            D[k, nx + i, j] = 1.0
        for j, i in enumerate(sidx):
            D[k, i, len(pidx) + j] = 1.0
    sens = run_sensitivities(model, p, runs, D, x0=x0, controller=controller, simulation=sim)
    rs, idxs, blocks = [], [], []
    for s in sens:
        r, J, idx = weighted_rows(model, s, weights)
        rs.append(r)
        idxs.append(idx)
        blocks.append(J)
    # per-run initial-state columns: run k's state columns are zero in the other runs' rows
    m = sum(r.size for r in rs)
    ncols = len(pidx) + len(runs) * len(sidx)
    Jb = np.zeros((m, ncols))
    labels = list(free)
    row = 0
    for k, (run, J) in enumerate(zip(runs, blocks)):
        n = J.shape[0]
        Jb[row : row + n, : len(pidx)] = J[:, : len(pidx)]
        c0 = len(pidx) + k * len(sidx)
        Jb[row : row + n, c0 : c0 + len(sidx)] = J[:, len(pidx) :]
        row += n
    for run in runs:
        labels += [f"{name}(0) of {run.name}" for name in estimated_states]
    norms = np.linalg.norm(Jb, axis=0)
    finite = np.all(np.isfinite(Jb))
    Js = Jb / np.where(norms > 0, norms, 1.0)
    interior = np.array([not (j < len(pidx) and free[j] in set(at_bound)) for j in range(ncols)], dtype=bool)
    Ji = Js[:, interior]
    if Ji.shape[1] and finite:
        U, sv, _ = np.linalg.svd(Ji, full_matrices=False)
        keep = sv > (sv[0] if sv.size else 0.0) * 1e-9
        Q = U[:, keep]
    else:
        Q = np.zeros((m, 0))
    Q_all = np.zeros((m, 0))
    if ncols and finite:
        U, sv, _ = np.linalg.svd(Js, full_matrices=False)
        Q_all = U[:, sv > (sv[0] if sv.size else 0.0) * 1e-9]
    return BaseLinearization(
        model=model, p=np.asarray(p, dtype=float), runs=list(runs), x0=dict(x0), weights=np.asarray(weights, dtype=float),
        r=rs, index=idxs, J=Js, labels=labels, sens=sens, Q=Q, Q_all=Q_all, controller=controller, simulation=sim,
    )


# ------------------------------------------------------------ long-run variance
def _cross_cov(a: np.ndarray, b: np.ndarray, L: int) -> np.ndarray:
    """``gamma(l) = sum_k a[k + l] b[k] / N`` for ``l = -L .. L``."""
    n = a.size
    full = _signal.fftconvolve(a, b[::-1], mode="full")  # index n - 1 is lag 0
    return full[n - 1 - L : n + L] / n


def long_run_covariance(E: np.ndarray, G: np.ndarray, L: int | None = None) -> tuple[np.ndarray, int]:
    """Variance of ``s = sum_{k,o} G[k, o, :] E[k, o]`` under residuals with ``E``'s autocovariance.

    Parameters
    ----------
    E : ndarray, shape (N, m)
        Residuals of one run (one column per output; 0 where missing).
    G : ndarray, shape (N, m, q)
        Score directions of one run (0 where missing).
    L : int, optional
        Bandwidth in samples (default: :func:`bartlett_bandwidth`).

    Returns
    -------
    V : ndarray, shape (q, q)
    L : int
    """
    n, m = E.shape
    q = G.shape[2]
    if L is None:
        L = bartlett_bandwidth(E)
    L = int(min(L, n - 1))
    w = 1.0 - np.abs(np.arange(-L, L + 1)) / (L + 1.0)
    V = np.zeros((q, q))
    for o in range(m):
        H = np.zeros((n, q))
        for o2 in range(m):
            kernel = w * _cross_cov(E[:, o], E[:, o2], L)  # gamma_{o o2}(l), l = -L..L
            if not np.any(kernel):
                continue
            for b in range(q):
                # H[k] = sum_l kernel(l) G[k - l, o2, b]
                full = _signal.fftconvolve(G[:, o2, b], kernel, mode="full")
                H[:, b] += full[L : L + n]
        V += G[:, o, :].T @ H
    V = 0.5 * (V + V.T)
    return V, L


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
        fst, vs = pn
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
        }


def _evaluate_columns(base: BaseLinearization, ext: PlantModel, p_ext: np.ndarray, plan: dict) -> dict:
    """Columns of every (candidate, variant) of ``plan`` on the model ``ext`` that carries them all.

    ``plan`` maps candidate name -> list of Variant.  The tangent columns of
    all candidates are computed together: the ``j``-th evaluation point of
    every candidate is set at once (they all leave the model at the base
    model) and one rollout gives all their tangents.  Returns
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
        p_pt = p_ext.copy()
        cols = []
        for name, vi, pi, values, tangents in entries:
            for k, v in values.items():
                p_pt[ext.parameter_index(k)] = v
            for t in tangents:
                cols.append((name, vi, pi, ext.parameter_index(t)))
        if not cols:
            continue
        D = np.zeros((nz, len(cols)))
        for c, (_, _, _, i) in enumerate(cols):
            D[nx + i, c] = 1.0
        sens = run_sensitivities(ext, p_pt, base.runs, D, x0=base.x0, controller=base.controller,
                                 simulation=base.simulation)
        for c, (name, vi, pi, _) in enumerate(cols):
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
                sens = run_sensitivities(ext, p2, base.runs, np.zeros((nz, 0)), x0=base.x0,
                                         controller=base.controller, simulation=base.simulation)
                neutral = ext.parameters[i].nominal
                blocks.append([((s.y - b.y) / (trial - neutral))[:, :, None] for s, b in zip(sens, base.sens)])
            if blocks:
                out[(name, vi)] = [np.concatenate([blk[r] for blk in blocks], axis=2) for r in range(len(base.runs))]
    return out


def _rows(base: BaseLinearization, cols_runs: list[np.ndarray]) -> np.ndarray:
    sw = np.sqrt(np.where(base.weights > 0, base.weights, 0.0))
    blocks = []
    for idx, dy in zip(base.index, cols_runs):
        blocks.append(dy[idx[:, 0], idx[:, 1], :] * sw[idx[:, 1]][:, None])
    return np.vstack(blocks)


def ar_fit(e: np.ndarray, max_order: int = 20) -> np.ndarray:
    """AR coefficients ``a`` (``e[k] ~ sum_i a_i e[k - i]``) by Yule-Walker, order by BIC up to ``max_order``."""
    from scipy.linalg import solve_toeplitz

    n = e.size
    x = e - 0.0
    v0 = float(x @ x) / n
    if v0 <= 0 or n < 4 * max_order:
        return np.zeros(0)
    g = _cross_cov(x, x, max_order)[max_order:]  # lags 0..max_order
    best = (math.log(v0), np.zeros(0))
    for p in range(1, max_order + 1):
        try:
            a = solve_toeplitz(g[:p], g[1 : p + 1])
        except np.linalg.LinAlgError:
            break
        s2 = float(g[0] - a @ g[1 : p + 1])
        if s2 <= 0:
            break
        bic = math.log(s2) + p * math.log(n) / n
        if bic < best[0]:
            best = (bic, a)
    return best[1]


def _whiten(x: np.ndarray, a: np.ndarray) -> np.ndarray:
    """``x[k] - sum_i a_i x[k - i]`` along axis 0 (first ``len(a)`` samples dropped)."""
    p = a.size
    if p == 0:
        return x
    out = x[p:].copy()
    for i in range(1, p + 1):
        out -= a[i - 1] * x[p - i : x.shape[0] - i]
    return out


def _lm_prewhitened(base: BaseLinearization, Jt: np.ndarray):
    """Test of the columns ``Jt`` by feasible GLS with an AR model of the residuals.

    For each run and output, an AR model (Yule-Walker, order by BIC, at most
    20) is fitted to the residual that *remains* after the candidate's
    linearised step, ``r - Jt c_ols`` (the Cochrane-Orcutt way: under the
    null it is the residual itself; under the alternative the candidate's
    own signature is not mistaken for correlated noise, which would whiten it
    away -- a constant offset, for instance).  Residual and columns are
    filtered with it and scaled by the filtered remaining residual's standard
    deviation, and the iid statistic ``s^T (G^T G)^-1 s`` of the filtered data
    is returned (a Wald statistic: chi-square with ``q`` degrees of freedom
    under the null).
    """
    ny = base.model.ny
    r = base.r_all
    coef_ols = np.linalg.lstsq(Jt, r, rcond=None)[0] if Jt.size else np.zeros(0)
    r_alt = r - Jt @ coef_ols
    rows_e, rows_g = [], []
    row = 0
    order = 0
    for run, idx, rr in zip(base.runs, base.index, base.r):
        n = run.n_samples
        m = rr.size
        alt = r_alt[row : row + m]
        for o in range(ny):
            sel = idx[:, 1] == o
            if not sel.any():
                continue
            e = np.zeros(n)
            ea = np.zeros(n)
            G = np.zeros((n, Jt.shape[1]))
            e[idx[sel, 0]] = rr[sel]
            ea[idx[sel, 0]] = alt[sel]
            G[idx[sel, 0]] = Jt[row : row + m][sel]
            a = ar_fit(ea)
            order = max(order, a.size)
            ew = _whiten(e, a)
            eaw = _whiten(ea, a)
            Gw = _whiten(G, a)
            s2 = float(eaw @ eaw) / max(eaw.size, 1)
            sd = math.sqrt(s2) if s2 > 0 else 1.0
            rows_e.append(ew / sd)
            rows_g.append(Gw / sd)
        row += m
    ew = np.concatenate(rows_e)
    Gw = np.vstack(rows_g)
    s = Gw.T @ ew
    H = Gw.T @ Gw
    coef = np.linalg.lstsq(H, s, rcond=None)[0]
    return float(s @ coef), coef, order


def _lm(base: BaseLinearization, Jt: np.ndarray, signs: Sequence[int], correction: str):
    """LM statistic and p-value; returns (stat, p, log10 p, explained, coefficients, bandwidth or AR order)."""
    r = base.r_all
    s = Jt.T @ r
    if correction == "prewhiten":
        stat_w, coef_w, order = _lm_prewhitened(base, Jt)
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
            # which base parameters it duplicates: the base columns most aligned with it
            col = Js[:, np.argmax(norms)]
            cos = np.abs(base.J.T @ col) if base.J.size else np.zeros(0)
            who = [base.labels[i] for i in np.argsort(-cos)[:3] if cos[i] > 0.05]
            return ScoreTest(name, status="duplicate",
                             note="duplicates free base parameter(s) " + ", ".join(who) if who else "duplicates the base model")
        keep = ~(dup | zero)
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
            variant=variant.label, bandwidth=L,
        )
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
