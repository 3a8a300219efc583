"""The ``pendid`` command line.

Every command is one subcommand; bad input (config keys, data columns,
bounds, an existing output directory, a wrong option) is reported as one line
on stderr with exit code 2 and no traceback.  SIGTERM unwinds like Ctrl-C: the
temporary result directory is removed, one line is printed, the exit code is
143.  A closed standard output (``pendid models --json | head``) ends the
command quietly with exit code 141 (128 + SIGPIPE, what a shell reports for
a tool killed by the closed pipe, e.g. ``cat``).

Every command takes ``-q`` (only errors: nothing on standard output) and
``-v`` (each phase, with the seconds since start, on standard output, or on
standard error beside ``--json``: loading the modules, reading the config and
the runs, compiling, each figure, the result complete).
The progress of long work (:mod:`pendid.progress`: building and compiling,
fitting, figures, diagnosis candidates, swing-up steps) goes to standard
error: bars on a terminal, plain lines elsewhere (every step of it with
``-v``, nothing with ``-q``).
A command that writes a result directory says what it starts before it loads
its modules.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import re
import signal
import sys
import time
from typing import Callable, Iterator, Sequence

from pendid._version import __version__
from pendid.config_check import SECTIONS as CONFIG_SECTIONS
from pendid.errors import PendidError, did_you_mean

__all__ = ["main", "build_parser", "Parser", "Terminated"]

log = logging.getLogger("pendid.cli")


#: options whose value is a comma-separated list of numbers: ``--poles -5,-6`` is read as ``--poles=-5,-6``
NUMBER_LIST_OPTIONS = ("--poles", "--lqr-q", "--lqr-r")
_NEGATIVE_LIST = re.compile(r"^-[0-9.]")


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
        print(f"  equilibria: {_equilibria_text(m)}")
        print(f"  presets:    {', '.join(m.presets)} (default {m.default_preset})")
        print("  parameters:")
        for q in m.parameters:
            print(f"    {q.name:<12} {q.nominal:<12.6g} [{q.lower:g}, {q.upper:g}] {q.unit:<10} {q.source}")
        print()
    return 0


def _equilibria_text(model) -> str:
    """Each equilibrium with its angles, which say the rig's angle convention (``upright (alpha = 0 rad)``)."""
    angles = [i for i, s in enumerate(model.states) if s.unit == "rad"]
    parts = []
    for name, eq in model.equilibria.items():
        values = ", ".join(f"{model.states[i].name} = {eq.x[i]:.4g} rad" for i in angles if i < len(eq.x))
        parts.append(f"{name} ({values})" if values else name)
    return ", ".join(parts)


def _lazy(module: str, func: str) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        import importlib

        log.info("loading %s", module)
        command = getattr(importlib.import_module(module), func)
        log.info("running")
        code = command(args)
        log.info("done")
        return code

    return run


# ------------------------------------------------------------------- parser
#: the example that ends each command's --help
EXAMPLES = {
    "models": """example:
  pendid models furuta
  pendid models --json
""",
    "simulate": """example:
  pendid simulate configs/identify_furuta_srv02.yaml --out results/sim --params results/furuta/result.json
""",
    "identify": """examples:
  pendid identify configs/identify_furuta_srv02.yaml --out results/furuta
  pendid identify configs/identify_cart_pendulum.yaml --out results/cart --fail-under 85 \\
      --summary results/cart.md --junit results/cart.xml
""",
    "record": """example:
  pendid record configs/record_furuta_srv02.yaml --out datasets/furuta_srv02_new
""",
    "diagnose": """example:
  pendid diagnose configs/diagnose_furuta_srv02.yaml --out results/diagnose_furuta
""",
    "estimate": """example:
  pendid estimate configs/estimate_qube_servo2.yaml --out results/estimate_qube
""",
    "swingup": """example:
  pendid swingup configs/swingup_furuta_srv02.yaml --out results/swingup_furuta
""",
    "report": """example:
  pendid report results/furuta
""",
    "compare": """examples:
  pendid compare results/monday results/tuesday
  pendid compare results/monday results/tuesday --fail-drift 1 --out results/monday_vs_tuesday
""",
    "check": """examples:
  pendid check configs/identify_furuta_srv02.yaml
  pendid check configs/*.yaml
""",
    "schema": """examples:
  pendid schema > pendid-config.schema.json
  pendid schema checks
""",
}

