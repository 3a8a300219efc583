"""The virtual lab's one numeric closed loop: measure, estimate, decide, hold, integrate.

:func:`closed_loop` runs a :class:`pendid.controllers.Policy` against a
:class:`pendid.lab.plant.TruePlant` sample by sample.  At each sampling
instant ``t_k``: the sensors read the true outputs (noise, quantisation,
:mod:`pendid.lab.sampler`), the observer turns the readings into the state
estimate, the policy chooses the input, which is held over
``[t_k, t_{k+1})`` (zero-order hold, delayed by the plant's input delay)
while the plant is integrated to the next instant.  ``pendid record``'s
closed-loop runs (:mod:`pendid.lab.recorder`) and the swing-up harness
(:mod:`pendid.nmpc.harness`) both call it; the loop is in Python because a
controller (an NMPC) may need each measurement before its next input.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TrueStateObserver", "LoopRun", "closed_loop"]


class TrueStateObserver:
    """The plant's own state: a perfect observer."""

    name = "true_state"

    def reset(self, y: np.ndarray, x_true: np.ndarray) -> np.ndarray:
        return np.asarray(x_true, dtype=float).copy()

    def update(self, y: np.ndarray, u_prev: np.ndarray, x_true: np.ndarray) -> np.ndarray:
        return np.asarray(x_true, dtype=float).copy()

    def predict(self, u: np.ndarray) -> None:
        pass


@dataclass(frozen=True)
class LoopRun:
    """One closed-loop run; rows after a divergence are NaN.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sampling instants, s.
    x : ndarray, shape (N, nx)
        True plant states.
    y_true : ndarray, shape (N, ny)
        True outputs.
    y : ndarray, shape (N, ny)
        Measured (noisy, quantised) outputs.
    x_hat : ndarray, shape (N, nx)
        The state estimate the policy acted on.
    u : ndarray, shape (N, nu)
        Input commanded at each instant, held to the next one.
    mode : ndarray of object, shape (N,)
        The policy's ``mode`` after each decision (None for a policy without modes).
    diverged_at : int or None
        First sample whose true state is not finite (the run stops before it).
    """

    t: np.ndarray
    x: np.ndarray
    y_true: np.ndarray
    y: np.ndarray
    x_hat: np.ndarray
    u: np.ndarray
    mode: np.ndarray
    diverged_at: int | None = None

    @property
    def diverged(self) -> bool:
        return self.diverged_at is not None


def closed_loop(plant, policy, x0, t: np.ndarray, noise: np.ndarray, *, observer=None) -> LoopRun:
    """Run ``policy`` against ``plant`` from ``x0`` over the sampling instants ``t``.

    Parameters
    ----------
    plant : pendid.lab.plant.TruePlant
    policy : pendid.controllers.Policy
        ``reset()`` is called first; ``step(k, t_k, y_k, x_hat_k)`` at every sample.
    x0 : array, shape (nx,)
        True initial state.
    t : ndarray, shape (N,)
        Sampling instants, s (jittered instants are honoured by a plant with
        the exact delay; otherwise the plant advances by its ``dt``).
    noise : ndarray, shape (N, ny)
        Standard-normal draws of the measurement noise, one row per sample.
    observer : optional
        ``reset(y, x)``, ``update(y, u_prev, x)``, ``predict(u)``
        (:mod:`pendid.nmpc.plant`); default :class:`TrueStateObserver`.
    """
    model = plant.model
    observer = observer if observer is not None else TrueStateObserver()
    n = t.size
    X = np.full((n, model.nx), np.nan)
    Y = np.full((n, model.ny), np.nan)
    Ym = np.full((n, model.ny), np.nan)
    Xh = np.full((n, model.nx), np.nan)
    U = np.full((n, model.nu), np.nan)
    policy.reset()
    plant.reset()
    mode = np.array([getattr(policy, "mode", None)] * n, dtype=object)
    x = np.asarray(x0, dtype=float).copy()
    u_prev = np.zeros(model.nu)
    diverged_at = None
    for k in range(n):
        X[k] = x
        Y[k] = plant.output(x)
        Ym[k] = plant.sensors.measure(Y[k], noise[k])
        xh = observer.reset(Ym[k], x) if k == 0 else observer.update(Ym[k], u_prev, x)
        Xh[k] = xh
        u = np.asarray(policy.step(k, t[k], Ym[k], xh), dtype=float).reshape(model.nu)
        U[k] = u
        mode[k] = getattr(policy, "mode", None)
        observer.predict(u)
        u_prev = u
        if k == n - 1:
            break
        x = plant.advance(x, u, t[k], t[k + 1])
        if not np.all(np.isfinite(x)):
            diverged_at = k + 1
            break
    return LoopRun(t=t, x=X, y_true=Y, y=Ym, x_hat=Xh, u=U, mode=mode, diverged_at=diverged_at)
