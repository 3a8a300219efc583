"""Compiling CasADi functions to machine code, once per machine, and calling them without copies.

One helper for every compiled function of pendid: identify's chunk functions
(:mod:`pendid.identify.chunks`) and the Kalman filter's step
(:mod:`pendid.estimate.ekf`).

Compile
-------
:func:`machine_code` generates C for a CasADi function (``CodeGenerator``),
compiles it with the system's C compiler (``$CC`` or ``gcc``) into a shared
library and loads it back (``casadi.external``).  The optimisation level
follows the size of the C file (:func:`optimisation_flag`): ``-O1`` up to
:data:`O1_MAX_LINES` lines, ``-O0`` above (measured on a 2-core machine under
load: the double pendulum's 164 000-line chunk function compiles in 9-17 s at
``-O0``, 4x faster than CasADi's virtual machine, and in 26 s at ``-O1``,
6x; at ``-O2`` it was stopped after 9 minutes; the 9 900-line QUBE
closed-loop chunk compiles in 1.6 s at ``-O0``, 3.6x, 2.4-4.8 s at ``-O1``,
6.5x, and 6.1 s at ``-O2``, no faster than ``-O1``), with ``-mavx`` where
the CPU has it (:func:`target_flags`).  Compiled results are bit-for-bit
those of the virtual machine (no ``-ffast-math``, no FMA; checked on both
functions above).

Compiled libraries are kept in a cache folder (:func:`cache_dir`), keyed by
the SHA-256 of the C source, the flags, the compiler and the CasADi
version: a second process that builds the same function loads it instead
of compiling (safe under concurrent runs: each library is written to a
temporary name and renamed into place), and one that asks for it while
another compiles it waits for that compile rather than running its own
(:func:`pendid.jit_cache.compile_claim`; the cache folder's files are
:mod:`pendid.jit_cache`'s).  ``PENDID_JIT_CACHE`` sets the
folder, ``PENDID_JIT_CACHE=off`` turns the cache off.  When compilation
fails (no compiler) the caller chooses: a note and CasADi's virtual machine
(identify: JIT is an optimisation), or a :class:`~pendid.errors.ConfigError`
(the filter: JIT was asked for in the config).

Compile when it pays
--------------------
:class:`OnDemand` calls a function in CasADi's virtual machine and compiles
it once the samples it has evaluated would have paid for a compile (a
rent-or-buy rule: never worse than twice the better of the two choices made
in hindsight).  The price is :func:`price_samples`: the compile's estimated
time from the C file's lines (:func:`compile_seconds`) over a sample's VM
time from its SX instructions, at most :data:`ON_DEMAND_SAMPLES` (the price
when either is unknown).  The rule counts lines, instructions and samples,
not seconds, so when a function is compiled does not depend on the machine's
load, and (the results being bit-for-bit equal) neither do the numbers.
A long step made short to compile (:mod:`pendid.identify.chunks` calls one
seeded RK4 sub-step per sub-step) is so bought after a few calls.
The rent is the machine's, not one process's: with a cache folder, the
samples each process evaluates in the VM are recorded beside the library's
name (a ``.rent`` file, one line appended per call), and the function is
compiled once all processes together have paid for it.  A diagnosis refits
the same candidate models run after run (and test after test); each refit
alone evaluates too few samples to pay, but together they do.
A function may come with a costlier-to-build form of itself that evaluates
faster (``better``: the chunk functions' common subexpressions merged,
:mod:`pendid.identify.chunks`): that is built at the same point, and is what
gets compiled (or, never compiling, what the VM runs from then on).  A
function whose library the cache already holds (:func:`cached_machine_code`:
an earlier process compiled it, or its better form, recorded under the
function's own name by an alias file) costs nothing to compile, so it runs
as machine code from its first call: a second ``pendid identify`` of the
same model evaluates nothing in the VM.  One that another process compiles
while this one still runs it in the VM (two workers of a test run, of a
``pendid diagnose`` on several cores) is loaded at the next call (the
library's name is kept, so the check is a ``stat``).

Call
----
:class:`ZeroCopy` evaluates a dense function on numpy arrays through
:meth:`casadi.Function.buffer`: arguments and results are read and written
in place, no ``DM`` conversion per call.  :func:`evaluate` is the shaped form
(2-D arrays in, 2-D arrays out) with the ordinary call as fallback for
sparse signatures.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Callable, Sequence

import casadi as ca
import numpy as np

from pendid import progress
from pendid.errors import ConfigError
from pendid.jit_cache import (ALIAS_SUFFIX, CACHE_MAX_BYTES, RENT_MAX_AGE, RENT_SUFFIX, cache_dir, compile_claim,
                              pay_rent, prune, rent_paid)

__all__ = [
    "O1_MAX_LINES", "ON_DEMAND_SAMPLES", "c_compiler", "cache_dir", "optimisation_flag", "target_flags", "machine_code",
    "cached_library", "load_cached", "cached_machine_code", "compile_copy", "OnDemand", "ZeroCopy", "evaluate",
    "RENT_SUFFIX", "RENT_MAX_AGE", "rent_paid", "pay_rent", "compile_seconds", "price_samples", "library_and_lines",
    "ALIAS_SUFFIX", "CACHE_MAX_BYTES", "compile_claim",
]

log = logging.getLogger(__name__)  # phases for `pendid -v`

#: largest C file (lines) compiled at -O1; larger ones at -O0
O1_MAX_LINES = 40_000
#: samples a function evaluates in the virtual machine before :class:`OnDemand` compiles it.  The
#: compile costs about as much as 8 000 (double pendulum, -O0) to 35 000 (QUBE closed loop, -O1)
#: sample evaluations in the VM (measured with the functions named in the module docstring)
ON_DEMAND_SAMPLES = 20_000
#: seconds of CasADi's virtual machine per SX instruction of a sample (2-core AMD EPYC: 6.5-7.3 ns on the double
#: pendulum's and Furuta's Jacobian chunks)
VM_SECONDS_PER_INSTRUCTION = 7e-9
#: the fewest samples a compile costs (:func:`price_samples`; at most :data:`ON_DEMAND_SAMPLES`)
MIN_PRICE_SAMPLES = 1_000


def c_compiler() -> str:
    """The C compiler: ``$CC``, else ``gcc``, else ``cc`` on the PATH."""
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc") or "gcc"


def optimisation_flag(lines: int) -> str:
    """``-O1`` for a C file of up to :data:`O1_MAX_LINES` lines, ``-O0`` above."""
    return "-O1" if lines <= O1_MAX_LINES else "-O0"


_TARGET: list[list[str]] = []


def target_flags() -> list[str]:
    """``["-mavx"]`` on an x86-64 Linux machine whose CPU has AVX, else none.

    The same arithmetic in the VEX encoding (no FMA: AVX alone has none, and
    nothing is vectorised at ``-O1``), so the same bits: the identify
    Jacobian chunk of the 10 000-sample Furuta benchmark ran 5 % faster (2.86
    against 3.02 ms a call, the same compile time), where ``-march=native``
    also retunes for the CPU and compiled 30 % longer for no more.  Part of a
    library's cache key, so a machine without AVX never loads such a library.
    """
    if not _TARGET:
        flags: list[str] = []
        try:
            if os.uname().machine in ("x86_64", "amd64"):
                with open("/proc/cpuinfo") as f:
                    for line in f:
                        if line.startswith("flags"):
                            flags = ["-mavx"] if "avx" in line.split(":", 1)[1].split() else []
                            break
        except (OSError, AttributeError):  # not Linux
            flags = []
        _TARGET.append(flags)
    return list(_TARGET[0])


def compile_seconds(lines: int) -> float:
    """Estimated wall time (s) to compile a C file of ``lines`` lines at :func:`optimisation_flag`'s level.

    ``-O1``: ``1.3e-6 lines^1.5`` (the compiler's register allocation grows
    faster than the function: measured on a 2-core AMD EPYC, 5 800 lines in
    0.6-0.7 s, 10 400 in 1.2 s, 14 300 in 1.7-1.9 s, 35 000 in 8.8 s);
    ``-O0``: ``5e-5 lines`` (55 000 lines in 2.4-2.7 s).
    """
    return 1.3e-6 * lines ** 1.5 if optimisation_flag(lines) == "-O1" else 5e-5 * lines


def price_samples(lines: int | None, work: int | None) -> int:
    """Samples whose evaluation in the VM costs what compiling the function does: :class:`OnDemand`'s price.

    ``lines``: its C file's; ``work``: the SX instructions one sample
    evaluates.  Both are counted, not timed, so the price, and when a
    function is compiled, do not depend on the machine's load.  At most
    :data:`ON_DEMAND_SAMPLES` (a sample's VM time is more than its
    instructions' on small steps, where the call's overhead counts: 20-50 ns
    an instruction measured below 1 500), which it is when either is unknown
    (None), and for a file compiled at ``-O0``, whose code runs only 3-4 times
    faster than the VM (the double pendulum's inlined 44 000-line chunks
    bought at this price made the diagnosis tests take 4 min 59 s against
    4 min 6 s at :data:`ON_DEMAND_SAMPLES`).
    """
    if not lines or not work or optimisation_flag(lines) != "-O1":
        return ON_DEMAND_SAMPLES
    price = compile_seconds(lines) / (VM_SECONDS_PER_INSTRUCTION * work)
    return int(min(ON_DEMAND_SAMPLES, max(MIN_PRICE_SAMPLES, price)))


def _library(fun: ca.Function, work: Path, flag: str | None, jacobian: bool) -> tuple[Path, Path, str, str, int]:
    """C source of ``fun`` written into ``work``, where its library goes, and its lines:
    ``(source, library, flag, compiler, lines)``.

    The library's name is keyed by the SHA-256 of the source, the flag, the
    compiler and the CasADi version, in the cache folder (:func:`cache_dir`; ``work`` without one).
    """
    cname = f"{fun.name()}.c"
    gen = ca.CodeGenerator(cname, {"with_header": False})
    gen.add(fun)
    if jacobian:
        gen.add(fun.jacobian())
    gen.generate(str(work) + os.sep)
    source = (work / cname).read_bytes()
    lines = source.count(b"\n")
    flag = flag or optimisation_flag(lines)
    cc = c_compiler()
    flag = " ".join([flag, *target_flags()])
    ident = b"|".join([source, flag.encode(), cc.encode(), ca.__version__.encode()])
    key = hashlib.sha256(ident).hexdigest()[:24]
    return work / cname, (cache_dir() or work) / f"{fun.name()}-{key}.so", flag, cc, lines


def cached_library(fun: ca.Function, *, jacobian: bool = False) -> Path | None:
    """Where the cache keeps ``fun``'s library (it may not be there yet); None without a cache folder.

    The C source is generated to find the name (a few ms); :func:`load_cached`
    then loads it whenever it is there, for the price of a ``stat``.
    """
    return library_and_lines(fun, jacobian=jacobian)[0]


def library_and_lines(fun: ca.Function, *, jacobian: bool = False) -> tuple[Path | None, int | None]:
    """:func:`cached_library` and the line count of ``fun``'s C source; ``(None, None)`` without a cache folder."""
    if cache_dir() is None:
        return None, None
    work = Path(tempfile.mkdtemp(prefix="pendid_jit_"))
    try:
        _, target, _, _, lines = _library(fun, work, None, jacobian)
        return target, lines
    finally:
        shutil.rmtree(work, ignore_errors=True)


