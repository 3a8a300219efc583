"""The ``pendid`` command line.

Every command is one subcommand; bad input (config keys, data columns,
bounds, an existing output directory) is reported as one line on stderr with
exit code 2 and no traceback.  SIGTERM unwinds like Ctrl-C: the temporary
result directory is removed, one line is printed, the exit code is 143.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np

from pendid._version import __version__
from pendid.errors import PendidError

__all__ = ["main", "build_parser", "Terminated"]


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, found {text!r}") from None


def _complexes(text: str) -> list[complex]:
    try:
        return [complex(v.replace(" ", "").replace("i", "j")) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers (a+bj allowed), found {text!r}") from None


# ------------------------------------------------------------------ commands
def cmd_models(args: argparse.Namespace) -> int:
    from pendid.models import available_models, model_source, resolve_model

    specs = args.models or available_models()
    models = [(resolve_model(spec), model_source(spec)) for spec in specs]
    if args.json:
        print(json.dumps([{**m.describe(), "source": src.to_json()} for m, src in models], indent=2))
        return 0
    for m, src in models:
        print(f"{m.name}: {m.description}")
        print(f"  source:     {src.describe()}")
        print(f"  states:     {', '.join(f'{s.name} [{s.unit}]' for s in m.states)}")
        print(f"  inputs:     {', '.join(f'{s.name} [{s.unit}]' for s in m.inputs)}")
        print(f"  outputs:    {', '.join(f'{s.name} [{s.unit}]' for s in m.outputs)}")
        print(f"  joints:     {', '.join(j.name for j in m.joints)}")
        print(f"  equilibria: {', '.join(m.equilibria)}")
        print(f"  presets:    {', '.join(m.presets)} (default {m.default_preset})")
        print("  parameters:")
        for q in m.parameters:
            print(f"    {q.name:<12} {q.nominal:<12.6g} [{q.lower:g}, {q.upper:g}] {q.unit:<10} {q.source}")
        print()
    return 0


def cmd_linearize(args: argparse.Namespace) -> int:
    from pendid.linear import linearize, lqr, place_poles
    from pendid.models import model_source, resolve_model

    from pendid.parameters import result_values

    model = resolve_model(args.model)
    p = model.parameter_vector(args.preset, result_values(args.params, model, key="--params") if args.params else None)
    lin = linearize(model, p, at=args.at)
    out = lin.to_json()
    out.update({"model": model.name, "preset": args.preset or model.default_preset, "equilibrium": args.at,
                "parameters_from": str(Path(args.params).resolve()) if args.params else None,
                "states": model.state_names, "inputs": model.input_names, "outputs": model.output_names,
                "model_source": model_source(args.model).to_json()})
    K = None
    if args.lqr_q is not None:
        K = lqr(lin, args.lqr_q, args.lqr_r)
    elif args.poles is not None:
        K = place_poles(lin, args.poles)
    if K is not None:
        out["K"] = K.tolist()
        out["closed_loop_eigenvalues"] = [
            [float(z.real), float(z.imag)] for z in np.linalg.eigvals(lin.A - lin.B @ K)
        ]
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    np.set_printoptions(precision=5, suppress=True, linewidth=120)
    print(f"{model.name} ({out['preset']}) linearised at {args.at}: x = [{', '.join(model.state_names)}]")
    for key in ("A", "B", "C", "D"):
        print(f"{key} =\n{np.array(out[key])}")
    print("eigenvalues:", ", ".join(f"{re:.5g}{im:+.5g}j" if im else f"{re:.5g}" for re, im in out["eigenvalues"]))
    if K is not None:
        print(f"K = {np.array(out['K'])}")
        print("closed-loop eigenvalues:", ", ".join(
            f"{re:.5g}{im:+.5g}j" if abs(im) > 1e-12 else f"{re:.5g}" for re, im in out["closed_loop_eigenvalues"]))
    return 0


def _lazy(module: str, func: str) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        import importlib

        return getattr(importlib.import_module(module), func)(args)

    return run


# ------------------------------------------------------------------- parser
PARAMS_HELP = "result.json of `pendid identify` whose parameter values replace the preset's"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pendid",
        description="Turn recorded runs of pendulum rigs into validated physical models.",
    )
    parser.add_argument("--version", action="version", version=f"pendid {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("models", help="list the rigs, their presets, signals and parameters")
    p.add_argument("models", nargs="*", metavar="MODEL",
                   help="rig names, Python files or module:function to describe (default: every built-in and "
                        "entry-point rig)")
    p.add_argument("--json", action="store_true", help="print one JSON array")
    p.set_defaults(func=cmd_models)

    p = sub.add_parser("linearize", help="A, B, C, D at an equilibrium, eigenvalues, LQR or pole placement gain")
    p.add_argument("model", help="model name (see `pendid models`), Python file or package.module:function")
    p.add_argument("--preset", help="parameter preset (default: the model's default)")
    p.add_argument("--params", metavar="RESULT_JSON", help=PARAMS_HELP)
    p.add_argument("--at", required=True, help="equilibrium name (e.g. down, upright)")
    p.add_argument("--lqr-q", type=_floats, help="LQR state weights Q1,Q2,... (diagonal)")
    p.add_argument("--lqr-r", type=_floats, default=[1.0], help="LQR input weight(s) R (default 1)")
    p.add_argument("--poles", type=_complexes, help="closed-loop poles P1,P2,... for pole placement")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_linearize)

    def with_config(name: str, help_text: str, func) -> argparse.ArgumentParser:
        q = sub.add_parser(name, help=help_text)
        q.add_argument("config", help="YAML experiment config")
        q.add_argument("--out", required=True, help="output directory (must not exist unless --overwrite)")
        q.add_argument("--overwrite", action="store_true", help="replace an existing output directory")
        if name != "identify":
            q.add_argument("--params", metavar="RESULT_JSON",
                           help=PARAMS_HELP + " (replaces the config's parameters_from)")
        q.set_defaults(func=func)
        return q

    with_config("simulate", "simulate every run of a config and plot measured against simulated",
                _lazy("pendid.commands.simulate", "run"))
    with_config("identify", "fit the free parameters by the simulation error method",
                _lazy("pendid.commands.identify", "run"))
    with_config("record", "record virtual-lab runs from a rig's true plant",
                _lazy("pendid.commands.record", "run"))
    with_config("diagnose", "name what the model gets wrong, extend it, measure the gain",
                _lazy("pendid.commands.diagnose", "run"))
    with_config("estimate", "extended Kalman filter over recorded runs",
                _lazy("pendid.commands.estimate", "run"))
    with_config("swingup", "NMPC swing-up in closed loop on the virtual lab's plant",
                _lazy("pendid.commands.swingup", "run"))

    p = sub.add_parser("report", help="re-render report.md/html of a result directory from its result.json")
    p.add_argument("dir", help="result directory written by `pendid identify`")
    p.set_defaults(func=_lazy("pendid.commands.identify", "rerender"))
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program runs so it unwinds (and cleans up) like Ctrl-C."""


def _on_sigterm(signum, frame) -> None:
    raise Terminated()


@contextlib.contextmanager
def _sigterm_unwinds() -> Iterator[None]:
    """While the block runs, SIGTERM raises :class:`Terminated` (main thread only; others keep theirs)."""
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except (ValueError, OSError):  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        with _sigterm_unwinds():
            return int(args.func(args) or 0)
    except PendidError as exc:
        # one line whatever the message quotes (a key or a name from a file may hold a line break)
        text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(exc))
        print(f"pendid {args.command}: error: {text}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.startswith("pendid.commands"):
            print(f"pendid {args.command}: error: this command is not available in pendid {__version__}", file=sys.stderr)
            return 2
        raise
    except Terminated:
        print(f"pendid {args.command}: terminated (SIGTERM); no result written", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print(f"pendid {args.command}: interrupted; no result written", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
