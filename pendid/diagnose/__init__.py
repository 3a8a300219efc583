"""Diagnosis: show what the simulation gets wrong, name the cause, extend the model, measure the gain.

``diagnose(cfg, model, runs)`` identifies the base model (or reads an
earlier ``result.json``), analyses its residuals against the signals that
reveal each effect (:mod:`pendid.diagnose.residuals`), ranks every
applicable effect of :mod:`pendid.effects` by a score test at the base fit
that needs no refit (:mod:`pendid.diagnose.score`: Jacobians by AD through
the extended model's rollout at the effect's neutral values, corrected for
correlated residuals), refits the most promising, keeps one only if the
validation runs improve and the information criterion agrees
(:mod:`pendid.diagnose.engine`, :mod:`pendid.diagnose.refit`), and repeats
until the residuals are white or nothing helps.  The :class:`Diagnosis` it
returns names the cause in one sentence (:mod:`pendid.diagnose.verdict`).
"""

from pendid.diagnose.config import DiagnoseConfig, parse_diagnose_config
from pendid.diagnose.diagnosis import Diagnosis, diagnose
from pendid.diagnose.engine import Candidate, Step, search
from pendid.diagnose.refit import Context, Fit
from pendid.diagnose.residuals import ResidualAnalysis, residual_analysis
from pendid.diagnose.score import ScoreTest, base_linearization, score_test, score_tests

__all__ = [
    "diagnose",
    "Diagnosis",
    "DiagnoseConfig",
    "parse_diagnose_config",
    "search",
    "Step",
    "Candidate",
    "Context",
    "Fit",
    "ResidualAnalysis",
    "residual_analysis",
    "ScoreTest",
    "score_test",
    "score_tests",
    "base_linearization",
]

# pendid.diagnose is also the function pendid.api.diagnose, whoever imports the package first
import sys as _sys  # noqa: E402

from pendid._callable import callable_package as _callable_package  # noqa: E402

_callable_package(_sys.modules[__name__], "pendid.api:diagnose")
