"""What the simulation gets wrong: residuals against the signals that reveal each effect.

For every run and measured output of a fit:

* whiteness: residual autocorrelation and residual-input cross-correlation
  against their 99 % bands (seed 002 §2.1.4, :mod:`pendid.metrics`);
* spectrum: Welch power spectral density of the residual against the
  measurement-noise floor ``2 sigma^2 dt`` (``sigma^2`` from
  :func:`pendid.metrics.noise_variance` of the measured output), and the
  share of the residual power above ten times that floor;
* signatures: the correlation of the residual with the signals each effect
  leaves its mark on -- each joint's velocity and its sign (friction,
  stiction), each joint's position (a spring), each input, the input near its
  limits (``u (|u| / max|u|)^4``: saturation), the sign of the input (a dead
  zone), the input's change ``u[k] - u[k-1]`` and the input at the lag of the
  cross-correlation peak (a delay), and the simulated output itself (a gain
  or a sign).  Both signals are autocorrelated, so the 99 % band of a
  correlation is ``2.58 sqrt(sum_l rho_e(l) rho_s(l) / N)`` (Bartlett's
  formula for the variance of the sample cross-correlation of two
  independent autocorrelated series, summed over ``|l| <= N / 4``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import signal as _signal

from pendid.effects.base import VELOCITY_SMOOTHING
from pendid.identify import simulate_runs
from pendid.metrics import Z99, noise_variance, residual_autocorrelation, residual_input_crosscorrelation

__all__ = ["Signature", "OutputResidual", "ResidualAnalysis", "residual_analysis", "signature_signals"]


@dataclass
class Signature:
    """Correlation of a residual with one signature signal."""

    signal: str
    correlation: float
    band: float

    @property
    def significant(self) -> bool:
        return bool(np.isfinite(self.correlation) and abs(self.correlation) > self.band)

    def to_dict(self) -> dict:
        return {"signal": self.signal, "correlation": self.correlation, "band": self.band,
                "significant": self.significant}


@dataclass
class OutputResidual:
    """Residual tests of one run and output."""

    run: str
    role: str
    output: str
    unit: str
    rms: float
    mean: float
    noise_std: float
    auto_outside: float
    cross_outside: float
    cross_peak_lag: int
    white: bool
    excess_power: float
    peak_frequency: float
    signatures: list[Signature] = field(default_factory=list)
    frequency: np.ndarray | None = None
    psd: np.ndarray | None = None
    noise_psd: float = float("nan")

    def to_dict(self) -> dict:
        return {
            "run": self.run, "role": self.role, "output": self.output, "unit": self.unit,
            "rms": self.rms, "mean": self.mean, "noise_std": self.noise_std,
            "auto_outside": self.auto_outside, "cross_outside": self.cross_outside,
            "cross_peak_lag": self.cross_peak_lag, "white": self.white,
            "excess_power": self.excess_power, "peak_frequency_hz": self.peak_frequency,
            "signatures": [s.to_dict() for s in self.signatures],
        }


@dataclass
class ResidualAnalysis:
    """Residual tests of every run and output of one fit."""

    outputs: list[OutputResidual]
    signals: dict  # run -> {signal name: array (N,)}
    states: dict  # run -> simulated states (N, nx)

    @property
    def white(self) -> bool:
        """Every training residual passes the autocorrelation and cross-correlation tests."""
        train = [o for o in self.outputs if o.role == "train"]
        return bool(train) and all(o.white for o in train)

    def get(self, run: str, output: str) -> OutputResidual | None:
        return next((o for o in self.outputs if o.run == run and o.output == output), None)

    def to_dict(self) -> dict:
        return {"white": self.white, "outputs": [o.to_dict() for o in self.outputs]}


def _autocorr(x: np.ndarray, max_lag: int) -> np.ndarray:
    x = x - x.mean()
    n = x.size
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    f = np.fft.rfft(x, nfft)
    r = np.fft.irfft(f * np.conj(f), nfft)[: max_lag + 1]
    return r / r[0] if r[0] > 0 else np.zeros(max_lag + 1)


def correlation_band(e: np.ndarray, s: np.ndarray, z: float = Z99) -> float:
    """99 % band of the sample correlation of two independent autocorrelated series (Bartlett)."""
    n = e.size
    L = max(1, n // 4)
    re, rs = _autocorr(e, L), _autocorr(s, L)
    factor = 1.0 + 2.0 * float(np.sum(re[1:] * rs[1:]))
    return float(z * np.sqrt(max(factor, 1.0) / n))


def _corr(e: np.ndarray, s: np.ndarray) -> float:
    e = e - e.mean()
    s = s - s.mean()
    den = np.sqrt(float(e @ e) * float(s @ s))
    return float(e @ s / den) if den > 0 else float("nan")


def signature_signals(model, run, x: np.ndarray, u: np.ndarray, y_sim: np.ndarray, lag: int = 0) -> dict:
    """Signature signals of one run (name -> array (N,)), from the simulated states and the input."""
    out: dict[str, np.ndarray] = {}
    names = model.state_names
    for joint in model.joints:
        if joint.velocity in names:
            v = x[:, names.index(joint.velocity)]
            out[f"velocity of {joint.name}"] = v
            out[f"sign of velocity of {joint.name}"] = np.tanh(v / VELOCITY_SMOOTHING)
        if joint.position in names:
            out[f"position of {joint.name}"] = x[:, names.index(joint.position)]
    for j, name in enumerate(model.input_names):
        uj = u[:, j]
        top = float(np.max(np.abs(uj))) if uj.size else 0.0
        if top <= 0:
            continue
        out[f"input {name}"] = uj
        out[f"input {name} near its limits"] = uj * (np.abs(uj) / top) ** 4
        out[f"sign of input {name}"] = np.sign(uj)
        out[f"change of input {name}"] = np.concatenate([[0.0], np.diff(uj)])
        if lag > 0:
            out[f"input {name} {lag} samples earlier"] = np.concatenate([np.full(lag, uj[0]), uj[:-lag]])
    for i, name in enumerate(model.output_names):
        if name in run.measured:
            out[f"simulated {name}"] = y_sim[:, i]
    return out


def residual_analysis(ctx, fit, *, max_lag: int | None = None) -> ResidualAnalysis:
    """Residual tests of every run and measured output of ``fit`` (see the module docstring).

    A prediction-error fit's residuals are its filter's innovations (its
    ``y_sim`` holds the one-step predictions), the signature signals come from
    its filtered states and the recorded input: the innovations of a right
    model are white.
    """
    model = fit.model
    if fit.states is not None:  # prediction error: the innovations of the fit's filter, its filtered states
        from pendid.diagnose.likelihood import prediction_sims

        sims = prediction_sims(ctx, fit)
    else:
        sims = simulate_runs(model, fit.values, ctx.runs, controller=ctx.controller, simulation=ctx.simulation,
                             x0=fit.x0)
    outputs: list[OutputResidual] = []
    signals: dict = {}
    states: dict = {}
    for run in ctx.runs:
        sim = sims[run.name]
        states[run.name] = sim.x
        if not np.all(np.isfinite(sim.y)):
            continue
        per_run_signals = None
        for i, name in enumerate(model.output_names):
            if name not in run.measured:
                continue
            y = run.y[:, i]
            keep = np.isfinite(y)
            if keep.sum() < 16:
                continue
            e = np.where(keep, y - sim.y[:, i], 0.0)
            auto = residual_autocorrelation(e, max_lag, dt=run.dt)
            cross = []
            for j in range(model.nu):
                if np.ptp(sim.u[:, j]) > 0:
                    cross.append(residual_input_crosscorrelation(e, sim.u[:, j], max_lag))
            peak_lag = 0
            if cross:
                c = cross[0]
                pos = c.lags >= 0
                peak_lag = int(c.lags[pos][np.argmax(np.abs(c.values[pos]))])
            if per_run_signals is None:
                per_run_signals = signature_signals(model, run, sim.x, sim.u, sim.y, lag=peak_lag)
                signals[run.name] = per_run_signals
            sig = []
            for sname, s in per_run_signals.items():
                if np.ptp(s) == 0:
                    continue
                sig.append(Signature(sname, _corr(e, s), correlation_band(e, s)))
            sigma2 = float(noise_variance(y[keep]))
            f, psd = _signal.welch(e, fs=1.0 / run.dt, nperseg=min(e.size, 512))
            floor = 2.0 * sigma2 * run.dt
            total = float(np.sum(psd))
            excess = float(np.sum(psd[psd > 10 * floor])) / total if total > 0 else 0.0
            outputs.append(
                OutputResidual(
                    run=run.name, role=run.role, output=name, unit=model.outputs[i].unit,
                    rms=float(np.sqrt(np.mean(e[keep] ** 2))), mean=float(np.mean(e[keep])),
                    noise_std=float(np.sqrt(sigma2)), auto_outside=auto.fraction_outside,
                    cross_outside=max((c.fraction_outside for c in cross), default=0.0), cross_peak_lag=peak_lag,
                    white=bool(auto.white and all(c.white for c in cross)), excess_power=excess,
                    peak_frequency=float(f[np.argmax(psd[1:]) + 1]) if f.size > 1 else float("nan"),
                    signatures=sig, frequency=f, psd=psd, noise_psd=floor,
                )
            )
    return ResidualAnalysis(outputs=outputs, signals=signals, states=states)
