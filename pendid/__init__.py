"""pendid: recorded pendulum runs to validated physical models.

The public face; everything else lives in the modules named here.  A
notebook session (``docs/python_api.md``)::

    import pendid
    model = pendid.resolve_model("simple_pendulum")        # a built-in, "rig.py", "pkg.mod:build", or ModelBuilder
    run = pendid.Run.from_arrays(t, u=u, y=y, model=model, name="swing")
    result = pendid.identify(model, [run], free=["m", "b"])
    result.compare(); result.to_dataframe()
    pendid.write_report(result, "out")

``pendid.identify``, ``pendid.diagnose`` and ``pendid.estimate`` are the
subpackages, callable as :func:`pendid.api.identify`, :func:`pendid.api.diagnose`
and :func:`pendid.api.estimate`.
"""

from pendid._version import __version__
from pendid.errors import ConfigError, DataError, IdentificationError, PendidError
from pendid.models import get_model, model_names, resolve_model
from pendid.models.base import ModelBuilder, PlantModel
from pendid.effects import apply_effects
from pendid.config import IdentifyConfig, SimulationConfig, load_config
from pendid.data import Run
from pendid.linear import LinearModel, linearize, lqr, place_poles
from pendid.simulate import discretize, rollout_function, simulate, simulate_closed_loop
import pendid.identify as identify
import pendid.diagnose as diagnose
import pendid.estimate as estimate
from pendid.identify import Identifier, IdentificationResult
from pendid.api import Experiment, load_experiment, swingup, write_report
from pendid import api as _api

# the subpackages stay packages and are callable as the functions of pendid.api
_api.callable_package(identify, _api.identify)
_api.callable_package(diagnose, _api.diagnose)
_api.callable_package(estimate, _api.estimate)

__all__ = [
    "__version__",
    # errors
    "PendidError", "ConfigError", "DataError", "IdentificationError",
    # models
    "ModelBuilder", "PlantModel", "resolve_model", "get_model", "model_names", "apply_effects",
    # runs and configs
    "Run", "Experiment", "load_experiment", "load_config", "IdentifyConfig", "SimulationConfig",
    # identification
    "identify", "Identifier", "IdentificationResult", "write_report", "diagnose", "estimate", "swingup",
    # simulation and control
    "simulate", "simulate_closed_loop", "discretize", "rollout_function",
    "LinearModel", "linearize", "lqr", "place_poles",
]
