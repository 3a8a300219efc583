"""The virtual lab: a rig's "true" plant, its signal programmes, sensors and closed loop.

Modules
-------
:mod:`pendid.lab.programmes`
    Input, reference and feedforward programmes (pulses, chirp, PRBS, ...).
:mod:`pendid.lab.schema`
    The ``record:`` section of a config and its checks.
:mod:`pendid.lab.plant`
    :class:`TruePlant`: model, true parameters, effects, fine integration,
    the input delay within the hold, sensors.
:mod:`pendid.lab.sampler`
    Quantisation, noise, sampling instants with jitter, random streams.
:mod:`pendid.lab.loop`
    The one numeric closed loop (``pendid record`` and ``pendid swingup``).
:mod:`pendid.lab.recorder`, :mod:`pendid.lab.writer`
    ``pendid record``: the runs, then the CSV files, ``truth.yaml`` and README.
"""

from pendid.lab.loop import LoopRun, TrueStateObserver, closed_loop
from pendid.lab.plant import TruePlant, build_true_plant
from pendid.lab.sampler import Sensors, quantise, sampling_instants

__all__ = [
    "TruePlant",
    "build_true_plant",
    "Sensors",
    "quantise",
    "sampling_instants",
    "LoopRun",
    "TrueStateObserver",
    "closed_loop",
]
