"""Simulation-error grey-box identification (seed 002 §2.1, eq. 2.2).

``Identifier(model, free=[...], options=IdentifyConfig(...)).fit(runs).result_``
fits the free parameters of a :class:`~pendid.models.base.PlantModel` to the
training runs by minimising the weighted squared difference between measured
and simulated outputs (single or multiple shooting, open or closed loop),
with a bounded Gauss-Newton/Levenberg-Marquardt method on CasADi's exact
Jacobians or CasADi's SQP/IPOPT, and reports the parameters with their
Gauss-Newton covariance, intervals and identifiability warnings, and the fit
on training and validation runs.  :func:`identify` does the same from an
experiment config.
"""

from pendid.identify.estimator import Identifier, identify, output_weights, simulate_runs
from pendid.identify.parameters import ParameterSet
from pendid.identify.problem import Problem
from pendid.identify.result import IdentificationResult, RunFit
from pendid.identify.solvers import STATUSES, SolverOutcome, gauss_newton, nlp_solve
from pendid.identify.uncertainty import Uncertainty, covariance_factor, parameter_uncertainty

__all__ = [
    "Identifier",
    "identify",
    "simulate_runs",
    "output_weights",
    "IdentificationResult",
    "RunFit",
    "ParameterSet",
    "Problem",
    "SolverOutcome",
    "STATUSES",
    "gauss_newton",
    "nlp_solve",
    "Uncertainty",
    "parameter_uncertainty",
    "covariance_factor",
]

# pendid.identify is also the function pendid.api.identify, whoever imports the package first
import sys as _sys  # noqa: E402

from pendid._callable import callable_package as _callable_package  # noqa: E402

_callable_package(_sys.modules[__name__], "pendid.api:identify")
