"""pendid.compile: one JIT helper (with its two failure policies, its cache and on-demand compiling) and
zero-copy calls; PlantModel.cached."""

import os
import shutil
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

import pendid.compile as compile_
from pendid.compile import OnDemand, ZeroCopy, compile_copy, evaluate
from pendid.errors import ConfigError
from pendid.models import get_model
from pendid.models.base import Derived

HAVE_CC = bool(shutil.which("gcc") or shutil.which("cc") or shutil.which("clang"))


def _test_function():
    """``f(x (3), A (3x2)) -> (sin(x) * x[0], A' x)``: a dense 2-input, 2-output SX function."""
    x = ca.SX.sym("x", 3)
    A = ca.SX.sym("A", 3, 2)
    return ca.Function("f_test", [x, A], [ca.sin(x) * x[0], ca.mtimes(A.T, x)], ["x", "A"], ["s", "b"])


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty JIT cache folder of the test's own."""
    folder = tmp_path / "jit-cache"
    monkeypatch.setenv("PENDID_JIT_CACHE", str(folder))
    return folder


def test_evaluate_and_zero_copy_equal_the_ordinary_call():
    f = _test_function()
    rng = np.random.default_rng(3)
    x, A = rng.normal(size=3), rng.normal(size=(3, 2))
    s_ref, b_ref = (np.array(v) for v in f(x, A))
    s, b = evaluate(f, [x, A])
    assert s.shape == (3, 1) and b.shape == (2, 1)
    np.testing.assert_array_equal(s, s_ref)
    np.testing.assert_array_equal(b, b_ref)
    # ZeroCopy: C-order memory of the transpose = CasADi's column-major layout; flat outputs
    s_flat, b_flat = ZeroCopy(f)(x, A.T)
    np.testing.assert_array_equal(s_flat, s_ref.ravel())
    np.testing.assert_array_equal(b_flat, b_ref.ravel())


def test_a_failing_compiler_gives_the_vm_with_a_note_or_a_config_error(monkeypatch, cache):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    x = ca.SX.sym("x", 2)
    f = ca.Function("pendid_broken", [x], [x**2])
    notes: list[str] = []
    caller = OnDemand(f, 1, True, notes)  # asked to compile now: it fails, the VM is kept, nothing was compiled
    assert not caller.compiled and caller.compile_time == 0.0
    assert len(notes) == 1 and "JIT compilation of pendid_broken failed" in notes[0]
    np.testing.assert_array_equal(caller(np.array([1.5, -2.0]))[0], [2.25, 4.0])
    assert compile_copy(f, notes=notes) is f and len(notes) == 2
    with pytest.raises(ConfigError, match="jit: compiling pendid_broken to machine code failed"):
        compile_copy(f)


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler on PATH for jit")
def test_compiled_copy_keeps_names_and_values(tmp_path, monkeypatch):
    monkeypatch.setenv("PENDID_JIT_CACHE", "off")  # compiled in a temporary folder, removed after
    monkeypatch.chdir(tmp_path)  # the JIT must not leave files in the working directory
    f = _test_function()
    g = compile_copy(f)
    assert [g.name_in(i) for i in range(2)] == ["x", "A"] and [g.name_out(i) for i in range(2)] == ["s", "b"]
    rng = np.random.default_rng(4)
    x, A = rng.normal(size=3), rng.normal(size=(3, 2))
    for a, b in zip(evaluate(g, [x, A]), evaluate(f, [x, A])):
        np.testing.assert_array_equal(a, b)  # no fast-math: the machine code computes what the VM does
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler on PATH for jit")
def test_a_compiled_function_is_kept_in_the_cache_and_loaded_without_compiling(cache, monkeypatch):
    f = _test_function()
    compile_.machine_code(f)
    libraries = list(cache.glob("*.so"))
    assert len(libraries) == 1 and libraries[0].name.startswith("f_test-")
    def no_compiler(*args, **kwargs):
        raise AssertionError("the compiler was called for a function in the cache")

    monkeypatch.setattr(compile_.subprocess, "run", no_compiler)
    g = compile_.machine_code(f)
    x, A = np.arange(3.0), np.ones((3, 2))
    for a, b in zip(evaluate(g, [x, A]), evaluate(f, [x, A])):
        np.testing.assert_array_equal(a, b)
    assert list(cache.glob("*.so")) == libraries and not list(cache.glob(".*.tmp"))
    # another optimisation level is another library
    monkeypatch.undo()
    monkeypatch.setenv("PENDID_JIT_CACHE", str(cache))
    compile_.machine_code(f, flag="-O0")
    assert len(list(cache.glob("*.so"))) == 2


