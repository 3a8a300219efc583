"""The virtual lab: record runs of a rig's "true" plant as a real rig would.

``pendid record CONFIG --out DIR`` simulates a plant that is more faithful
than the nominal model (a parameter set plus named effects from
:mod:`pendid.effects`), drives it with an input programme, samples it like a
real rig and writes the runs as CSV files in the conventions of the real
recordings, with the truth in a separate ``truth.yaml``.  Seed 003's virtual
laboratory stands in for hardware in the same way.

A record config is an ordinary experiment config (:mod:`pendid.config`): its
``runs:`` name the CSV files the recording produces and how their columns
map to the model, so the same file can be simulated and identified against
the recorded runs.  Its ``record:`` section, validated here, says how to
record each run::

    record:
      seed: 2                      # numpy Generator seed: same seed, same bytes
      dt: 0.002                    # sampling period, s
      truth:                       # the true plant
        preset: srv02_seed002_nominal
        parameters: {Bp: 4.0e-4}   # true values overriding the preset
        effects: [{name: "coulomb_friction:arm", values: {Fc_arm: 0.02}}]
      integration: {method: rk4, substeps: 20}
      sensors:
        theta: {counts_per_rev: 4096}              # encoder: steps of 2 pi / 4096 rad
        x: {resolution: 0.0032, noise_std: 1e-4}   # linear sensor, m
      time_jitter: 0.0             # std of the sampling instants, s
      runs:
        train:                     # a run name of the top-level runs:
          duration: 8.0
          initial_state: {alpha: 3.141592653589793}
          inputs:
            V: {type: pulses, times: [1, 3.5, 6], amplitudes: [2, 3, 2.5], width: 0.1}

Sampling model
--------------
* The plant is integrated between sampling instants with a step much finer
  than the sampling period: ``substeps`` RK4 steps per sample (explicit), or
  an implicit integrator for stiff models: CVODES (adaptive BDF, relative
  tolerance 1e-9, the default for a model marked stiff) or Radau collocation
  with ``substeps`` elements.
* Zero-order hold: the input computed at ``t_k`` acts on ``[t_k, t_{k+1})``.
  A continuous input delay ``d`` (the ``input_delay`` effect) is applied
  exactly: each sample interval is split where the delayed held input
  switches (``t_j + d``): the finer form of the one delay definition of
  :mod:`pendid.delay`, whose interval means are what the identification
  simulator applies.
* Sensors: additive Gaussian noise of standard deviation ``noise_std`` is
  added to the true output *before* quantisation (electrical noise in front
  of the converter, or chatter at an encoder's count edges), then the value
  is rounded to a whole number of steps: ``2 pi / counts_per_rev`` rad for an
  encoder, ``resolution`` (in the output's unit) otherwise.  A recorded
  value is therefore always an integer multiple of its step.
* Time-stamp jitter: the sampling instants are ``t_k = k dt + e_k`` with
  ``e_k`` Gaussian of standard deviation ``time_jitter``, clipped to
  ``±dt/4`` (so time stays increasing) and rounded to 1 µs, the resolution
  of a typical logger; ``t_0 = 0``.  The plant really is sampled, and the
  input really switches, at those instants; the CSV holds them.
* Closed loop: the controller of the top-level ``controller:`` section sees
  the *measured* (noisy, quantised) outputs (a state-feedback controller
  sees the true state, as with a perfect observer); a linear-quadratic or
  pole-placement gain is designed on the config's nominal model
  (:func:`pendid.parameters.config_parameter_values`), as a lab designs on its own model.

The code lives in the virtual lab's package :mod:`pendid.lab` (programmes,
schema, true plant, sampler, closed loop, recorder, writer); this module
re-exports what the command and the tests use.

Randomness comes from one :class:`numpy.random.Generator` per run and
purpose, seeded from ``record.seed`` and the run's name (CRC-32), so the same
seed gives the same files byte for byte, and adding or reordering runs does
not change the others.  Numbers are written with :func:`repr`, which is exact
(round trip) and reproducible.
"""

from __future__ import annotations

from pendid.lab.plant import TruePlant
from pendid.lab.programmes import (
    ChirpProgramme,
    ConstantProgramme,
    MultisineProgramme,
    PRBSProgramme,
    Programme,
    PulsesProgramme,
    RandomLevelsProgramme,
    StepsProgramme,
    prbs_sequence,
    programme_values,
)
from pendid.lab.recorder import RecordedRun, Recording, record, record_plant
from pendid.lab.schema import (
    IntegrationConfig,
    RecordConfig,
    RunRecordConfig,
    SensorConfig,
    TruthConfig,
    parse_record_config,
    truth_model,
)
from pendid.lab.writer import format_csv, write_recording

__all__ = [
    "RecordConfig",
    "TruthConfig",
    "SensorConfig",
    "IntegrationConfig",
    "RunRecordConfig",
    "Recording",
    "RecordedRun",
    "parse_record_config",
    "truth_model",
    "record_plant",
    "programme_values",
    "prbs_sequence",
    "record",
    "format_csv",
    "write_recording",
    "ChirpProgramme",
    "ConstantProgramme",
    "MultisineProgramme",
    "PRBSProgramme",
    "Programme",
    "PulsesProgramme",
    "RandomLevelsProgramme",
    "StepsProgramme",
    "TruePlant",
]


def _step_function(model, method: str, substeps: int):
    """``G(x, u, p, h) -> x(h)``: the true plant's span step (:func:`pendid.discretization.step_function`, reference)."""
    from pendid.discretization import Discretization, step_function

    return step_function(model, Discretization(method, substeps), reference=True)
