"""Refuse a recorded closed loop that the config's controller cannot have produced.

In closed loop the diagnosis simulates the config's controller on the
model's outputs; the recorded input is not used.  If the recorded outputs,
references and feedforward disagree with the recorded input under that
controller (an angle column reversed but not the controller's gains, a
wrong scale, another controller), every effect refitted against them is
fitted to an inconsistent loop: on real QUBE runs with the pendulum column
flipped but not its controller the diagnosis named an input saturation.

The check recomputes the controller's output from the recorded
measurements, sample by sample, with the controller's own numeric step
(:meth:`pendid.controllers.Controller.policy`), and compares it with the
recorded input::

    mismatch = rms(u_recorded - u_controller) / rms(u_recorded)

over the samples after the first :data:`SETTLE` of the run (the
controller's filter starts from the model's estimate of its state at the
first sample and needs a few time constants to forget it).  A run whose
mismatch exceeds :data:`MISMATCH` is refused with one line.  On the
recorded QUBE runs the recorded ``plant_input`` is reproduced to a mismatch
of 2e-8 (the controller in ``configs/identify_qube_servo2.yaml``; the CSV's
printed digits), and flipping the pendulum column (with its reference) but
not the controller's gains makes it 3.2-3.4 (measured on two runs, 1-4 s;
``tests/diagnose/test_honesty.py``).  Controllers that read the state
(state feedback) cannot be recomputed from measured outputs and are not
checked, nor are runs without a recorded input.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from pendid.data import Run
from pendid.errors import DataError
from pendid.models.base import PlantModel

__all__ = ["MISMATCH", "SETTLE", "loop_mismatch", "check_recorded_loop"]

#: relative RMS difference between recorded and recomputed input above which a run is refused
MISMATCH = 0.25
#: fraction of each run's samples skipped before comparing (the controller filter's start)
SETTLE = 0.1


def loop_mismatch(model: PlantModel, controller, run: Run, p: np.ndarray) -> tuple[float, float, float] | None:
    """``(mismatch, largest difference, its time)`` of one run, or None when it cannot be checked."""
    if run.u is None or not np.all(np.isfinite(run.u)) or run.n_samples < 20:
        return None
    reference = run.reference_for(controller.reference_names(model)) if run.reference is not None else None
    policy = controller.policy(model, run.dt, reference=reference, feedforward=run.feedforward)
    if policy.function.sparsity_jac(2, 1).nnz() > 0:
        return None  # the controller reads the state, which the run does not record
    n = run.n_samples
    r0 = reference[0] if reference is not None else None
    c0 = np.asarray(controller.initial_state(model, p, run.x0, r0), dtype=float)
    # the controller's step over the whole run in one CasADi call (its state carried from sample to sample)
    steps = policy.function.mapaccum("loop_check", n)
    R = np.zeros((n, controller.n_reference(model))) if reference is None else reference
    F = np.zeros((n, model.nu)) if run.feedforward is None else run.feedforward
    _, U = steps(c0, np.nan_to_num(run.y, nan=0.0).T, np.tile(run.x0, (n, 1)).T, np.asarray(R).T, np.asarray(F).T)
    u = np.array(U).T
    k0 = max(1, int(SETTLE * run.n_samples))
    diff = run.u[k0:] - u[k0:]
    scale = float(np.sqrt(np.mean(run.u[k0:] ** 2)))
    if not scale > 0:
        return None
    k = int(np.argmax(np.max(np.abs(diff), axis=1)))
    return float(np.sqrt(np.mean(diff ** 2)) / scale), float(np.max(np.abs(diff))), float(run.t[k0 + k])


def check_recorded_loop(model: PlantModel, controller, runs: Sequence[Run], p: np.ndarray) -> None:
    """Raise :class:`~pendid.errors.DataError` for the first run whose recorded input the controller cannot produce."""
    for run in runs:
        found = loop_mismatch(model, controller, run, p)
        if found is None or found[0] <= MISMATCH:
            continue
        mismatch, largest, t = found
        inputs = ", ".join(model.input_names)
        raise DataError(
            f"{run.file} (run {run.name}): the recorded {inputs} cannot come from the config's controller: recomputed "
            f"from the recorded outputs and references it differs by {100 * mismatch:.0f} % RMS of the recorded input "
            f"(up to {largest:.3g} at t = {t:.3g} s); a column's sign or scale, or the controller's gains, disagree "
            f"with the data (expected at most {100 * MISMATCH:.0f} %)"
        )