@pytest.mark.skipif(not HAVE_CC or sys.platform == "win32", reason="no C compiler on PATH for jit, or no flock")
def test_two_processes_compiling_the_same_function_at_once_compile_it_once_and_both_get_it(cache, tmp_path):
    """The second process waits for the first's claim (pendid.jit_cache.compile_claim) and loads its library.

    The compiler is a wrapper that logs each call and takes 2 s before it
    compiles, so the two processes (started together) overlap: without the
    claim both called it (measured: 2 lines in the log).
    """
    log = tmp_path / "compiles.log"
    cc = tmp_path / "slow_cc"
    cc.write_text(f'#!/bin/sh\necho "$$" >> "{log}"\nsleep 2\nexec {compile_.c_compiler()} "$@"\n')
    cc.chmod(0o755)
    code = (
        "import casadi as ca, numpy as np, pendid.compile as c\n"
        "x = ca.SX.sym('x', 4)\n"
        "g = c.machine_code(ca.Function('f_race', [x], [ca.cos(x) * x]))\n"
        "print(float(np.sum(np.array(g([1, 2, 3, 4])))))\n"
    )
    env = {**os.environ, "CC": str(cc)}
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env)
             for _ in range(2)]
    outs = [p.communicate(timeout=300)[0].strip() for p in procs]
    expected = float(np.sum(np.cos([1, 2, 3, 4]) * np.array([1, 2, 3, 4])))
    assert [p.returncode for p in procs] == [0, 0] and [float(o) for o in outs] == [expected, expected]
    assert len(list(cache.glob("f_race-*.so"))) == 1 and not list(cache.glob(".*.tmp"))
    assert len(log.read_text().split()) == 1


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler on PATH for jit")
def test_on_demand_compiles_once_its_samples_would_pay_for_it(cache):
    f = _test_function()
    per_call = compile_.ON_DEMAND_SAMPLES // 3 + 1  # the fourth call finds 4 x per_call > the threshold
    never, auto = compile_.OnDemand(f, per_call, False, []), compile_.OnDemand(f, per_call, "auto", [])
    x, A = np.array([0.3, -1.2, 2.0]), np.arange(6.0).reshape(2, 3)  # A', C order = A's column-major layout
    calls = []
    for _ in range(5):
        out = auto(x, A)
        calls.append((auto.compiled, out))
        never(x, A)
    assert [c for c, _ in calls] == [False, False, False, True, True]
    assert not never.compiled and never.compile_time == 0.0 and auto.compile_time > 0.0
    for _, out in calls[1:]:  # before and after the compile: the same bits
        for a, b in zip(out, calls[0][1]):
            np.testing.assert_array_equal(a, b)
    assert compile_.OnDemand(f, 1, True, []).compiled


