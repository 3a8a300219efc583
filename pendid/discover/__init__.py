"""Diagnose beyond the effect library: the force a fitted model lacks, named as a term or located.

* :mod:`pendid.discover.forces`: the generalised force each joint lacks along
  each run, from the EKF with a random-walk force per joint and its
  Rauch-Tung-Striebel smoother, with its standard deviation;
* :mod:`pendid.discover.sparse`: weighted sequentially thresholded least
  squares (STLSQ) of that force on candidate physical terms, the threshold
  chosen leaving one run out;
* :mod:`pendid.discover.search`: the terms found become a
  ``discovered_term`` effect (:mod:`pendid.effects.discovered_term`),
  refitted by the simulation error method and kept by the library's rule;
* :mod:`pendid.discover.locate`: when nothing sparse explains the force,
  where the model is wrong (joint, region of position and velocity, size).

Figures: :mod:`pendid.plotting.forces`.
"""

from pendid.discover.forces import RunForces, estimate_forces
from pendid.discover.locate import Location
from pendid.discover.search import Discovery, DiscoverOptions, JointFinding, discover, discover_after_ladder
from pendid.discover.sparse import CrossValidation, SparseFit, cross_validate, stlsq

__all__ = [
    "CrossValidation",
    "DiscoverOptions",
    "Discovery",
    "JointFinding",
    "Location",
    "RunForces",
    "SparseFit",
    "cross_validate",
    "discover",
    "discover_after_ladder",
    "estimate_forces",
    "stlsq",
]