def load_cached(fun: ca.Function, target: Path | None) -> ca.Function | None:
    """The library at ``target`` (:func:`cached_library`), or the better form's its alias names, loaded; else None."""
    if target is None:
        return None
    alias = target.with_suffix(ALIAS_SUFFIX)
    if not target.exists() and alias.exists():  # its better form was compiled in its place
        try:
            target = target.parent / alias.read_text().strip()
        except OSError:
            return None
    if not target.exists():
        return None
    try:
        loaded = ca.external(fun.name(), str(target))
    except RuntimeError:  # removed by a pruning meanwhile, or unreadable: compile as usual
        return None
    try:
        os.utime(target)  # recently used: kept by the pruning
    except OSError:
        pass
    return loaded


def cached_machine_code(fun: ca.Function, *, jacobian: bool = False) -> ca.Function | None:
    """``fun``'s machine code when the cache already holds it (loaded, nothing compiled), else None.

    What :func:`machine_code` would load without compiling; None when there
    is no cache folder, no such library, or it cannot be loaded.
    """
    return load_cached(fun, cached_library(fun, jacobian=jacobian))


def record_alias(plain: ca.Function, better: ca.Function) -> None:
    """Record in the cache that ``plain``'s machine code is ``better``'s library (same outputs, bit for bit).

    Written to a temporary file and renamed, so that a concurrent reader sees
    the whole name or nothing; nothing is recorded without a cache folder.
    """
    if cache_dir() is None:
        return
    work = Path(tempfile.mkdtemp(prefix="pendid_jit_"))
    try:
        target = _library(plain, work, None, False)[1]
        library = _library(better, work, None, False)[1]
        if not library.exists():
            return
        alias = target.with_suffix(ALIAS_SUFFIX)
        partial = alias.parent / f".{alias.name}.{os.getpid()}.{time.monotonic_ns()}.tmp"
        try:
            partial.write_text(library.name)
            os.replace(partial, alias)
        except OSError:  # a read-only or vanished cache: the next process builds the better form again
            partial.unlink(missing_ok=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def machine_code(fun: ca.Function, *, flag: str | None = None, jacobian: bool = False) -> ca.Function:
    """``fun`` compiled to machine code and loaded back (names kept), through the cache.

    ``jacobian``: its Jacobian (``fun.jacobian()``, CasADi's AD) is compiled
    into the same library, so the loaded function can be differentiated
    (``casadi.external`` finds it by its name ``jac_<name>``): for a function
    that an ``nlpsol`` differentiates.

    Raises
    ------
    RuntimeError
        The compiler is missing or failed (its last message line).
    """
    work = Path(tempfile.mkdtemp(prefix="pendid_jit_"))
    try:
        source, target, flag, cc, _ = _library(fun, work, flag, jacobian)
        folder = target.parent
        if target.exists():
            os.utime(target)  # recently used: kept by the pruning
        else:
            with compile_claim(target if folder != work else None):  # one compile per library on the machine
                if not target.exists():  # else: the process that held the claim compiled it meanwhile
                    _compile(cc, flag, source, target)
                    if folder != work:
                        prune(folder)
        return ca.external(fun.name(), str(target))
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _compile(cc: str, flag: str, source: Path, target: Path) -> None:
    """``source`` compiled into the library ``target`` (a temporary name, then renamed into place)."""
    partial = target.parent / f".{target.name}.{os.getpid()}.{time.monotonic_ns()}.tmp"
    cmd = [cc, *flag.split(), "-fPIC", "-shared", str(source), "-o", str(partial), "-lm"]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as exc:
        raise RuntimeError(f"{cc}: {exc.strerror or exc}") from None
    if done.returncode != 0:
        partial.unlink(missing_ok=True)
        lines = (done.stderr or done.stdout).strip().splitlines()
        raise RuntimeError(lines[-1][:160] if lines else f"{cc} exited with {done.returncode}")
    os.replace(partial, target)


def _compiled(vm: ca.Function, notes: list[str] | None, jacobian: bool = False) -> tuple[ca.Function | None, float]:
    """:func:`machine_code` of ``vm`` and its wall time; failure: a note (None returned) or a ConfigError."""
    t0 = time.perf_counter()
    log.info("compiling %s to machine code", vm.name())
    try:
        with progress.phase(f"compiling {vm.name()}"):
            fun = machine_code(vm, jacobian=jacobian)
    except Exception as exc:  # compiler missing or failing, or no C code for the function (a CVODES step)
        reason = str(exc).strip().splitlines()
        reason = reason[-1][:160] if reason else type(exc).__name__
        if notes is None:
            raise ConfigError(f"jit: compiling {vm.name()} to machine code failed ({reason}); set jit: false") from None
        notes.append(f"JIT compilation of {vm.name()} failed ({reason}); using CasADi's VM")
        return None, 0.0
    seconds = time.perf_counter() - t0
    log.info("compiled %s in %.1f s", vm.name(), seconds)
    return fun, seconds


def compile_copy(fun: ca.Function, *, notes: list[str] | None = None, jacobian: bool = False) -> ca.Function:
    """``fun`` compiled to machine code (:func:`machine_code`, with its Jacobian if asked), names kept; the VM
    function when that fails with notes."""
    out, _ = _compiled(fun, notes, jacobian)
    return fun if out is None else out


class OnDemand:
    """A dense CasADi function called without copies, compiled once it has evaluated enough samples.

    Parameters
    ----------
    fun : casadi.Function
        The virtual-machine function.
    samples_per_call : int
        Samples one call evaluates (a chunk's length).
    mode : bool or "auto"
        True: compile now; False: never; ``"auto"``: after
        :data:`ON_DEMAND_SAMPLES` samples in the virtual machine, or at once
        when the cache holds its library (:func:`cached_machine_code`).
    notes : list of str
        Where a failed compilation is reported (the VM is then kept).
    better : callable, optional
        Builds a function giving the same outputs bit for bit that is
        costlier to build and cheaper to evaluate; built when the function
        is compiled (at once with ``mode=True``) or, with ``mode=False``,
        after :data:`ON_DEMAND_SAMPLES` samples, and used from then on.
    work : int, optional
        SX instructions one sample evaluates in the VM.  With it (and a
        cache folder, where the C source is generated anyway to find the
        library's name) the compile is bought at :func:`price_samples` of
        the function's C lines and ``work``, rather than
        :data:`ON_DEMAND_SAMPLES`.
    """

    def __init__(self, fun: ca.Function, samples_per_call: int, mode: bool | str, notes: list[str],
                 better: Callable[[], ca.Function] | None = None, work: int | None = None):
        self.fun, self.samples_per_call, self.notes = fun, int(samples_per_call), notes
        self.price = ON_DEMAND_SAMPLES  # samples in the VM that buy the compile (the better form without one)
        self.samples = 0
        self.compile_time = 0.0
        self.compiled = False
        self._better = better
        self._compiling = mode == "auto" or mode is True
        self._pending = self._compiling or better is not None
        self._caller = ZeroCopy(fun)
        self._library: Path | None = None  # where another process's compile of ``fun`` would be (mode "auto")
        if mode is True:
            self._buy()
        elif mode == "auto":  # compiled by an earlier process: its machine code now, for the price of a look-up
            t0 = time.perf_counter()
            self._library, lines = library_and_lines(fun)
            self.price = price_samples(lines, work)
            self._load_cached()
            self.compile_time = time.perf_counter() - t0

    def _load_cached(self) -> None:
        """Run the library another process compiled for ``fun`` (or its better form), if it is there now."""
        cached = load_cached(self.fun, self._library)
        if cached is not None:
            self._pending, self._better, self._library = False, None, None
            self._caller, self.compiled = ZeroCopy(cached), True

    def _buy(self) -> None:
        """Build the better form (if any) and compile it (if asked): the rule's one purchase."""
        if self._library is not None:  # paid for: the library (or its alias) is there from now on
            self._library.with_suffix(RENT_SUFFIX).unlink(missing_ok=True)
        self._pending, self._library = False, None
        plain = self.fun
        if self._better is not None:
            self.fun, self._better = self._better(), None
            self._caller = ZeroCopy(self.fun)
        if self._compiling:
            fun, seconds = _compiled(self.fun, self.notes)
            self.compile_time += seconds
            if fun is not None:
                self._caller, self.compiled = ZeroCopy(fun), True
                if self.fun is not plain:  # found by the plain form's name next time (cached_machine_code)
                    record_alias(plain, self.fun)

    def function(self) -> ca.Function:
        """Count one call's samples, compile when due, and give the function to call now (compiled or VM).

        For callers with a :class:`ZeroCopy` of their own (one per thread:
        a buffer serves one call at a time); not thread-safe itself.
        """
        if self._pending and self._library is not None:  # compiled meanwhile by another process (a worker)
            self._load_cached()
        if self._pending and self._paid() >= self.price:
            self._buy()
        if self._pending and self._library is not None:
            pay_rent(self._library, self.samples_per_call)
        self.samples += self.samples_per_call
        return self._caller.fun

    def _paid(self) -> int:
        """Samples evaluated in the VM so far: by every process (the cache's rent file), else by this one."""
        return self.samples if self._library is None else max(self.samples, rent_paid(self._library))

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        self.function()
        return self._caller(*args)


class ZeroCopy:
    """Zero-copy calls of a CasADi function with dense inputs and outputs (``Function.buffer``).

    Arguments are numpy arrays whose C-order memory is the column-major
    (CasADi) layout of the input, e.g. an ``(L, nv)`` array for an ``nv x L``
    input; outputs come back flat, column-major.
    """

    def __init__(self, fun: ca.Function):
        self.fun = fun
        self.buf, self.trigger = fun.buffer()
        self.sizes = [fun.nnz_out(i) for i in range(fun.n_out())]

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        keep = [np.ascontiguousarray(a, dtype=float) for a in args]
        for i, a in enumerate(keep):
            self.buf.set_arg(i, memoryview(a.reshape(-1)))
        outs = [np.empty(n) for n in self.sizes]
        for i, o in enumerate(outs):
            self.buf.set_res(i, memoryview(o))
        self.trigger()
        return outs


def evaluate(fun: ca.Function, args: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Evaluate a CasADi function on numpy arrays of its input shapes; outputs in their shapes.

    Dense signatures go through :class:`ZeroCopy` (about 0.1 s saved per
    50 000 filter samples over the ordinary call); sparse ones through the
    ordinary call.
    """
    dense = all(fun.sparsity_in(i).is_dense() for i in range(fun.n_in())) and all(
        fun.sparsity_out(i).is_dense() for i in range(fun.n_out())
    )
    if not dense or not hasattr(fun, "buffer"):
        return [np.array(r, dtype=float) for r in fun.call([ca.DM(np.asarray(a, dtype=float)) for a in args])]
    # column-major (rows, cols) storage = C-order storage of the (cols, rows) transpose
    ins = [np.asarray(a, dtype=float).reshape(fun.size_in(i), order="F").T for i, a in enumerate(args)]
    flat = ZeroCopy(fun)(*ins)
    return [o.reshape(fun.size2_out(i), fun.size1_out(i)).T for i, o in enumerate(flat)]
