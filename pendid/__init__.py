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
and :func:`pendid.api.estimate` (``pendid.simulate`` likewise: the module, callable
as :func:`pendid.simulate.simulate`).

Every name is imported when it is first used (PEP 562): ``import pendid``
loads neither CasADi nor matplotlib nor ``scipy.signal``, so ``pendid --help``
and a command's first line come at once.
"""

import importlib as _importlib

from pendid._version import __version__
from pendid.errors import ConfigError, DataError, IdentificationError, PendidError

#: public name -> the module it lives in (a name equal to its module's last part is the module itself)
_WHERE = {
    "resolve_model": "pendid.models", "get_model": "pendid.models", "model_names": "pendid.models",
    "ModelBuilder": "pendid.models.base", "PlantModel": "pendid.models.base",
    "apply_effects": "pendid.effects",
    "IdentifyConfig": "pendid.config", "SimulationConfig": "pendid.config", "load_config": "pendid.config",
    "Run": "pendid.data",
    "LinearModel": "pendid.linear", "linearize": "pendid.linear", "lqr": "pendid.linear",
    "place_poles": "pendid.linear",
    "simulate": "pendid.simulate", "discretize": "pendid.simulate", "rollout_function": "pendid.simulate",
    "simulate_closed_loop": "pendid.simulate",
    "identify": "pendid.identify", "diagnose": "pendid.diagnose", "estimate": "pendid.estimate",
    "Identifier": "pendid.identify", "IdentificationResult": "pendid.identify",
    "Experiment": "pendid.api", "load_experiment": "pendid.api", "swingup": "pendid.api",
    "write_report": "pendid.api",
}
#: names that are modules, callable as their function (``pendid._callable``)
_MODULES = {"identify", "diagnose", "estimate", "simulate"}


def __getattr__(name: str):
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module 'pendid' has no attribute {name!r}")
    module = _importlib.import_module(where)
    value = module if name in _MODULES else getattr(module, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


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
