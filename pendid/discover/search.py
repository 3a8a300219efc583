"""Find the force a fitted model lacks, name it as a term when a sparse one explains it, else say where it is.

One call, :func:`discover`, from a rung of the diagnosis ladder:

1. the force each joint lacks along every run, smoothed, with its standard
   deviation (:func:`pendid.discover.forces.estimate_forces`);
2. per joint, the weighted sparse regression of that force on the candidate
   terms (:data:`pendid.effects.discovered_term.TERMS` and the inputs),
   with the forces a refit of the free parameters makes always in the fit,
   its threshold chosen leaving one recorded run out (the pieces of a
   ``split`` run together; :mod:`pendid.discover.sparse`);
   the first :data:`DiscoverOptions.settle` seconds of each run, where the
   filter still learns the initial state, are left out;
3. a joint *shows* a missing force when the force left after the free
   parameters' columns stands out of its band (RMS over RMS std at least
   ``min_snr``); its *proposals* are the terms the cross-validation kept
   (when they predict at least ``min_explained`` of it on left-out runs)
   and the ``singles`` single terms that fit it best;
4. each proposal becomes a ``discovered_term`` effect
   (:mod:`pendid.effects.discovered_term`), is refitted by the simulation
   error method with the base parameters (:func:`pendid.diagnose.refit.refit`)
   and kept by the library's rule (validation gain, criterion drop, not
   neutral, not stretched, its own contribution:
   :func:`pendid.diagnose.keep.decide`); the kept are chosen among as the
   library's are (:func:`pendid.diagnose.choice.choose`);
5. when none is kept but a joint shows a missing force, the verdict says
   where (:mod:`pendid.discover.locate`): the joint, the region of its
   position and velocity, the size against its force scale and the modelled
   forces.

The ladder's library search runs first (:func:`discover_after_ladder` is the
hook for :func:`pendid.diagnose.engine.search`'s end): a cause the library
names is never replaced by a discovered one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Sequence

import casadi as ca
import numpy as np

from pendid.discover.forces import RANDOM_WALK, RunForces, estimate_forces, joint_motion, parameter_forces
from pendid.discover.locate import Location, cell_indicators, locate
from pendid.discover.sparse import CrossValidation, cross_validate, stlsq
from pendid.effects.base import joint_kind
from pendid.effects.discovered_term import term_expression, term_info, term_names
from pendid.effects.scale import rig_scale
from pendid.errors import PendidError

if TYPE_CHECKING:  # pragma: no cover
    from pendid.diagnose.config import DiagnoseConfig
    from pendid.diagnose.engine import Candidate, Step
    from pendid.diagnose.refit import Context, Fit

__all__ = ["DiscoverOptions", "JointFinding", "Discovery", "discover", "discover_after_ladder", "effect_name"]


@dataclass(frozen=True)
class DiscoverOptions:
    """Settings of :func:`discover` (defaults measured on the virtual lab, see each).

    Attributes
    ----------
    random_walk : float
        Random walk of each force, joint force scales per sqrt(s)
        (:data:`pendid.discover.forces.RANDOM_WALK`).
    settle : float
        Seconds left out at each run's start (the filter's start-up: the
        smoothed force at t = 0 absorbs the initial state's error; 0.2 s
        covers it on the lab's Furuta and pendulum runs).
    min_explained : float
        Share of the force beyond the free parameters' that the
        cross-validated terms must predict on left-out runs for terms to be
        proposed, and that the location grid's map must predict for the
        joint to be said to lack a force (:mod:`pendid.discover.locate`).
        Measured on the virtual lab: exactly 0 on clean runs (8 pendulum
        draws, 5 Furuta draws: the cross-validation keeps no term); 9 % for
        a drag of ``Cd = 3e-4`` on the Furuta pendulum (then named, its
        refit kept), 36 % at ``1e-3``.  A proposal is still only kept by the
        library's rule, so the gate sets the cost (refits), not the false
        alarms.
    grid_explained : float, optional
        The location grid's own share (default ``min_explained``).
    correlation_time : float
        s over which the smoothed force's errors are taken as correlated
        (the cell's sample count is divided by it).
    singles : int
        Best single terms also proposed (their refits decide between terms
        the force cannot tell apart, ``v |v|`` and ``v^3`` over one speed range).
    bins : int
        Cells per axis of the location grid.
    """

    random_walk: float = RANDOM_WALK
    settle: float = 0.2
    min_explained: float = 0.05
    grid_explained: float | None = None
    correlation_time: float = 0.05
    singles: int = 2
    bins: int = 4


@dataclass
class JointFinding:
    """What the regression says about one joint.

    Attributes
    ----------
    joint : str
    snr : float
        RMS of the force beyond the free parameters' over the RMS of its std.
    rms : float
        That RMS, N m or N.
    scale : float
        The joint's force scale, N m or N.
    modelled_rms : float
        RMS of the modelled net force ``m_j a_j`` along the runs.
    cv : CrossValidation
    terms : dict
        Term -> coefficient the cross-validation kept.
    singles : list of (term, coefficient, share)
        Best single terms, the share of the force beyond the free
        parameters' each explains (in sample).
    proposals : list of str
        Effect names refitted.
    location : Location or None
    """

    joint: str
    snr: float
    rms: float
    scale: float
    modelled_rms: float
    cv: CrossValidation
    terms: dict
    singles: list
    proposals: list = field(default_factory=list)
    location: Location | None = None
    z: float = float("nan")
    state_map: tuple = ()  # (q, v, force beyond the free parameters') over the regression's samples

    @property
    def shows_force(self) -> bool:
        return bool(self.proposals) or self.location is not None

    def to_dict(self) -> dict:
        return {
            "joint": self.joint, "snr": self.snr, "rms": self.rms, "scale": self.scale,
            "modelled_rms": self.modelled_rms, "threshold": self.cv.threshold, "explained_cv": self.cv.explained,
            "folds": self.cv.folds, "terms": dict(self.terms),
            "singles": [{"term": t, "coefficient": c, "share": s} for t, c, s in self.singles], "z": self.z,
            "proposals": list(self.proposals), "location": self.location.to_dict() if self.location else None,
        }


@dataclass
class Discovery:
    """What :func:`discover` found.

    Attributes
    ----------
    forces : list of RunForces
        The smoothed forces, per run.
    findings : list of JointFinding
    candidates : list of Candidate
        The refitted proposals, with the library's decision on each.
    chosen : Candidate or None
        The kept proposal chosen (None: nothing sparse explains the force).
    start : Fit
        The fit the force was estimated from.
    """

    forces: list[RunForces]
    findings: list[JointFinding]
    candidates: list = field(default_factory=list)
    chosen: "Candidate | None" = None
    start: "Fit | None" = None

    @property
    def cause(self) -> str | None:
        return self.chosen.name if self.chosen is not None else None

    @property
    def located(self) -> list[Location]:
        return [f.location for f in self.findings if f.location is not None]

    def coefficient(self, term: str) -> dict:
        """Value and 95 % interval of the chosen effect's coefficient of ``term``."""
        if self.chosen is None:
            raise KeyError("nothing was discovered")
        joint = self.chosen.name.split(":")[1]
        return self.chosen.fit.parameter(f"c_{term}_{joint}")

    def finding(self, joint: str) -> JointFinding:
        return next(f for f in self.findings if f.joint == joint)

    def force_map(self, joint: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, v, force)`` of ``joint`` over the regression's samples: the force beyond the free parameters'."""
        return self.finding(joint).state_map

    def term_forces(self) -> tuple[list, str, str]:
        """Per run ``(name, t, force, std, refit's force)`` on the chosen effect's joint, its force unit and a label.

        The refit's force is what the refitted model adds to the start fit's
        on the joint: the discovered terms plus the force equivalent of the
        base parameters' changes (:func:`pendid.discover.forces.parameter_forces`),
        which is what the estimated force measures.
        """
        c, base = self.chosen, self.start
        joint, terms = c.name.split(":")[1], c.name.split(":")[2].split("+")
        model, values = c.fit.model, c.fit.values
        coef = np.array([c.fit.value(f"c_{t}_{joint}") for t in terms])
        free = [n for n in base.free if n in model.parameter_names]
        change = np.array([c.fit.value(n) - base.value(n) for n in free])
        out = []
        for rf in self.forces:
            j = rf.joints.index(joint)
            term = _term_matrix(model, joint, terms, rf.x, rf.u, values) @ coef
            term = term + parameter_forces(base.model, joint, free, rf.x, rf.u, base.values) @ change
            out.append((rf.run, rf.t, rf.force[:, j], rf.std[:, j], term))
        label = " + ".join(f"{k:+.3g} {term_info(model, t).formula}" for k, t in zip(coef, terms))
        return out, joint_kind(model, joint).force_unit, label + " and the refit's base changes"

    def verdict(self) -> str:
        """One paragraph: the discovered term, or where the model is wrong, or that nothing is missing."""
        if self.chosen is not None:
            c = self.chosen
            joint, terms = c.name.split(":")[1], c.name.split(":")[2].split("+")
            parts = []
            for t in terms:
                p = c.fit.parameter(f"c_{t}_{joint}")
                ci = p["ci95"] or [float("nan")] * 2
                parts.append(f"{p['value']:+.4g} {p['unit']} x {term_info(c.fit.model, t).formula} "
                             f"(95 % [{ci[0]:.4g}, {ci[1]:.4g}]; {term_info(c.fit.model, t).meaning})")
            return (f"Discovered, not taken from the library: a force on joint {joint} of "
                    + " + ".join(parts) + f"; {c.reason}.")
        if self.located:
            text = "Nothing sparse explains the missing force; " + "; ".join(loc.sentence() for loc in self.located)
            if self.candidates:
                best = min(self.candidates, key=lambda c: c.fit.validation_sse if c.fit is not None else np.inf)
                text += (f". Terms fit the estimated force, but no refit passes the library's rule (best, {best.name}: "
                         f"{best.reason})")
            return text + "."
        return "No joint shows a missing force beyond its estimate's uncertainty."

    def force_summary(self) -> list[dict]:
        """Per run and joint: RMS of the smoothed force and of its standard deviation, its largest size, N m or N."""
        out = []
        for rf in self.forces:
            for j, joint in enumerate(rf.joints):
                f, s = rf.force[:, j], rf.std[:, j]
                out.append({"run": rf.run, "role": rf.role, "joint": joint, "rms": float(np.sqrt(np.mean(f**2))),
                            "std_rms": float(np.sqrt(np.mean(s**2))), "max_abs": float(np.max(np.abs(f))),
                            "nis_mean": rf.nis_mean})
        return out

    def write_forces(self, directory) -> list:
        """``forces_<run>.csv`` per run: ``t`` and each joint's smoothed ``force_<joint>`` and ``std_<joint>``.

        Raises
        ------
        ResultExistsError
            When a file would replace an earlier one.
        """
        from pathlib import Path

        from pendid.errors import ResultExistsError

        directory = Path(directory)
        paths = [directory / f"forces_{rf.run}.csv" for rf in self.forces]
        for path in paths:
            if path.exists():
                raise ResultExistsError(f"{path}: exists; pendid does not replace an earlier result")
        for rf, path in zip(self.forces, paths):
            cols = [rf.t] + [a[:, j] for j in range(len(rf.joints)) for a in (rf.force, rf.std)]
            header = ",".join(["t"] + [f"{k}_{j}" for j in rf.joints for k in ("force", "std")])
            tmp = path.with_name(f".{path.name}.tmp")
            np.savetxt(tmp, np.column_stack(cols), delimiter=",", header=header, comments="", fmt="%.10g")
            tmp.replace(path)
        return paths

    def to_dict(self) -> dict:
        return {
            "cause": self.cause, "verdict": self.verdict(), "forces": self.force_summary(),
            "findings": [f.to_dict() for f in self.findings],
            "candidates": [{"name": c.name, "kept": c.kept, "chosen": c.chosen, "reason": c.reason,
                            "validation_gain": c.validation_gain, "delta_criterion": c.delta_criterion}
                           for c in self.candidates],
        }


def effect_name(joint: str, terms: Sequence[str]) -> str:
    """``discovered_term:<joint>:<term>+...``."""
    return f"discovered_term:{joint}:{'+'.join(terms)}"


def _term_matrix(model, joint: str, names: Sequence[str], x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    fun = ca.Function("terms", [model.x, model.u, model.p],
                      [ca.vertcat(*[term_expression(model, joint, n) for n in names])]).map(x.shape[0])
    return np.array(fun(x.T, u.T, np.repeat(p[:, None], x.shape[0], axis=1)), dtype=float).T


def _by_series(blocks: list, series: Sequence[str]) -> list:
    """The blocks of one recorded run joined (a ``split`` run's pieces): the folds of the cross-validation."""
    order = list(dict.fromkeys(series))
    return [tuple(np.concatenate([b[i] for b, s in zip(blocks, series) if s == name]) for i in range(4))
            for name in order]


def _joint_finding(model, p, free, joint: str, j: int, forces: Sequence[RunForces], opts: DiscoverOptions,
                   scale, names) -> JointFinding:
    """Regression of one joint's force (module docstring, steps 2 and 3)."""
    blocks, motion = [], []
    for rf in forces:
        keep = rf.t >= rf.t[0] + opts.settle
        x, u = rf.x[keep], rf.u[keep]
        theta = _term_matrix(model, joint, names, x, u, p)
        G = parameter_forces(model, joint, free, x, u, p)
        blocks.append((theta, rf.force[keep, j], 1.0 / np.maximum(rf.std[keep, j], 1e-300) ** 2, G))
        motion.append((joint_motion(model, joint, x, u, p), rf.std[keep, j]))
    theta, f, w, G = (np.concatenate([b[i] for b in blocks]) for i in range(4))
    folds = _by_series(blocks, [rf.series or rf.run for rf in forces])
    base = stlsq(theta[:, :0], f, w, 0.0, nuisance=G)
    resid = f - base.predict(theta[:, :0], G)
    std = np.concatenate([m[1] for m in motion])
    qva = np.concatenate([m[0] for m in motion])
    js = scale.joints[joint]
    modelled = (js.inertia if np.isfinite(js.inertia) else 1.0) * qva[:, 2]
    rms, rms_std = float(np.sqrt(np.mean(resid**2))), float(np.sqrt(np.mean(std**2)))
    cv = cross_validate(folds)
    ss0 = float(np.sum(w * resid**2))
    singles = []
    for k, name in enumerate(names):
        one = stlsq(theta[:, [k]], f, w, 0.0, nuisance=G)
        share = 1.0 - float(np.sum(w * (f - one.predict(theta[:, [k]], G)) ** 2)) / ss0 if ss0 > 0 else 0.0
        singles.append((name, float(one.coefficients[0]), share))
    singles.sort(key=lambda s: -s[2])
    finding = JointFinding(
        joint=joint, snr=rms / rms_std if rms_std > 0 else float("inf"), rms=rms,
        scale=float(js.force) if np.isfinite(js.force) else float("nan"),
        modelled_rms=float(np.sqrt(np.mean(modelled**2))), cv=cv,
        terms={n: float(c) for n, c, a in zip(names, cv.fit.coefficients, cv.fit.active) if a},
        singles=singles[: max(opts.singles, 0)],
    )
    jk = joint_kind(model, joint)
    dt = float(np.median(np.diff(forces[0].t))) if forces[0].t.size > 1 else 1.0
    location = locate(joint, qva[:, 0], qva[:, 1], resid, std, modelled, finding.scale,
                      (jk.position_unit, jk.velocity_unit, jk.force_unit), bins=opts.bins,
                      correlation=max(int(round(opts.correlation_time / dt)), 1))
    # does the piecewise-constant map over (q, v) predict the force on left-out runs?
    grid = []
    for (th, fb, wb, Gb), (m, _) in zip(blocks, motion):
        grid.append((cell_indicators(m[:, 0], m[:, 1], location.q_edges, location.v_edges), fb, wb, Gb))
    grid = _by_series(grid, [rf.series or rf.run for rf in forces])
    location.explained = cross_validate(grid, thresholds=(0.0,)).explained
    finding.z = location.z
    finding.state_map = (qva[:, 0], qva[:, 1], resid)
    if cv.explained >= opts.min_explained:
        proposals = [tuple(finding.terms)] if finding.terms else []
        proposals += [(t,) for t, _, share in finding.singles if share > 0]
        finding.proposals = list(dict.fromkeys(effect_name(joint, t) for t in proposals))
    grid_min = opts.min_explained if opts.grid_explained is None else opts.grid_explained
    if finding.proposals or location.explained >= grid_min:
        finding.location = location
    return finding


def _starts(model, finding: JointFinding, name: str) -> dict:
    """Start values of a proposal's coefficients: the regression's, inside the effect's bounds."""
    from pendid.effects import effect_info

    joint, _, terms = name.split(":", 1)[1].partition(":")
    coefs = {**{t: c for t, c, _ in finding.singles}, **finding.terms}
    bounds = {q.name: (q.lower, q.upper) for q in effect_info(name, model).parameters}
    return {f"c_{t}_{joint}": float(np.clip(coefs.get(t, 0.0), *bounds[f"c_{t}_{joint}"])) for t in terms.split("+")}


def _undetermined(cand) -> None:
    """Refuse a kept proposal with a coefficient the runs do not determine (no finite interval)."""
    if not cand.kept:
        return
    from pendid.effects import effect_info

    names = effect_info(cand.name, cand.fit.model).parameter_names
    bad = [n for n in names if n in cand.fit.free
           and not np.isfinite(cand.fit.std_determined(cand.fit.model.parameter_index(n)))]
    if bad:
        cand.kept = False
        cand.reason = f"{', '.join(bad)} not determined by the runs (no finite interval)"


def discover(ctx: "Context", current: "Fit", opts: "DiagnoseConfig", options: DiscoverOptions | None = None, *,
             log: Callable[[str], None] | None = None) -> Discovery:
    """Estimate, regress, refit and keep or locate, from the fit ``current`` (module docstring).

    Parameters
    ----------
    ctx : Context
        The diagnosis's runs, weights and options.
    current : Fit
        The rung to extend (the base fit, or the ladder's last).
    opts : DiagnoseConfig
        The keep rule's settings (``min_validation_gain``, ``criterion``, ...).
    options : DiscoverOptions, optional
    log : callable, optional

    Returns
    -------
    Discovery
    """
    from pendid.diagnose.choice import choose
    from pendid.diagnose.engine import Candidate
    from pendid.diagnose.keep import decide
    from pendid.diagnose.refit import refit
    from pendid.diagnose.score import ScoreTest

    say = log or (lambda msg: None)
    options = options or DiscoverOptions()
    model, p = current.model, current.values
    forces = estimate_forces(model, p, ctx.runs, current.x0, random_walk=options.random_walk,
                             substeps=ctx.simulation.substeps, method=ctx.simulation.integrator)
    scale = rig_scale(model, ctx.train, p)
    names = term_names(model)
    findings = [_joint_finding(model, p, current.free, joint, j, forces, options, scale, names)
                for j, joint in enumerate(forces[0].joints)]
    out = Discovery(forces=forces, findings=findings, start=current)
    for fd in findings:
        say(f"discover: joint {fd.joint}: force beyond the free parameters {fd.rms:.3g} (snr {fd.snr:.2f}); "
            f"terms {fd.terms or 'none'} (cv explains {100 * fd.cv.explained:.0f} %); largest cell z = {fd.z:.1f}"
            + (f", the (q, v) grid predicts {100 * fd.location.explained:.0f} %" if fd.location else ""))
        for name in fd.proposals:
            cand = Candidate(step=0, name=name, score=ScoreTest(name, status="discovered",
                                                                note="proposed by the force regression"))
            try:
                cand.fit = refit(ctx, current, name, _starts(current.model, fd, name))
            except (PendidError, RuntimeError, np.linalg.LinAlgError, ValueError) as exc:
                cand.refit_error = str(exc).splitlines()[0][:200]
                cand.reason = f"refit failed: {cand.refit_error}"
                out.candidates.append(cand)
                continue
            decide(ctx, cand, current, opts)
            _undetermined(cand)
            say(f"discover: refit {name}: {cand.reason}")
            out.candidates.append(cand)
    kept = [c for c in out.candidates if c.kept]
    if kept:
        choose(ctx, kept, opts)
        out.chosen = next(c for c in kept if c.chosen)
        for fd in findings:
            fd.location = None  # named: no need to locate
    return out


def discover_after_ladder(ctx: "Context", steps: Sequence["Step"], opts: "DiagnoseConfig",
                          options: DiscoverOptions | None = None, *,
                          log: Callable[[str], None] | None = None) -> Discovery | None:
    """The hook for the end of the library search: discover from the ladder's last rung when the library stopped.

    Runs :func:`discover` when the last step kept no library candidate (its
    ``stop_reason`` is not white residuals or the effect budget); returns
    None otherwise, and when the runs cannot be filtered (an irregular run,
    an input with gaps: the reason goes to ``log``).
    """
    last = steps[-1]
    if last.chosen is not None or last.stop_reason.startswith(("the training residuals are white", "max_effects")):
        return None
    try:
        return discover(ctx, last.start, opts, options, log=log)
    except PendidError as exc:  # runs the force estimate cannot take (irregular, unmeasured inputs): said, not fatal
        if log is not None:
            log(f"discover: not run: {str(exc).splitlines()[0]}")
        return None
