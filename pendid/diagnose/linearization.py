"""The base model linearised at the base fit: weighted residual rows and base Jacobian of the training runs.

The score tests of :mod:`pendid.diagnose.score` project a candidate's
columns onto the complement of the base columns built here (free
parameters, then the estimated initial states of each run).  The simulated
outputs and their derivatives come from identify's sensitivity engine
(:func:`pendid.identify.seeds.run_sensitivities`); :func:`weighted_rows`
turns one run's into residual rows.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Sequence

import numpy as np

from pendid.config import SimulationConfig
from pendid.data import Run
from pendid.discretization import Discretization
from pendid.identify.seeds import RunSensitivity, run_sensitivities
from pendid.models.base import PlantModel

if TYPE_CHECKING:  # pragma: no cover
    from pendid.controllers import Controller

__all__ = ["BaseLinearization", "base_linearization", "sensitivities", "weighted_rows"]


def sensitivities(model: PlantModel, p, runs: Sequence[Run], directions: np.ndarray, *, weights: np.ndarray,
                  x0: dict | None = None, controller=None, simulation: SimulationConfig | None = None,
                  jit: bool | str = False) -> list[RunSensitivity]:
    """:func:`pendid.identify.seeds.run_sensitivities` with a config's simulation section."""
    sim = simulation or SimulationConfig()
    return run_sensitivities(model, p, runs, directions, weights=weights, x0=x0, controller=controller,
                             disc=Discretization(sim.integrator, sim.substeps), jit=jit)


def weighted_rows(model: PlantModel, sens: RunSensitivity, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted residual rows, their Jacobian rows, and the (sample, output) index of each row.

    Returns
    -------
    r : ndarray, shape (m,)
        ``sqrt(w_o) (y - yhat)`` over measured, finite samples with positive weight.
    J : ndarray, shape (m, nd)
        ``sqrt(w_o) d yhat / d z`` along the seed directions (the Jacobian of
        the *simulated* output, so that a positive step along a direction
        moves ``yhat`` towards ``y`` when ``r . J > 0``).
    index : ndarray of int, shape (m, 2)
        Sample and output of each row, sample-major (as the rows of :class:`pendid.identify.Problem`).
    """
    run = sens.run
    w = np.asarray(weights, dtype=float)
    mask = run.output_mask(model) & (w > 0)
    valid = np.isfinite(run.y) & mask[None, :]
    sw = np.sqrt(np.where(w > 0, w, 0.0))
    idx = np.argwhere(valid)  # sample-major order
    r = ((run.y - sens.y) * sw[None, :])[valid]
    J = (sens.dy * sw[None, :, None])[valid]
    return r, J, idx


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
    jit: bool | str = False
    estimated_states: tuple = ()

    def sensitivities(self, model: PlantModel, p, directions: np.ndarray) -> list[RunSensitivity]:
        """The training runs on ``model`` (the base model or one extended from it) at ``p``, along ``directions``."""
        return sensitivities(model, p, self.runs, directions, weights=self.weights, x0=self.x0,
                             controller=self.controller, simulation=self.simulation, jit=self.jit)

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
    jit: bool | str = False,
) -> BaseLinearization:
    """Residual rows and base Jacobian of the training ``runs`` at parameters ``p``.

    ``free`` are the base model's free parameters, ``estimated_states`` the
    states whose initial value was estimated per run (each run gets its own
    columns for them).  Free parameters in ``at_bound`` stopped at a bound:
    the base fit could not move them further, so they are not projected out
    of a candidate's columns (the constrained score test: an active bound is
    a fixed parameter), but a candidate duplicating one is still a duplicate.
    ``jit`` as for the fit (``"auto"``: by work); seeds with the base fit's
    structure reuse its compiled functions.
    """
    sim = simulation or SimulationConfig()
    nx = model.nx
    nz = nx + model.np_
    pidx = [model.parameter_index(n) for n in free]
    sidx = [model.state_index(n) for n in estimated_states]
    nb = len(pidx) + len(sidx)
    D = np.zeros((nz, nb))
    for j, i in enumerate(pidx):
        D[nx + i, j] = 1.0
    for j, i in enumerate(sidx):
        D[i, len(pidx) + j] = 1.0
    sens = sensitivities(model, p, runs, D, weights=weights, x0=x0, controller=controller, simulation=sim, jit=jit)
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
        jit=jit, estimated_states=tuple(estimated_states),
    )
