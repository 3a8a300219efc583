"""NMPC swing-up in closed loop on the virtual lab's true plant.

* :mod:`pendid.nmpc.ocp`: the multiple-shooting NMPC (:class:`NMPC`).
* :mod:`pendid.nmpc.policies`: the NMPC in the loop, seed 002's energy
  swing-up, the LQR catch and the switching between them.
* :mod:`pendid.nmpc.plant`: the true plant and the observers.
* :mod:`pendid.nmpc.harness`: the closed loop and the swing-up metrics.
* :mod:`pendid.nmpc.plans`: the long-horizon plan a tracking NMPC follows: built,
  read, written, its continuity gap.
* :mod:`pendid.nmpc.dual`: identify, then swing up in one run (excite, back to rest,
  re-plan for the EKF's estimates, swing).
* :mod:`pendid.nmpc.experiment`: all of it from a config's ``swingup:`` section
  (:mod:`pendid.nmpc.config`).
* :mod:`pendid.nmpc.results`: every controller of a config run, and the
  trajectories, ``swingup.json`` and figures written (``pendid swingup``).
"""

from pendid.nmpc.config import SwingupConfig, parse_swingup_config
from pendid.nmpc.experiment import SwingupSetup, build_controller, run_controller, setup_swingup
from pendid.nmpc.harness import ClosedLoopResult, closed_loop, swingup_metrics, swingup_time
from pendid.nmpc.ocp import NMPC, NMPCStep, ReducedDynamics, wrap_angle
from pendid.nmpc.plant import EncoderObserver, TruePlant, TrueStateObserver, true_plant
from pendid.nmpc.policies import EnergySwingup, LQRCatch, NMPCPolicy, SwingupController
from pendid.nmpc.results import SwingupOutcome, run_swingup_experiment, write_swingup

__all__ = [
    "NMPC",
    "NMPCStep",
    "ReducedDynamics",
    "wrap_angle",
    "NMPCPolicy",
    "EnergySwingup",
    "LQRCatch",
    "SwingupController",
    "TruePlant",
    "true_plant",
    "TrueStateObserver",
    "EncoderObserver",
    "ClosedLoopResult",
    "closed_loop",
    "swingup_metrics",
    "swingup_time",
    "SwingupConfig",
    "parse_swingup_config",
    "SwingupSetup",
    "setup_swingup",
    "build_controller",
    "SwingupOutcome",
    "run_swingup_experiment",
    "write_swingup",
    "run_controller",
]