def test_the_price_of_a_compile_weighs_its_c_lines_against_the_vm_work_of_a_sample():
    """price_samples: the samples whose VM time (VM_SECONDS_PER_INSTRUCTION a sample's instruction) pays for
    compile_seconds of the C file, between MIN_PRICE_SAMPLES and ON_DEMAND_SAMPLES (also when either is unknown)."""
    price = compile_.price_samples
    assert price(None, 5000) == price(5000, None) == compile_.ON_DEMAND_SAMPLES
    # the double pendulum's seeded sub-step chunk: 14 300 lines at -O1, 72 400 instructions a sample (measured)
    expected = compile_.compile_seconds(14_300) / (compile_.VM_SECONDS_PER_INSTRUCTION * 72_400)
    assert price(14_300, 72_400) == int(expected) and 1_000 < expected < 20_000
    assert price(14_300, 2 * 72_400) < price(14_300, 72_400) < price(20_000, 72_400)  # more work pays sooner
    assert price(100, 10**9) == compile_.MIN_PRICE_SAMPLES and price(39_000, 100) == compile_.ON_DEMAND_SAMPLES
    # -O0 code runs only 3-4 times faster than the VM: such a file is bought at the fixed price
    assert compile_.optimisation_flag(45_000) == "-O0" and price(45_000, 10**9) == compile_.ON_DEMAND_SAMPLES


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler on PATH for jit")
def test_on_demand_buys_at_the_price_of_the_functions_lines_and_work(cache):
    """A small C file against a large VM work per sample: bought at MIN_PRICE_SAMPLES, not ON_DEMAND_SAMPLES."""
    f = _test_function()
    per_call = compile_.MIN_PRICE_SAMPLES // 2 + 1  # the third call finds 2 x per_call > the price
    auto = compile_.OnDemand(f, per_call, "auto", [], work=10**9)
    assert auto.price == compile_.MIN_PRICE_SAMPLES
    x, A = np.array([0.3, -1.2, 2.0]), np.arange(6.0).reshape(2, 3)
    compiled = []
    for _ in range(3):
        auto(x, A)
        compiled.append(auto.compiled)
    assert compiled == [False, False, True]
    assert compile_.OnDemand(_test_function(), 1, "auto", []).price == compile_.ON_DEMAND_SAMPLES  # no work given


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler on PATH for jit")
def test_on_demand_counts_the_rent_every_process_paid_towards_the_same_function(cache):
    """Each refit of a diagnosis (or each test) evaluates too few samples to pay for a compile; together they do."""
    f = _test_function()
    x, A = np.array([0.3, -1.2, 2.0]), np.arange(6.0).reshape(2, 3)
    per_call = compile_.ON_DEMAND_SAMPLES // 4 + 1  # five calls in all pay: 4 x per_call > the threshold
    first = compile_.OnDemand(f, per_call, "auto", [])
    vm = [first(x, A) for _ in range(3)]  # an earlier process: three calls in the VM, then it ends
    assert not first.compiled and not list(cache.glob("*.so"))
    rent = list(cache.glob(f"*{compile_.RENT_SUFFIX}"))
    assert len(rent) == 1 and compile_.rent_paid(rent[0].with_suffix(".so")) == 3 * per_call
    second = compile_.OnDemand(f, per_call, "auto", [])  # the next process: its own count starts at 0
    second(x, A)
    assert not second.compiled  # 3 calls paid before this one
    got = second(x, A)  # 4 x per_call paid by the two together: bought now, though this process paid 2 calls
    assert second.compiled and second.samples == 2 * per_call < compile_.ON_DEMAND_SAMPLES
    assert len(list(cache.glob("f_test-*.so"))) == 1 and not list(cache.glob(f"*{compile_.RENT_SUFFIX}"))
    for a, b in zip(got, vm[0]):
        np.testing.assert_array_equal(a, b)
    # without a cache folder each process counts alone (nothing recorded)
    assert compile_.rent_paid(cache / "missing.so") == 0


def _merged_form(built: list[int]):
    """A ``better`` builder for :func:`_test_function`: its outputs through ``ca.cse`` (as a chunk's Jacobian
    gets its merged form); each build appends to ``built``."""
    x, A = ca.SX.sym("x", 3), ca.SX.sym("A", 3, 2)
    outs = [ca.sin(x) * x[0], ca.mtimes(A.T, x)]

    def better():
        built.append(1)
        return ca.Function("f_test", [x, A], ca.cse(outs))

    return better


