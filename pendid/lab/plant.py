"""The virtual lab's true plant: model + true parameters + effects + fine integration + sensors.

One :class:`TruePlant` serves ``pendid record`` (:mod:`pendid.lab.recorder`)
and the swing-up harness (:mod:`pendid.nmpc.harness`); :func:`build_true_plant`
makes it from a config's truth (preset, parameter values, effects with their
values, integration, sensors).

Integration and the input delay
-------------------------------
The plant is integrated between sampling instants much finer than the
sampling period (:mod:`pendid.discretization`: ``substeps`` RK4 steps, or an
implicit integrator for a stiff model).  The input commanded at ``t_k`` is
held over ``[t_k, t_{k+1})``; a continuous input delay ``d`` (the
``input_delay`` effect) is applied in one of the two forms of the one delay
definition (:mod:`pendid.delay`), which coincide when ``d`` is a whole
number of samples:

* ``delay="exact"`` (``pendid record``): each recorded interval, on the
  recorded instants (jitter honoured), is split where the delayed held
  input switches (:func:`pendid.delay.delayed_pieces`) and integrated with
  the reference solution (CVODES at tight tolerances for a stiff model);
  before the first input arrives, the first is held (a recording is a
  window of a longer experiment, as :mod:`pendid.delay` takes it);
* ``delay="sample_mean"`` (the swing-up harness): the model's own delayed
  step (:func:`pendid.simulate.plant_step`, the interval mean of the
  delayed held input from a buffer of past inputs) over the nominal period
  ``dt``, with the fitting integrator's tolerances and the rig at rest
  (zero input) before the run.

Why both stay: neither can go without changing a result.  Recording the
shipped datasets with the interval-mean form changes
``datasets/cart_pendulum/velocity_steps.csv`` (the encoder reading at
t = 7.33 s, by one count: the two steps round the state differently and
the quantiser tips over), and with a fractional
delay or jitter the interval mean is not what a rig with a continuous delay
does (its input switches inside the interval).  Running the swing-up on the
exact form changes its trajectories (the recorded interval lengths and,
for the double pendulum's CVODES, the reference tolerances: 3e-14 and
2e-6 apart in the state after 300 open-loop steps, which the closed loops
amplify: the SRV02 NMPC's final angle error 0.0071 -> 0.0047 rad, the
double pendulum's peak input 9.0519 -> 9.0524 V), and with a delay it
would hold the first command before it arrives, where a swing-up starts
from rest.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from pendid.delay import delay_window, delayed_pieces
from pendid.discretization import Discretization, step_function
from pendid.errors import IdentificationError
from pendid.lab.sampler import Sensors, quantise
from pendid.models.base import PlantModel

__all__ = ["TruePlant", "build_true_plant", "DELAY_FORMS"]

DELAY_FORMS = ("exact", "sample_mean")


@dataclass
class TruePlant:
    """The plant a recording or a closed loop drives.

    Attributes
    ----------
    model : PlantModel
        Base model with the plant's effects.
    p : ndarray
        True parameter values.
    dt : float
        Nominal sampling period, s.
    step : casadi.Function or None
        ``G(x, ubuf, hbuf, h, p) -> x_next`` over one sampling period with the
        delay as the interval mean (:func:`pendid.simulate.plant_step`); used
        when ``span_step`` is None.
    steps : list of float or None
        Quantisation step of each output (None: not quantised).
    noise_std : ndarray, shape (ny,)
        Standard deviation of additive output noise (before quantisation).
    window : int
        Inputs kept for the buffered delay (1: no delay).
    delay : float
        Input delay of the ``input_delay`` effect, s.
    span_step : casadi.Function or None
        ``G(x, u, p, h) -> x(h)`` over a span ``h`` with constant input; when
        given, the delay is applied exactly within the hold on the recorded
        instants (module docstring, ``delay="exact"``).
    method : str or None
        The integration method, resolved (``rk4``, ``collocation``, ``cvodes``).
    """

    model: PlantModel
    p: np.ndarray
    dt: float
    step: ca.Function | None
    steps: list
    noise_std: np.ndarray
    window: int = 1
    delay: float = 0.0
    span_step: ca.Function | None = None
    method: str | None = None
    _times: list = field(default_factory=list, init=False, repr=False)
    _held: list = field(default_factory=list, init=False, repr=False)

    def __post_init__(self) -> None:
        self.p = np.asarray(self.p, dtype=float)
        self._p_dm = ca.DM(self.p)
        self.reset()

    @property
    def exact_delay(self) -> bool:
        """True when the delay is applied exactly within the hold (``span_step`` given)."""
        return self.span_step is not None

    @property
    def delay_samples(self) -> float:
        """The input delay in sampling periods (may be fractional)."""
        return self.delay / self.dt

    @property
    def sensors(self) -> Sensors:
        return Sensors(steps=tuple(self.steps), noise_std=np.asarray(self.noise_std, dtype=float))

    def reset(self) -> None:
        """Forget the inputs of an earlier run."""
        self._inputs = np.zeros(self.model.nu * max(self.window - 1, 0))
        self._times = []
        self._held = []

    def output(self, x: np.ndarray) -> np.ndarray:
        """True outputs at state ``x``, shape (ny,)."""
        return np.array(self.model.h(x, self._p_dm), dtype=float).reshape(-1)

    def measure(self, x: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """Sensor readings at state ``x`` with standard-normal draws ``noise`` (ny,)."""
        return quantise(self.output(x), np.asarray(self.noise_std, dtype=float), self.steps, noise)

    def advance(self, x: np.ndarray, u: np.ndarray, t_now: float | None = None, t_next: float | None = None) -> np.ndarray:
        """State at the next sample; ``u`` is the input commanded at this one (delayed by the plant).

        ``t_now``, ``t_next`` (s) are the sampling instants; needed with the
        exact delay (else the interval is the nominal ``dt``).
        """
        u = np.asarray(u, dtype=float).reshape(-1)
        if self.exact_delay:
            if t_now is None or t_next is None:
                raise ValueError("TruePlant.advance: the exact delay needs the sampling instants")
            self._times.append(t_now)
            self._held.append(u)
            if self.delay == 0.0:
                pieces = [(t_next - t_now, u)]
            else:
                t = np.array(self._times + [t_next])
                pieces = delayed_pieces(t, self._held, len(self._times) - 1, self.delay)
            for span, u_piece in pieces:
                x = np.array(self.span_step(x, u_piece, self._p_dm, span)).reshape(-1)
            return x
        ubuf = np.concatenate([u, self._inputs])
        hbuf = np.full(self.window - 1, self.dt)
        x_next = np.array(self.step(x, ubuf, hbuf, self.dt, self.p), dtype=float).ravel()
        self._inputs = ubuf[: self._inputs.size]
        return x_next

    def open_loop(self, x0: np.ndarray, t: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """True states and outputs of a whole open-loop run (exact delay), one ``mapaccum``.

        Parameters
        ----------
        x0 : ndarray, shape (nx,)
        t : ndarray, shape (N,)
            Sampling instants, s.
        U : ndarray, shape (N, nu)
            Input held from each instant to the next.

        Raises
        ------
        IdentificationError
            When the plant diverges (non-finite state).
        """
        n = t.size
        spans: list[float] = []
        inputs: list[np.ndarray] = []
        ends = np.empty(n - 1, dtype=int)
        for k in range(n - 1):
            pieces = [(t[k + 1] - t[k], U[k])] if self.delay == 0.0 else delayed_pieces(t, U, k, self.delay)
            for span, u in pieces:
                spans.append(span)
                inputs.append(u)
            ends[k] = len(spans) - 1
        m = len(spans)
        acc = self.span_step.mapaccum("record_acc", m)
        p_cols = np.repeat(self.p[:, None], m, axis=1)
        Xp = np.array(acc(x0, np.array(inputs).T, p_cols, np.array(spans)[None, :]))
        X = np.vstack([x0[None, :], Xp.T[ends]])
        bad = ~np.all(np.isfinite(X), axis=1)
        if np.any(bad):
            raise_diverged(t, int(np.flatnonzero(bad)[0]))
        Y = np.array(self.model.h.map(n)(X.T, np.repeat(self.p[:, None], n, axis=1))).T
        return X, Y


def raise_diverged(t: np.ndarray, k: int) -> None:
    """The one-line error of a recording whose true plant diverged at sample ``k``."""
    raise IdentificationError(
        f"record: the true plant diverged at t = {t[k]:.6g} s; shorten the run or reduce the input"
    )


def build_true_plant(
    base: PlantModel,
    *,
    preset: str | None,
    effects: Sequence = (),
    parameters: Mapping[str, float] | None = None,
    result_file: str | None = None,
    integration=None,
    sensors: Mapping | None = None,
    dt: float,
    delay: str,
) -> TruePlant:
    """The true plant of a config's truth.

    Parameters
    ----------
    base : PlantModel
        The rig without effects.
    preset, effects, parameters
        True values (:func:`pendid.parameters.parameter_values`); ``effects``
        are also applied to the model.
    result_file : str, optional
        A ``result.json`` (the config's ``parameters_from``, ``--params``)
        whose values of the parameters the true plant has are put in.
    integration : IntegrationConfig, optional
        ``method`` and ``substeps`` (:mod:`pendid.discretization`).
    sensors : mapping, optional
        Output name -> :class:`pendid.lab.schema.SensorConfig`.
    dt : float
        Sampling period, s.
    delay : {"exact", "sample_mean"}
        Form of the input delay (module docstring; each caller names its
        own).  ``exact`` integrates with the reference solution (CVODES by
        default for a stiff model).
    """
    from pendid.effects import apply_effects
    from pendid.parameters import parameter_values

    if delay not in DELAY_FORMS:
        raise ValueError(f"build_true_plant: delay must be one of {DELAY_FORMS}, found {delay!r}")
    model = apply_effects(base, list(effects), lab=True)
    result = None
    if result_file is not None:
        from pendid.parameters import result_values

        result = result_values(result_file, model, key="parameters_from", unknown="ignore")
    p = parameter_values(model, preset=preset, effects=effects, parameters=parameters, result=result)
    method = integration.method if integration is not None else None
    substeps = integration.substeps if integration is not None else 20
    sens = Sensors.of(model.output_names, sensors or {})
    tau = 0.0
    if model.input_delay is not None:
        tau = float(p[model.parameter_index(model.input_delay)])
    common = dict(model=model, p=p, dt=dt, steps=list(sens.steps), noise_std=sens.noise_std, delay=tau)
    if delay == "exact":
        disc = Discretization(Discretization(method, substeps).resolved(model, reference=True).method, substeps)
        return TruePlant(step=None, span_step=step_function(model, disc, reference=True), method=disc.method, **common)
    from pendid.simulate import plant_step

    window = delay_window(tau, dt) if model.input_delay is not None else 1
    disc = Discretization(method, substeps)
    return TruePlant(step=plant_step(model, disc, window), window=window, method=disc.resolved(model).method, **common)
