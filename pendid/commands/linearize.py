"""``pendid linearize MODEL --at EQUILIBRIUM``: A, B, C, D, eigenvalues, and an LQR or pole-placement gain.

The parameter values are those of every command (:mod:`pendid.parameters`):
the preset, then ``--params result.json``, then each ``--set NAME=VALUE``
(later wins).  With ``--dt`` the zero-order-hold discretisation
(:meth:`pendid.linear.LinearModel.discretize`) is printed too, the LQR is the
discrete one (:func:`pendid.linear.lqr` with ``dt``) and ``--poles`` are
closed-loop poles of the discrete model (``z``-plane, stable inside the unit
circle), as ``place(Ad, Bd, p)`` in other tools.

``--lqr-q`` and ``--poles`` ask for two different gains and are refused
together (the parser's one line, exit 2); ``--lqr-r`` without ``--lqr-q``
is refused too.
"""

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path
from typing import Sequence

import numpy as np

from pendid.errors import ConfigError, have

__all__ = ["run", "parse_set", "linearization"]

log = logging.getLogger(__name__)


def parse_set(items: Sequence[str], model) -> dict[str, float]:
    """``{name: value}`` from ``--set NAME=VALUE`` options, checked against the model's parameters.

    Parameters
    ----------
    items : sequence of str
        ``NAME=VALUE`` texts, in the order given (a name given twice: the last wins).
    model : PlantModel

    Raises
    ------
    ConfigError
        One line naming the option: not ``NAME=VALUE``, an unknown name (with
        "did you mean"), a value that is not a finite number, or one outside the
        parameter's bounds (``pendid models`` lists them).
    """
    out: dict[str, float] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ConfigError(f"--set {item}: expected NAME=VALUE, e.g. --set Kd1=0")
        if name not in model.parameter_names:
            raise ConfigError(f"--set {item}: model {model.name} has no parameter {name!r} "
                              f"{have(name, model.parameter_names)}")
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise ConfigError(f"--set {item}: expected a finite number for {name}, found {text.strip()!r}")
        q = model.parameter(name)
        if not q.lower <= value <= q.upper:
            raise ConfigError(f"--set {item}: expected {name} within [{q.lower:g}, {q.upper:g}] {q.unit}, "
                              f"found {value:g}")
        out[name] = value
    return out


def linearization(args: argparse.Namespace) -> dict:
    """The JSON object ``pendid linearize`` prints (see the README): matrices, eigenvalues, and ``K`` when asked."""
    from pendid.linear import linearize, lqr, place_poles
    from pendid.models import model_source, resolve_model
    from pendid.parameters import result_values

    if args.lqr_r is not None and args.lqr_q is None:
        raise ConfigError("--lqr-r: needs --lqr-q (the LQR state weights)")
    model = resolve_model(args.model)
    values = result_values(Path(args.params), model, key="--params") if args.params else {}
    changed = parse_set(args.set or [], model)
    values.update(changed)
    p = model.parameter_vector(args.preset, values)
    log.info("linearising %s at %s", model.name, args.at)
    lin = linearize(model, p, at=args.at)
    out = lin.to_json()
    out.update({"model": model.name, "preset": args.preset or model.default_preset, "equilibrium": args.at,
                "parameters_from": str(Path(args.params).resolve()) if args.params else None,
                "set": changed,
                "parameters": dict(zip(model.parameter_names, map(float, p))),
                "states": model.state_names, "inputs": model.input_names, "outputs": model.output_names,
                "model_source": model_source(args.model).to_json()})
    A, B = lin.A, lin.B
    if args.dt is not None:
        A, B = lin.discretize(args.dt)
        out.update({"dt": float(args.dt), "Ad": A.tolist(), "Bd": B.tolist(),
                    "discrete_eigenvalues": _pairs(np.linalg.eigvals(A))})
    K = None
    if args.lqr_q is not None:
        log.info("designing the %s LQR gain", "discrete" if args.dt else "continuous")
        K = lqr(lin, args.lqr_q, args.lqr_r if args.lqr_r is not None else [1.0], dt=args.dt)
    elif args.poles is not None:
        log.info("placing the poles of the %s model", "discrete" if args.dt else "continuous")
        K = place_poles(lin if args.dt is None else _discrete(lin, A, B), args.poles)
    if K is not None:
        out["K"] = K.tolist()
        out["closed_loop_eigenvalues"] = _pairs(np.linalg.eigvals(A - B @ K))
    return out


def _discrete(lin, Ad: np.ndarray, Bd: np.ndarray):
    """``lin`` with ``Ad``, ``Bd`` in place of ``A``, ``B`` (for pole placement on the discrete model)."""
    from dataclasses import replace

    return replace(lin, A=Ad, B=Bd)


def _pairs(eig: np.ndarray) -> list[list[float]]:
    eig = sorted(eig, key=lambda z: (round(z.real, 9), round(z.imag, 9)))
    return [[float(z.real), float(z.imag)] for z in eig]


def _complex_text(pairs: list[list[float]]) -> str:
    return ", ".join(f"{re:.5g}{im:+.5g}j" if abs(im) > 1e-12 else f"{re:.5g}" for re, im in pairs)


def run(args: argparse.Namespace) -> int:
    """``pendid linearize``: the linearisation as text, or as one JSON object with ``--json``."""
    import json

    out = linearization(args)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    np.set_printoptions(precision=5, suppress=True, linewidth=120)
    changed = ", ".join(f"{k}={v:g}" for k, v in out["set"].items())
    print(f"{out['model']} ({out['preset']}{'; ' + changed if changed else ''}) linearised at {args.at}: "
          f"x = [{', '.join(out['states'])}]")
    for key in ("A", "B", "C", "D"):
        print(f"{key} =\n{np.array(out[key])}")
    print("eigenvalues:", _complex_text(out["eigenvalues"]))
    if args.dt is not None:
        print(f"zero-order hold at dt = {args.dt:g} s:")
        for key in ("Ad", "Bd"):
            print(f"{key} =\n{np.array(out[key])}")
        print("discrete eigenvalues:", _complex_text(out["discrete_eigenvalues"]))
    if "K" in out:
        print(f"K = {np.array(out['K'])}")
        print("closed-loop eigenvalues" + (" (z-plane)" if args.dt is not None else "") + ":",
              _complex_text(out["closed_loop_eigenvalues"]))
    return 0
