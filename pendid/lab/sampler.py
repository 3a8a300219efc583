"""The virtual lab's sampler: sensors (noise, quantisation), sampling instants, random streams.

* Sensors: additive Gaussian noise of standard deviation ``noise_std`` is
  added to the true output *before* quantisation (electrical noise in front
  of the converter, or chatter at an encoder's count edges), then the value
  is rounded to a whole number of steps: ``2 pi / counts_per_rev`` rad for an
  encoder, ``resolution`` (in the output's unit) otherwise.
* Time-stamp jitter: the sampling instants are ``t_k = k dt + e_k`` with
  ``e_k`` Gaussian of standard deviation ``time_jitter``, clipped to
  ``±dt/4`` (so time stays increasing) and rounded to 1 µs; ``t_0 = 0``.
* Random streams: one :class:`numpy.random.Generator` per run and purpose,
  seeded from the record seed and the run's name (CRC-32).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Mapping

import numpy as np

__all__ = ["Sensors", "quantise", "sampling_instants", "run_generator"]


def quantise(y: np.ndarray, stds: np.ndarray, steps, noise: np.ndarray) -> np.ndarray:
    """Measured outputs: ``y + stds * noise``, each rounded to whole quantisation steps (None: not rounded).

    ``y`` and ``noise`` are ``(..., ny)`` in the outputs' units; ``noise`` holds
    standard-normal draws.  ``y`` is modified in place and returned.
    """
    ym = y + stds * noise
    for i, step in enumerate(steps):
        if step is not None:
            ym[..., i] = step * np.floor(ym[..., i] / step + 0.5)
    return ym


@dataclass(frozen=True)
class Sensors:
    """What a rig's sensors make of its outputs.

    Attributes
    ----------
    steps : tuple of (float or None)
        Quantisation step of each output in its unit (None: not quantised).
    noise_std : ndarray, shape (ny,)
        Standard deviation of the additive noise, output units.
    """

    steps: tuple
    noise_std: np.ndarray

    @classmethod
    def of(cls, output_names, sensors: Mapping) -> "Sensors":
        """From ``sensors:`` (output name -> :class:`pendid.lab.schema.SensorConfig`); others exact."""
        steps = tuple(sensors[n].step if n in sensors else None for n in output_names)
        noise = np.array([sensors[n].noise_std if n in sensors else 0.0 for n in output_names])
        return cls(steps=steps, noise_std=noise)

    def measure(self, y: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """Measured values of the true outputs ``y`` with standard-normal draws ``noise`` (a new array)."""
        return quantise(np.array(y, dtype=float), self.noise_std, self.steps, noise)


def sampling_instants(n: int, dt: float, jitter: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` sampling instants ``k dt + e_k`` (s), ``e_k`` jitter of std ``jitter`` (module docstring)."""
    k = np.arange(n)
    t = np.round(k * dt, 12)
    if jitter > 0:
        e = np.clip(rng.normal(0.0, jitter, size=n), -dt / 4, dt / 4)
        e[0] = 0.0
        t = np.round(t + e, 6)
    return t


def run_generator(seed: int, run_name: str, purpose: int) -> np.random.Generator:
    """The generator of one run and purpose (0 programmes, 1 jitter, 2 measurement noise)."""
    return np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(run_name.encode()), purpose]))
