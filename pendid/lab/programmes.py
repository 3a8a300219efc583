"""Signal programmes of the virtual lab: what drives a recorded run's inputs and references.

Each programme is a strict pydantic model (the ``type:`` of an entry under
``record.runs.<run>.inputs``, ``reference`` or ``feedforward``) and
:func:`programme_values` evaluates it at the sampling instants; a list of
programmes is summed (:func:`signal`).  Values are in the input's unit
(V, N, N m ...), times in s.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import Field, field_validator, model_validator

from pendid.config import StrictModel
from pendid.errors import ConfigError

__all__ = [
    "ConstantProgramme",
    "PulsesProgramme",
    "StepsProgramme",
    "ChirpProgramme",
    "PRBSProgramme",
    "MultisineProgramme",
    "RandomLevelsProgramme",
    "Programme",
    "PROGRAMME_TYPES",
    "prbs_sequence",
    "programme_values",
    "signal",
    "describe_programmes",
]


class _Window(StrictModel):
    start: float = Field(0.0, ge=0, description="time the programme starts, s")
    duration: float | None = Field(None, gt=0, description="how long it lasts, s (default: to the end of the run)")

    def active(self, t: np.ndarray) -> np.ndarray:
        end = math.inf if self.duration is None else self.start + self.duration
        return (t >= self.start - 1e-12) & (t < end - 1e-12)


class ConstantProgramme(_Window):
    """A constant ``value`` over the window (zero outside)."""

    type: Literal["constant"]
    value: float


class PulsesProgramme(StrictModel):
    """Rectangular pulses: amplitude ``amplitudes[i]`` from ``times[i]`` for ``width`` s."""

    type: Literal["pulses"]
    times: list[float] = Field(min_length=1, description="pulse start times, s")
    amplitudes: float | list[float] = Field(description="one amplitude, or one per pulse (input unit)")
    width: float | list[float] = Field(description="pulse duration(s), s")

    @model_validator(mode="after")
    def _lengths(self):
        for key in ("amplitudes", "width"):
            value = getattr(self, key)
            if isinstance(value, list) and len(value) != len(self.times):
                raise ValueError(f"{key}: expected one value per pulse ({len(self.times)}), found {len(value)}")
        widths = self.width if isinstance(self.width, list) else [self.width]
        if any(w <= 0 for w in widths):
            raise ValueError("width: expected positive pulse durations")
        return self


class StepsProgramme(StrictModel):
    """Piecewise constant: ``levels[i]`` from ``times[i]`` until the next time; ``initial`` before."""

    type: Literal["steps"]
    times: list[float] = Field(min_length=1, description="switching times, s, increasing")
    levels: list[float] = Field(min_length=1, description="level after each switching time (input unit)")
    initial: float = Field(0.0, description="level before the first switching time")

    @model_validator(mode="after")
    def _lengths(self):
        if len(self.levels) != len(self.times):
            raise ValueError(f"levels: expected one level per time ({len(self.times)}), found {len(self.levels)}")
        if any(b <= a for a, b in zip(self.times, self.times[1:])):
            raise ValueError("times: expected strictly increasing switching times")
        return self


class ChirpProgramme(_Window):
    """A swept sine ``offset + amplitude sin(phi(tau))`` from ``f0`` to ``f1`` Hz over ``duration`` s.

    ``linear``: instantaneous frequency ``f0 + (f1 - f0) tau / duration``;
    ``logarithmic``: ``f0 (f1 / f0)^(tau / duration)`` (needs ``f0 > 0``).
    Seed 002 §2.1.3 sweeps "from nearly 0 Hz up to 12 Hz".
    """

    type: Literal["chirp"]
    amplitude: float
    f0: float = Field(0.0, ge=0, description="start frequency, Hz")
    f1: float = Field(gt=0, description="end frequency, Hz")
    duration: float = Field(gt=0, description="sweep duration, s")
    sweep: Literal["linear", "logarithmic"] = "linear"
    offset: float = 0.0

    @model_validator(mode="after")
    def _log(self):
        if self.sweep == "logarithmic" and self.f0 <= 0:
            raise ValueError("f0: a logarithmic sweep needs f0 > 0")
        return self


class PRBSProgramme(_Window):
    """Pseudo-random binary sequence ``offset ± amplitude`` from a maximal-length LFSR.

    One bit lasts ``clock`` s; ``order`` n gives a period of ``2^n - 1`` bits.
    Deterministic (the register starts at all ones): the seed does not change it.
    """

    type: Literal["prbs"]
    amplitude: float
    clock: float = Field(gt=0, description="bit duration, s")
    order: int = Field(9, ge=3, le=16, description="shift-register length n (period 2^n - 1 bits)")
    offset: float = 0.0


class MultisineProgramme(_Window):
    """A sum of sines at ``frequencies`` Hz, scaled so its peak over the window is ``amplitude``.

    ``schroeder`` phases (``-pi k (k - 1) / K``) give a low crest factor and are
    deterministic; ``random`` phases are drawn from the run's generator.
    """

    type: Literal["multisine"]
    amplitude: float
    frequencies: list[float] = Field(min_length=1, description="component frequencies, Hz")
    phases: Literal["schroeder", "random"] = "schroeder"
    offset: float = 0.0

    @field_validator("frequencies")
    @classmethod
    def _positive(cls, v):
        if any(f <= 0 for f in v):
            raise ValueError("expected positive frequencies")
        return v


class RandomLevelsProgramme(_Window):
    """Random levels held for ``hold`` s, optionally low-pass filtered (the QUBE data's feedforward).

    Each level is drawn uniformly from ``levels`` if given, else uniformly in
    ``[-amplitude, amplitude]``; a first-order filter of time constant
    ``time_constant`` s smooths the switches (``0``: none).  The recorded
    QUBE-Servo 2 runs (``shared/data/README.md``) add such a ±0.5 V random
    feedforward while balancing.
    """

    type: Literal["random_levels"]
    hold: float = Field(gt=0, description="time each level is held, s")
    amplitude: float | None = Field(None, ge=0)
    levels: list[float] | None = Field(None, min_length=1)
    time_constant: float = Field(0.0, ge=0, description="first-order smoothing time constant, s")

    @model_validator(mode="after")
    def _one_source(self):
        if (self.amplitude is None) == (self.levels is None):
            raise ValueError("expected exactly one of amplitude and levels")
        return self


Programme = Annotated[
    Union[
        ConstantProgramme,
        PulsesProgramme,
        StepsProgramme,
        ChirpProgramme,
        PRBSProgramme,
        MultisineProgramme,
        RandomLevelsProgramme,
    ],
    Field(discriminator="type"),
]


PROGRAMME_TYPES = ("constant", "pulses", "steps", "chirp", "prbs", "multisine", "random_levels")
"""The ``type:`` tags of :data:`Programme`, for error messages."""


# Maximal-length Fibonacci LFSR taps (1-indexed), Xilinx XAPP052 Table 3.
_LFSR_TAPS = {
    3: (3, 2),
    4: (4, 3),
    5: (5, 3),
    6: (6, 5),
    7: (7, 6),
    8: (8, 6, 5, 4),
    9: (9, 5),
    10: (10, 7),
    11: (11, 9),
    12: (12, 6, 4, 1),
    13: (13, 4, 3, 1),
    14: (14, 5, 3, 1),
    15: (15, 14),
    16: (16, 15, 13, 4),
}


def prbs_sequence(order: int, n_bits: int) -> np.ndarray:
    """``n_bits`` bits (0/1) of the maximal-length LFSR of length ``order`` (period ``2^order - 1``).

    The register starts at all ones; bit ``k`` is the register's output before
    its ``k``-th shift (XNOR-free Fibonacci form with the taps of Xilinx
    XAPP052 Table 3).
    """
    if order not in _LFSR_TAPS:
        raise ConfigError(f"prbs order: expected one of {min(_LFSR_TAPS)}..{max(_LFSR_TAPS)}, found {order}")
    taps = _LFSR_TAPS[order]
    state = [1] * order
    out = np.empty(n_bits, dtype=np.int8)
    for k in range(n_bits):
        out[k] = state[-1]
        fb = 0
        for tap in taps:
            fb ^= state[tap - 1]
        state = [fb] + state[:-1]
    return out


def _phase_chirp(p: ChirpProgramme, tau: np.ndarray) -> np.ndarray:
    T = p.duration
    if p.sweep == "linear":
        return 2 * math.pi * (p.f0 * tau + 0.5 * (p.f1 - p.f0) * tau**2 / T)
    k = math.log(p.f1 / p.f0)
    return 2 * math.pi * p.f0 * T / k * (np.exp(tau * k / T) - 1.0)


def programme_values(programme, t: np.ndarray, rng: np.random.Generator | None = None, dt: float | None = None) -> np.ndarray:
    """Value of one input programme at the sampling instants ``t`` (s).

    Parameters
    ----------
    programme : one of the programme models of :data:`Programme`
    t : ndarray, shape (N,)
        Sampling instants in s, increasing.
    rng : numpy.random.Generator, optional
        Needed by ``random_levels`` and by ``multisine`` with random phases.
    dt : float, optional
        Nominal sampling period in s (for the ``random_levels`` filter;
        default: the median step of ``t``).
    """
    t = np.asarray(t, dtype=float)
    if isinstance(programme, ConstantProgramme):
        return np.where(programme.active(t), programme.value, 0.0)
    if isinstance(programme, PulsesProgramme):
        n = len(programme.times)
        amps = programme.amplitudes if isinstance(programme.amplitudes, list) else [programme.amplitudes] * n
        widths = programme.width if isinstance(programme.width, list) else [programme.width] * n
        u = np.zeros_like(t)
        for t0, a, w in zip(programme.times, amps, widths):
            u += np.where((t >= t0 - 1e-12) & (t < t0 + w - 1e-12), a, 0.0)
        return u
    if isinstance(programme, StepsProgramme):
        times = np.asarray(programme.times)
        idx = np.searchsorted(times, t + 1e-12, side="right") - 1
        levels = np.concatenate([[programme.initial], programme.levels])
        return levels[idx + 1]
    if isinstance(programme, ChirpProgramme):
        tau = t - programme.start
        active = programme.active(t)
        phase = _phase_chirp(programme, np.clip(tau, 0.0, programme.duration))
        return np.where(active, programme.offset + programme.amplitude * np.sin(phase), 0.0)
    if isinstance(programme, PRBSProgramme):
        active = programme.active(t)
        k = np.floor((t - programme.start) / programme.clock + 1e-9).astype(int)
        k = np.clip(k, 0, None)
        bits = prbs_sequence(programme.order, int(k.max()) + 1 if k.size else 1)
        level = programme.offset + programme.amplitude * (2.0 * bits[k] - 1.0)
        return np.where(active, level, 0.0)
    if isinstance(programme, MultisineProgramme):
        return _multisine_values(programme, t, rng)
    if isinstance(programme, RandomLevelsProgramme):
        return _random_levels_values(programme, t, rng, dt)
    raise ConfigError(f"unknown programme {programme!r}")  # pragma: no cover - schema forbids it


def _multisine_values(p: MultisineProgramme, t: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
    """A multisine at ``t`` (s): Schroeder or random phases, scaled to peak ``amplitude`` inside its window."""
    active = p.active(t)
    freqs = np.asarray(p.frequencies)
    K = freqs.size
    if p.phases == "schroeder":
        kk = np.arange(1, K + 1)
        phases = -math.pi * kk * (kk - 1) / K
    else:
        if rng is None:
            raise ConfigError("multisine: random phases need a random generator")
        phases = rng.uniform(0.0, 2 * math.pi, size=K)
    tau = t - p.start
    raw = np.sin(2 * math.pi * np.outer(tau, freqs) + phases).sum(axis=1)
    peak = np.max(np.abs(raw[active])) if np.any(active) else 1.0
    scale = p.amplitude / peak if peak > 0 else 0.0
    return np.where(active, p.offset + scale * raw, 0.0)


def _random_levels_values(p: RandomLevelsProgramme, t: np.ndarray, rng: np.random.Generator | None,
                          dt: float | None) -> np.ndarray:
    """Random levels at ``t`` (s), held ``hold`` s each, smoothed by the first-order filter when asked."""
    if rng is None:
        raise ConfigError("random_levels: needs a random generator")
    active = p.active(t)
    k = np.floor(np.clip(t - p.start, 0.0, None) / p.hold + 1e-9).astype(int)
    n_levels = int(k.max()) + 1 if k.size else 1
    if p.levels is not None:
        draws = np.asarray(p.levels)[rng.integers(0, len(p.levels), size=n_levels)]
    else:
        draws = rng.uniform(-p.amplitude, p.amplitude, size=n_levels)
    raw = np.where(active, draws[k], 0.0)
    if p.time_constant > 0:
        step = dt if dt is not None else float(np.median(np.diff(t))) if t.size > 1 else 1.0
        a = math.exp(-step / p.time_constant)
        out = np.empty_like(raw)
        acc = 0.0
        for i, v in enumerate(raw):
            acc = a * acc + (1.0 - a) * v
            out[i] = acc
        return out
    return raw


def signal(programmes: list, t: np.ndarray, rng: np.random.Generator, dt: float) -> np.ndarray:
    """Sum of ``programmes`` at the instants ``t`` (s); zero for an empty list."""
    out = np.zeros_like(t)
    for programme in programmes:
        out = out + programme_values(programme, t, rng, dt)
    return out


def describe_programmes(programmes: list) -> str:
    """One line naming each programme and its settings (the dataset README's experiment column)."""
    parts = []
    for prog in programmes:
        d = prog.model_dump(exclude_none=True)
        kind = d.pop("type")
        parts.append(kind + " (" + ", ".join(f"{k} {v}" for k, v in d.items()) + ")")
    return " + ".join(parts)