PARAMS_HELP = "result.json of `pendid identify` whose parameter values replace the preset's"
EXAMPLES["linearize"] = """examples:
  pendid linearize furuta --preset srv02_seed003 --at upright --lqr-q 0.01,1,1,1 --lqr-r 100
  pendid linearize furuta --at upright --poles -3,-23,-4,-6 --json
  pendid linearize double_pendulum_cart --at upright --set Kd1=0 --set Kd2=0 --set Kdm=0
  pendid linearize furuta --params results/furuta/result.json --at upright --dt 0.002 --lqr-q 1,1,1,1
"""


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line on stderr (exit 2), like every other pendid error."""

    def error(self, message: str):  # noqa: D102 - argparse's hook
        hint = self._did_you_mean(message)
        self.exit(2, f"{self.prog}: error: {message}{'; ' + hint if hint else ''} (see {self.prog} --help)\n")

    def _did_you_mean(self, message: str) -> str:
        """"did you mean" for a mistyped command or option (argparse's own message names it)."""
        choice = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if choice:
            return did_you_mean(choice.group(1), re.findall(r"'([^']*)'", choice.group(2)))
        unknown = re.match(r"unrecognized arguments: (--?[^\s=]+)", message)
        if unknown:
            parsers = [self] + [c for a in self._actions if isinstance(a, argparse._SubParsersAction)
                                for c in a.choices.values()]
            options = {o for parser in parsers for a in parser._actions for o in a.option_strings}
            return did_you_mean(unknown.group(1), sorted(options))
        return ""


def _verbosity() -> argparse.ArgumentParser:
    """``-q`` / ``-v``, shared by every command."""
    common = argparse.ArgumentParser(add_help=False)
    group = common.add_mutually_exclusive_group()
    group.add_argument("-q", "--quiet", action="store_true", help="print only errors (nothing on standard output)")
    group.add_argument("-v", "--verbose", action="store_true",
                       help="print each phase with the seconds since start (loading, compiling, fitting, writing)")
    return common


def _check_report_options(q: argparse.ArgumentParser) -> None:
    """``--summary`` and ``--junit``: where a command that checks writes its report."""
    q.add_argument("--summary", metavar="FILE",
                   help="write a Markdown summary of the checks (also appended to $GITHUB_STEP_SUMMARY when set)")
    q.add_argument("--junit", metavar="FILE", help="write a JUnit XML report, one testcase per check")


#: adds one subcommand: ``add(name, help_text)`` -> its parser (``-q``/``-v``, --help ending with its example)
_AddCommand = Callable[[str, str], argparse.ArgumentParser]


def build_parser() -> argparse.ArgumentParser:
    """The ``pendid`` parser: ``--version`` and one subcommand per command, in the order --help lists them."""
    parser = Parser(
        prog="pendid",
        description="Turn recorded runs of pendulum rigs into validated physical models.",
    )
    parser.add_argument("--version", action="version", version=f"pendid {__version__}")
    add = _subcommand_adder(parser.add_subparsers(dest="command", metavar="COMMAND"))
    _add_model_commands(add)
    _add_config_commands(add)
    _add_result_commands(add)
    _add_config_tools(add)
    return parser


def _subcommand_adder(sub: argparse._SubParsersAction) -> _AddCommand:
    """``add(name, help_text)`` for ``sub``: every subcommand shares one ``-q``/``-v`` and ends its --help with
    its example (:data:`EXAMPLES`)."""
    common = [_verbosity()]

    def add(name: str, help_text: str) -> argparse.ArgumentParser:
        """A subcommand whose --help ends with its example (EXAMPLES)."""
        return sub.add_parser(name, help=help_text, parents=common, epilog=EXAMPLES[name],
                              formatter_class=argparse.RawDescriptionHelpFormatter)

    return add


def _add_model_commands(add: _AddCommand) -> None:
    """``models`` and ``linearize``: the commands that take a rig, not a config."""
    p = add("models", "list the rigs, their presets, signals and parameters")
    p.add_argument("models", nargs="*", metavar="MODEL",
                   help="rig names, Python files or module:function to describe (default: every built-in and "
                        "entry-point rig)")
    p.add_argument("--json", action="store_true", help="print one JSON array")
    p.set_defaults(func=cmd_models)

    p = add("linearize", "A, B, C, D at an equilibrium, eigenvalues, LQR or pole placement gain")
    p.add_argument("model", help="model name (see `pendid models`), Python file or package.module:function")
    p.add_argument("--preset", help="parameter preset (default: the model's default)")
    p.add_argument("--params", metavar="RESULT_JSON", help=PARAMS_HELP)
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="a parameter value over the preset and --params (repeatable; within the bounds "
                        "`pendid models` lists), e.g. --set Kd1=0")
    p.add_argument("--at", required=True, help="equilibrium name (e.g. down, upright)")
    p.add_argument("--dt", type=float, metavar="SECONDS",
                   help="sampling period: also print the zero-order-hold model Ad, Bd; the LQR is the discrete "
                        "one and --poles are z-plane poles of the discrete closed loop")
    gain = p.add_mutually_exclusive_group()
    gain.add_argument("--lqr-q", type=_floats, help="LQR state weights Q1,Q2,... (diagonal)")
    gain.add_argument("--poles", type=_complexes, help="closed-loop poles P1,P2,... for pole placement (a+bj allowed)")
    p.add_argument("--lqr-r", type=_floats, help="LQR input weight(s) R (default 1; needs --lqr-q)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_lazy("pendid.commands.linearize", "run"))


def _add_config_command(add: _AddCommand, name: str, help_text: str, func) -> argparse.ArgumentParser:
    """A command that runs a YAML config into a result directory: ``config``, ``--out``, ``--overwrite``,
    ``--params`` (not ``identify``), ``--no-figures`` (not ``record``), ``--no-animation`` (``swingup``)."""
    q = add(name, help_text)
    q.add_argument("config", help="YAML experiment config")
    q.add_argument("--out", required=True, help="output directory (must not exist unless --overwrite)")
    q.add_argument("--overwrite", action="store_true", help="replace an existing output directory")
    if name != "identify":
        q.add_argument("--params", metavar="RESULT_JSON",
                       help=PARAMS_HELP + " (replaces the config's parameters_from)")
    if name != "record":
        q.add_argument("--no-figures", action="store_true",
                       help="draw no figures (the results and reports are written all the same and say so)")
    if name == "swingup":
        q.add_argument("--no-animation", action="store_true", help="draw no GIF animations (the other figures are)")
    q.set_defaults(func=func, announce=True)
    return q


def _add_config_commands(add: _AddCommand) -> None:
    """``simulate``, ``identify``, ``record``, ``diagnose``, ``estimate``, ``swingup``, with their own options."""
    _add_config_command(add, "simulate", "simulate every run of a config and plot measured against simulated",
                        _lazy("pendid.commands.simulate", "run"))
    q = _add_config_command(add, "identify", "fit the free parameters by the simulation error method",
                            _lazy("pendid.commands.identify", "run"))
    q.add_argument("--workers", type=int, metavar="N",
                   help="worker processes for identify.starts, identify.bootstrap and the refits of identify.fleet "
                        "(default: identify.executor.workers, 1)")
    q.add_argument("--scheduler", metavar="ADDRESS",
                   help="run those fits on a Dask scheduler (tcp://host:8786, or 'local'); needs pendid[dask]")
    q.add_argument("--fail-under", type=float, metavar="PERCENT",
                   help="exit 1 when the fit of an output on a validation run is below PERCENT "
                        "(replaces the config's checks.min_fit)")
    _check_report_options(q)
    _add_config_command(add, "record", "record virtual-lab runs from a rig's true plant",
                        _lazy("pendid.commands.record", "run"))
    q = _add_config_command(add, "diagnose", "name what the model gets wrong, extend it, measure the gain",
                            _lazy("pendid.commands.diagnose", "run"))
    q.add_argument("--workers", type=int, metavar="N",
                   help="worker processes for the candidate refits (default: identify.executor.workers, 1)")
    q.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the candidate refits on a Dask scheduler (tcp://host:8786, or 'local'); needs pendid[dask]")
    _add_config_command(add, "estimate", "extended Kalman filter over recorded runs",
                        _lazy("pendid.commands.estimate", "run"))
    _add_config_command(add, "swingup", "NMPC swing-up in closed loop on the virtual lab's plant",
                        _lazy("pendid.commands.swingup", "run"))


def _add_result_commands(add: _AddCommand) -> None:
    """``report`` and ``compare``: the commands that read result directories."""
    p = add("report", "re-render report.md/html of a result directory from its result.json")
    p.add_argument("dir", help="result directory written by `pendid identify`")
    p.set_defaults(func=_lazy("pendid.commands.identify", "rerender"))

    p = add("compare", "two identification results side by side: parameter drift, fit change, figures")
    p.add_argument("dir_a", metavar="DIR_A", help="the earlier result directory (or its result.json)")
    p.add_argument("dir_b", metavar="DIR_B", help="the later result directory (or its result.json)")
    p.add_argument("--fail-drift", type=float, metavar="K",
                   help="exit 1 when a parameter moved by more than K of the two 95 %% intervals")
    p.add_argument("--parameters", type=lambda t: [n.strip() for n in t.split(",") if n.strip()],
                   metavar="NAMES", help="the parameters --fail-drift checks, comma-separated (default: the free "
                   "parameters with a finite interval in both)")
    p.add_argument("--out", help="write compare.json and figures of B's runs simulated with A's and B's parameters")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out, --summary or --junit")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    _check_report_options(p)
    p.set_defaults(func=_lazy("pendid.commands.compare", "run"))


def _add_config_tools(add: _AddCommand) -> None:
    """``check`` and ``schema``: the commands about config files that run nothing."""
    p = add("check", "validate configs and their run files without running anything")
    p.add_argument("configs", nargs="+", metavar="CONFIG", help="YAML experiment config(s), of any command")
    p.set_defaults(func=_lazy("pendid.commands.check", "run"))

    p = add("schema", "print the JSON schema of the config file or of one section (for editors)")
    p.add_argument("kind", nargs="?", choices=("config",) + CONFIG_SECTIONS, metavar="KIND",
                   help="config (the whole file, default) or a section: " + ", ".join(CONFIG_SECTIONS))
    p.add_argument("--all", action="store_true", help="every schema in one JSON object, kind -> schema")
    p.set_defaults(func=_lazy("pendid.commands.schema", "run"))


def _attach_negative_lists(argv: Sequence[str]) -> list[str]:
    """``--poles -5,-6`` as ``--poles=-5,-6``: argparse takes a value starting with '-' for an option."""
    out: list[str] = []
    argv = list(argv)
    i = 0
    while i < len(argv):
        token = argv[i]
        if token in NUMBER_LIST_OPTIONS and i + 1 < len(argv) and _NEGATIVE_LIST.match(argv[i + 1]):
            out.append(f"{token}={argv[i + 1]}")
            i += 2
            continue
        out.append(token)
        i += 1
    return out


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


class _Elapsed(logging.Formatter):
    """``pendid identify [  3.2 s] compiling ...``: the phase lines of ``-v``."""

    def __init__(self, command: str):
        super().__init__()
        self.command = command
        self.start = time.monotonic()

    def format(self, record: logging.LogRecord) -> str:
        return f"pendid {self.command} [{time.monotonic() - self.start:6.1f} s] {record.getMessage()}"


@contextlib.contextmanager
def _verbosity_of(args: argparse.Namespace) -> Iterator[None]:
    """``-q``: standard output to nowhere; ``-v``: pendid's INFO log lines (the phases) on standard output."""
    logger = logging.getLogger("pendid")
    level, propagate = logger.level, logger.propagate
    handler = None
    stack = contextlib.ExitStack()
    try:
        if getattr(args, "quiet", False):
            logger.setLevel(logging.ERROR)
            with open(os.devnull, "w") as null, contextlib.redirect_stdout(null):
                yield
            return
        from pendid import progress

        stack.enter_context(progress.reporting(progress.Terminal(args.command, verbose=getattr(args, "verbose", False))))
        if getattr(args, "verbose", False):
            # with --json, standard output is the answer: the phases go beside it
            handler = logging.StreamHandler(sys.stderr if getattr(args, "json", False) else sys.stdout)
            handler.setFormatter(_Elapsed(args.command))
            logger.addHandler(handler)
            logger.setLevel(logging.INFO)
            logger.propagate = False
        yield
    finally:
        stack.close()
        if handler is not None:
            logger.removeHandler(handler)
        logger.setLevel(level)
        logger.propagate = propagate


def _announce(args: argparse.Namespace) -> None:
    """The first line of a long command, printed before its modules load (which takes seconds)."""
    if getattr(args, "announce", False):
        print(f"pendid {args.command}: {args.config} -> {args.out}", flush=True)


def _stdout_closed() -> int:
    """Standard output was closed by its reader: point it at /dev/null so nothing more fails; 141."""
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, sys.stdout.fileno())
        os.close(null)
    except (OSError, ValueError, AttributeError):  # stdout without a file descriptor (captured)
        pass
    return 128 + signal.SIGPIPE


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(_attach_negative_lists(sys.argv[1:] if argv is None else argv))
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        with _sigterm_unwinds(), _verbosity_of(args):
            _announce(args)
            code = int(args.func(args) or 0)
            sys.stdout.flush()  # a closed pipe fails here, inside the handlers, not at exit
            return code
    except BrokenPipeError:
        return _stdout_closed()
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