def test_on_demand_builds_the_better_form_once_it_pays_and_gives_the_same_bits(cache):
    """``better``: never compiling, the VM runs it after ON_DEMAND_SAMPLES; asked to compile, it is what is compiled."""
    f = _test_function()
    built: list[int] = []
    better = _merged_form(built)
    per_call = compile_.ON_DEMAND_SAMPLES // 2 + 1  # the third call finds 2 x per_call > the threshold
    never = compile_.OnDemand(f, per_call, False, [], better)
    xv, Av = np.array([0.3, -1.2, 2.0]), np.arange(6.0).reshape(2, 3)
    funs, outs_seen = [], []
    for _ in range(4):
        outs_seen.append(never(xv, Av))
        funs.append(never._caller.fun)
    assert built == [1] and not never.compiled  # built once, at the third call, never compiled
    assert funs[0] is f and funs[1] is f and funs[2] is not f and funs[3] is funs[2]
    for out in outs_seen[1:]:
        for a, b in zip(out, outs_seen[0]):
            np.testing.assert_array_equal(a, b)
    if HAVE_CC:  # compiling now: the better form is built and compiled at once
        now = compile_.OnDemand(f, 1, True, [], better)
        assert built == [1, 1] and now.compiled and now.fun is not f
        for a, b in zip(now(xv, Av), outs_seen[0]):
            np.testing.assert_array_equal(a, b)


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler on PATH for jit")
def test_on_demand_runs_machine_code_at_once_when_an_earlier_process_compiled_it(cache):
    f = _test_function()
    x, A = np.array([0.3, -1.2, 2.0]), np.arange(6.0).reshape(2, 3)
    assert compile_.cached_machine_code(f) is None  # an empty cache: nothing to load, nothing compiled
    assert not compile_.OnDemand(f, 1, "auto", []).compiled and not list(cache.glob("*.so"))
    vm = OnDemand(f, 1, False, [])(x, A)
    compile_.machine_code(f)  # what an earlier process leaves in the cache
    auto = OnDemand(f, 1, "auto", [])
    assert auto.compiled and auto.samples == 0  # from its first call, before any sample in the VM
    for a, b in zip(auto(x, A), vm):
        np.testing.assert_array_equal(a, b)
    assert len(list(cache.glob("f_test-*.so"))) == 1  # loaded, not compiled again


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler on PATH for jit")
def test_on_demand_loads_what_another_process_compiles_meanwhile_at_its_next_call(cache):
    """Two processes (test workers) run one function: the one still in the VM takes the other's library."""
    f = _test_function()
    x, A = np.array([0.3, -1.2, 2.0]), np.arange(6.0).reshape(2, 3)
    auto = OnDemand(f, 1, "auto", [])
    vm = auto(x, A)
    assert not auto.compiled and not list(cache.glob("*.so"))  # one sample: far from paying for a compile
    compile_.machine_code(f)  # the other process compiles it
    got = auto(x, A)
    assert auto.compiled and auto.samples == 2 < compile_.ON_DEMAND_SAMPLES  # loaded at once, not bought
    for a, b in zip(got, vm):
        np.testing.assert_array_equal(a, b)
    assert len(list(cache.glob("f_test-*.so"))) == 1  # loaded, not compiled again


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler on PATH for jit")
def test_a_compiled_better_form_is_found_by_the_plain_functions_name_in_the_next_process(cache):
    """The Jacobian chunks compile their merged form (``better``); the next process looks up the plain one.

    An alias file beside the better form's library records it under the
    plain function's key, so the second ``OnDemand`` (as a second ``pendid
    identify`` would build it) runs machine code from its first call,
    without building the better form again, with the same bits.
    """
    f = _test_function()
    built: list[int] = []
    better = _merged_form(built)
    xv, Av = np.array([0.3, -1.2, 2.0]), np.arange(6.0).reshape(2, 3)
    first = OnDemand(f, 1, True, [], better)
    assert first.compiled and built == [1] and len(list(cache.glob("f_test-*.alias"))) == 1
    again = OnDemand(f, 1, "auto", [], better)
    assert again.compiled and again.samples == 0 and built == [1]  # loaded: the better form not rebuilt
    for a, b in zip(again(xv, Av), first(xv, Av)):
        np.testing.assert_array_equal(a, b)
    assert len(list(cache.glob("f_test-*.so"))) == 1


def test_model_cache_builds_once_per_kind_and_key():
    model = get_model("simple_pendulum").with_changes()  # a fresh cache
    calls = []

    def build():
        calls.append(1)
        return object()

    first = model.cached(Derived.STEP, ("k", 1), build)
    assert model.cached(Derived.STEP, ("k", 1), build) is first and len(calls) == 1
    other = model.cached(Derived.FIXED_STEP, ("k", 1), build)  # same key, other kind: its own object
    assert other is not first and len(calls) == 2
    with pytest.raises(TypeError, match="expected a Derived kind"):
        model.cached("step", ("k", 1), build)
    assert model.with_changes().cached(Derived.STEP, ("k", 1), build) is not first  # a copy starts empty
