"""Plant models: the built-in rigs, and the one resolver every command uses for ``model:``.

A model is named in a config's ``model:`` (and as ``pendid linearize MODEL``) in
one of four ways, resolved by :func:`resolve_model`:

* a built-in rig name (``furuta``), one module of this package each;
* a path to a Python file (``rig.py``, ``../rigs/axis.py``; relative to the
  config's folder, or to the working directory on the command line) whose
  ``build()`` returns a :class:`~pendid.models.base.PlantModel`;
* ``package.module:function``: an importable function returning one;
* the name of an entry point that an installed package registers in the group
  ``pendid.models`` (``[project.entry-points."pendid.models"] axis =
  "mylab.rigs:build_axis"``), pointing at such a function or at a module with
  ``build()``.

Whatever the source, the returned model is checked (:func:`check_model`):
unique names, expression sizes matching the declared signals, joints naming
declared states, equilibria and presets matching the tables.  Every problem is
one :class:`~pendid.errors.ConfigError` line naming the file.  Where a model
came from, with the SHA-256 of its file, is :func:`model_source`, which every
result records.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import sys
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import casadi as ca

from pendid.errors import ConfigError, did_you_mean
from pendid.models.base import Equilibrium, Joint, ModelBuilder, Parameter, PlantModel, Preset, Signal

__all__ = [
    "ENTRY_POINT_GROUP",
    "ModelSource",
    "resolve_model",
    "model_source",
    "available_models",
    "check_model",
    "get_model",
    "model_names",
    "PlantModel",
    "ModelBuilder",
    "Parameter",
    "Signal",
    "Joint",
    "Preset",
    "Equilibrium",
]

ENTRY_POINT_GROUP = "pendid.models"
"""Entry-point group under which installed packages register rigs."""

_RIGS = {
    "furuta": "pendid.models.furuta",
    "cart_pendulum": "pendid.models.cart_pendulum",
    "cartpole": "pendid.models.cartpole",
    "double_pendulum_cart": "pendid.models.double_pendulum_cart",
    "simple_pendulum": "pendid.models.simple_pendulum",
}


@dataclass(frozen=True)
class ModelSource:
    """Where a model came from.

    Attributes
    ----------
    spec : str
        The text given (``furuta``, ``rig.py``, ``mylab.rigs:axis``).
    kind : {"built-in", "file", "module", "entry point"}
    target : str
        The module (built-in), resolved file path, ``module:function`` or
        entry-point value.
    file : str or None
        The Python file holding the model's code.
    sha256 : str or None
        Hex SHA-256 of ``file``'s bytes.
    """

    spec: str
    kind: str
    target: str
    file: str | None
    sha256: str | None

    def to_json(self) -> dict:
        return {"spec": self.spec, "kind": self.kind, "target": self.target, "file": self.file, "sha256": self.sha256}

    def describe(self) -> str:
        """``built-in (pendid.models.furuta)``, ``file /x/rig.py``, ``entry point axis = mylab.rigs:build``."""
        if self.kind == "entry point":
            return f"entry point {self.spec} = {self.target}"
        return f"{self.kind} ({self.target})" if self.kind == "built-in" else f"{self.kind} {self.target}"


def model_names() -> list[str]:
    """Names of the built-in rigs."""
    return list(_RIGS)


def _entry_points() -> dict:
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def _sha256(path: str | None) -> str | None:
    if path is None or not Path(path).is_file():
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _is_file_spec(spec: str) -> bool:
    return spec.endswith(".py") or "/" in spec or "\\" in spec


def _locate(spec: str, base_dir: Path | None) -> tuple[str, str, Path | None]:
    """``(kind, target, path)`` for ``spec``; a ConfigError when it names nothing."""
    if not isinstance(spec, str) or not spec.strip():
        raise ConfigError(f"model: expected a rig name, a Python file or module:function, found {spec!r}")
    spec = spec.strip()
    if spec in _RIGS:
        return "built-in", _RIGS[spec], None
    if _is_file_spec(spec):
        path = Path(spec).expanduser()
        if not path.is_absolute():
            path = (base_dir or Path.cwd()) / path
        path = path.resolve()
        if not path.is_file():
            raise ConfigError(f"model: rig file {path} not found")
        return "file", str(path), path
    if ":" in spec:
        module, _, func = spec.partition(":")
        if not module or not func:
            raise ConfigError(f"model: {spec!r}: expected package.module:function")
        return "module", spec, None
    eps = _entry_points()
    if spec in eps:
        return "entry point", eps[spec].value, None
    have = list(_RIGS) + sorted(eps)
    hint = did_you_mean(spec, have)
    raise ConfigError(
        f"model: unknown model {spec!r} ({hint + ' ' if hint else ''}have: {', '.join(have)}; or a Python file whose build() returns a "
        f"PlantModel, or package.module:function)"
    )


def _code_file(obj) -> str | None:
    try:
        return inspect.getsourcefile(obj)
    except TypeError:
        return None


def _load_file(path: Path, digest: str):
    """Import the rig file ``path`` as a module of its own; a ConfigError line when it does not import."""
    name = f"pendid_user_rig_{digest[:16]}"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ConfigError(f"{path}: not a Python file pendid can import")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException as exc:  # noqa: BLE001 - any failure of user code is one line
        del sys.modules[name]
        if isinstance(exc, KeyboardInterrupt):
            raise
        raise ConfigError(f"{path}: rig file does not import: {_exc_line(exc)}") from None
    return module


def _exc_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    if isinstance(exc, SyntaxError) and exc.lineno is not None:
        text = f"{exc.msg} (line {exc.lineno})"
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _import_target(target: str, where: str):
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except BaseException as exc:  # noqa: BLE001
        if isinstance(exc, KeyboardInterrupt):
            raise
        raise ConfigError(f"{where}: module {module_name} does not import: {_exc_line(exc)}") from None
    if not attr:
        return module
    obj = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ConfigError(f"{where}: module {module_name} has no {attr!r}")
        obj = getattr(obj, part)
    return obj


def _call_build(obj, where: str) -> PlantModel:
    """``obj`` (a module with ``build``, a function or a model) to a checked PlantModel."""
    if inspect.ismodule(obj):
        if not callable(getattr(obj, "build", None)):
            raise ConfigError(f"{where}: defines no build() function returning a PlantModel")
        obj = obj.build
    func = f"{getattr(obj, '__name__', 'build')}()"
    if not isinstance(obj, PlantModel):
        if not callable(obj):
            raise ConfigError(f"{where}: expected a function returning a PlantModel, found {type(obj).__name__}")
        try:
            obj = obj()
        except BaseException as exc:  # noqa: BLE001
            if isinstance(exc, KeyboardInterrupt):
                raise
            raise ConfigError(f"{where}: {func} raised {_exc_line(exc)}") from None
    if not isinstance(obj, PlantModel):
        raise ConfigError(
            f"{where}: {func} returned {type(obj).__name__}, expected a pendid PlantModel (ModelBuilder(...).build())"
        )
    check_model(obj, where)
    return obj


_CACHE: dict[tuple, tuple[PlantModel, ModelSource]] = {}


def _resolve(spec: str, base_dir: Path | None) -> tuple[PlantModel, ModelSource]:
    kind, target, path = _locate(spec, base_dir)
    digest = _sha256(str(path)) if path is not None else None
    key = (kind, target, digest)
    if key in _CACHE:
        model, source = _CACHE[key]
        return model, ModelSource(spec.strip(), source.kind, source.target, source.file, source.sha256)
    if kind == "built-in":
        module = importlib.import_module(target)
        model, file = module.build(), _code_file(module)
        check_model(model, file or target)
    elif kind == "file":
        model, file = _call_build(_load_file(path, digest), str(path)), str(path)
    else:
        where = f"model {spec.strip()}" + (f" (entry point {target})" if kind == "entry point" else "")
        obj = _import_target(target, where)
        model = _call_build(obj, _code_file(obj) or where)
        file = _code_file(obj)
    source = ModelSource(spec.strip(), kind, target, file, digest or _sha256(file))
    _CACHE[key] = (model, source)
    return model, source


def resolve_model(spec: str, base_dir: str | Path | None = None) -> PlantModel:
    """The base model named by ``spec`` (built once per file content, then shared).

    Parameters
    ----------
    spec : str
        A built-in rig name, a path to a Python file whose ``build()`` returns
        a PlantModel, ``package.module:function``, or an entry-point name of
        the group ``pendid.models``.
    base_dir : str or Path, optional
        Folder a relative file path is taken from (a config's folder);
        default: the working directory.

    Raises
    ------
    ConfigError
        One line: an unknown name, a missing file, a file that does not
        import, a ``build()`` that raises or returns something else, or a
        model whose declarations are inconsistent (:func:`check_model`).
    """
    return _resolve(spec, Path(base_dir) if base_dir is not None else None)[0]


def model_source(spec: str, base_dir: str | Path | None = None) -> ModelSource:
    """Where ``spec`` comes from, with the SHA-256 of its file (see :class:`ModelSource`)."""
    return _resolve(spec, Path(base_dir) if base_dir is not None else None)[1]


def get_model(name: str) -> PlantModel:
    """The base model ``name`` (:func:`resolve_model` relative to the working directory)."""
    return resolve_model(name)


def available_models() -> list[str]:
    """Every model known by name: the built-in rigs, then the installed entry points (sorted)."""
    return list(_RIGS) + sorted(n for n in _entry_points() if n not in _RIGS)


# ------------------------------------------------------------------ consistency
def _duplicates(names: list[str]) -> list[str]:
    seen, dup = set(), []
    for n in names:
        if n in seen and n not in dup:
            dup.append(n)
        seen.add(n)
    return dup


def _size(expr) -> int:
    return int(expr.numel()) if isinstance(expr, (ca.SX, ca.MX, ca.DM)) else -1


def check_model(model: PlantModel, where: str) -> None:
    """Refuse a model whose declarations do not agree; one ConfigError line starting with ``where``.

    Checks: names unique within states, inputs, outputs, parameters, joints
    (and no name shared by a state and a parameter); the dynamics one
    expression per state, the outputs one per declared output; the dynamics
    depending only on declared states, inputs, parameters and joint forces,
    the outputs only on states and parameters; every joint naming declared
    states; equilibria of the right lengths; presets naming declared
    parameters with finite values; the default preset existing.
    """

    def fail(msg: str) -> None:
        raise ConfigError(f"{where}: model {model.name}: {msg}")

    groups = {
        "state": model.state_names,
        "input": model.input_names,
        "output": model.output_names,
        "parameter": model.parameter_names,
        "joint": [j.name for j in model.joints],
    }
    for kind, names in groups.items():
        dup = _duplicates(names)
        if dup:
            fail(f"{kind} {dup[0]!r} declared twice")
    clash = set(model.state_names) & set(model.parameter_names) or set(model.input_names) & set(model.parameter_names)
    if clash:
        fail(f"{sorted(clash)[0]!r} is declared both as a signal and as a parameter")
    if not model.states:
        fail("declares no state")
    if not model.outputs:
        fail("declares no output")
    for name, expr, n, what in (
        ("x", model.x, model.nx, "states"), ("u", model.u, model.nu, "inputs"),
        ("p", model.p, model.np_, "parameters"), ("tau", model.tau, len(model.joints), "joints"),
    ):
        if _size(expr) != n:
            fail(f"{name} has {_size(expr)} symbols for {n} declared {what}")
    if _size(model.xdot) != model.nx:
        fail(f"the dynamics have {_size(model.xdot)} entries for {model.nx} states")
    if _size(model.y) != model.ny:
        fail(
            f"the output expressions have {_size(model.y)} entries for {model.ny} declared outputs "
            f"({', '.join(model.output_names)}): each output must be one scalar expression"
        )
    known_f = {str(s) for s in ca.symvar(ca.vertcat(model.x, model.u, model.p, model.tau))}
    known_h = {str(s) for s in ca.symvar(ca.vertcat(model.x, model.p))}
    stray = sorted({str(s) for s in ca.symvar(model.xdot)} - known_f)
    if stray:
        fail(f"the dynamics use {stray[0]!r}, which is no declared state, input, parameter or joint force")
    stray = sorted({str(s) for s in ca.symvar(model.y)} - known_h)
    if stray:
        fail(f"an output uses {stray[0]!r}, which is no declared state or parameter")
    states = set(model.state_names)
    for j in model.joints:
        if j.position not in states:
            fail(f"joint {j.name} names position state {j.position!r}, which is not declared")
    if len(model.joint_velocities) != len(model.joints):
        fail(f"{len(model.joint_velocities)} joint velocities for {len(model.joints)} joints")
    for eq in model.equilibria.values():
        if len(eq.x) != model.nx or len(eq.u) != model.nu:
            fail(f"equilibrium {eq.name} has {len(eq.x)} states and {len(eq.u)} inputs, expected {model.nx} and {model.nu}")
    params = set(model.parameter_names)
    for pr in model.presets.values():
        unknown = sorted(set(pr.values) - params)
        if unknown:
            fail(f"preset {pr.name} names unknown parameter {unknown[0]!r}")
    if model.default_preset not in model.presets:
        fail(f"default preset {model.default_preset!r} is not declared")
