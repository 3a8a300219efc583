"""Which candidates these runs cannot tell from the base parameters, or from each other.

The score test (:mod:`pendid.diagnose.score`) projects each candidate's
columns onto the complement of the base columns.  What is left says how
much of the candidate these runs can see on its own: nothing (a duplicate,
``DUPLICATE_TOLERANCE``), or less than :data:`CONFOUND_TOLERANCE` of its
norm (confounded: a gain error on the voltage and a wrong Rm with Br, or
with Rm fixed the arm inertia).  :func:`confounders` names the base
parameters that reproduce a candidate; :func:`mark_twins` pairs candidates
whose remaining signatures are the same.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from pendid.diagnose.linearization import BaseLinearization
    from pendid.diagnose.score import ScoreTest

__all__ = ["CONFOUND_TOLERANCE", "confounders", "mark_twins"]

#: a candidate whose every column keeps less than this fraction of its norm outside span(J_theta) is *confounded*
#: with the base parameters: at least 99.5 % of its signature (1 - 0.07^2 of the squared norm) is something the
#: base parameters already do, so these runs cannot tell the two apart even when the test finds it significant
CONFOUND_TOLERANCE = 0.07


def confounders(base: "BaseLinearization", col: np.ndarray, *, most: int = 4) -> list[str]:
    """The fewest base parameters (at most ``most``) that reproduce the unit column ``col`` as well as all do.

    Greedy (orthogonal matching pursuit over ``base.J`` by groups: each free
    parameter is a group, each estimated initial state with its columns of
    every run another): add the group most aligned with what is left, until
    what is left is within 0.05 (of the unit norm) of what the whole base
    span leaves.  The free parameters are tried first, the initial states
    only when the parameters alone do not get there.  Returns parameter
    names, and ``theta(0) of every run`` for a state, the most aligned first.
    """
    J = base.J
    if not J.size:
        return []
    Qa = base.Q_all
    floor = float(np.linalg.norm(col - Qa @ (Qa.T @ col))) + 0.05
    groups: dict[str, list[int]] = {}
    for i, label in enumerate(base.labels):
        groups.setdefault(label.split(" of ")[0] + (" of every run" if " of " in label else ""), []).append(i)
    params = [g for g in groups if " of " not in g]

    def greedy(pool: list[str]) -> tuple[list[str], float]:
        chosen: list[str] = []
        left = col.copy()
        while len(chosen) < min(most, len(pool)) and float(np.linalg.norm(left)) > floor:
            best = max((g for g in pool if g not in chosen),
                       key=lambda g: float(np.linalg.norm(J[:, groups[g]].T @ left)))
            chosen.append(best)
            B = J[:, [i for g in chosen for i in groups[g]]]
            left = col - B @ np.linalg.lstsq(B, col, rcond=None)[0]
        return chosen, float(np.linalg.norm(left))

    chosen, left = greedy(params)
    if left > floor:  # the parameters alone do not reproduce it: the initial states take part
        chosen, _ = greedy(list(groups))
    return chosen


def mark_twins(tests: "dict[str, ScoreTest]") -> None:
    """Record, on each tested candidate, the others whose signature in these runs is the same (``twins``).

    Two candidates are twins when the parts of their linearised steps the base
    parameters cannot reproduce (``signature``, unit norm) are parallel to within
    :data:`CONFOUND_TOLERANCE` (the sine of the angle between them): whatever
    one explains in these runs the other explains as well.
    """
    tested = [t for t in tests.values() if t.status == "tested" and t.signature is not None]
    for i, a in enumerate(tested):
        for b in tested[i + 1:]:
            if a.signature.shape != b.signature.shape:
                continue
            cos = abs(float(a.signature @ b.signature))
            if math.sqrt(max(0.0, 1.0 - cos * cos)) < CONFOUND_TOLERANCE:
                a.twins.append(b.name)
                b.twins.append(a.name)
