"""pendid.compile: one JIT helper (with its two failure policies) and zero-copy calls; PlantModel.cached."""

import shutil

import casadi as ca
import numpy as np
import pytest

import pendid.compile as compile_
from pendid.compile import ZeroCopy, compile_copy, compile_function, evaluate
from pendid.errors import ConfigError
from pendid.models import get_model
from pendid.models.base import Derived

HAVE_CC = bool(shutil.which("gcc") or shutil.which("cc") or shutil.which("clang"))


def _test_function():
    """``f(x (3), A (3x2)) -> (sin(x) * x[0], A' x)``: a dense 2-input, 2-output SX function."""
    x = ca.SX.sym("x", 3)
    A = ca.SX.sym("A", 3, 2)
    return ca.Function("f_test", [x, A], [ca.sin(x) * x[0], ca.mtimes(A.T, x)], ["x", "A"], ["s", "b"])


def _broken_options():
    return {"jit": True, "compiler": "shell", "jit_options": {"compiler": "/nonexistent/cc", "verbose": False}}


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


def test_a_failing_compiler_gives_the_vm_with_a_note_or_a_config_error(monkeypatch):
    monkeypatch.setattr(compile_, "jit_options", _broken_options)
    x = ca.SX.sym("x", 2)
    notes: list[str] = []
    fun, seconds = compile_function("pendid_broken", [x], [x**2], notes=notes)
    assert seconds == 0.0 and len(notes) == 1 and "JIT compilation of pendid_broken failed" in notes[0]
    np.testing.assert_array_equal(np.array(fun([1.5, -2.0])).ravel(), [2.25, 4.0])
    with pytest.raises(ConfigError, match="jit: compiling pendid_broken to machine code failed"):
        compile_function("pendid_broken", [x], [x**2])


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler on PATH for jit")
def test_compiled_copy_keeps_names_and_values(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the JIT must not leave files in the working directory
    f = _test_function()
    g = compile_copy(f)
    assert [g.name_in(i) for i in range(2)] == ["x", "A"] and [g.name_out(i) for i in range(2)] == ["s", "b"]
    rng = np.random.default_rng(4)
    x, A = rng.normal(size=3), rng.normal(size=(3, 2))
    for a, b in zip(evaluate(g, [x, A]), evaluate(f, [x, A])):
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)
    assert list(tmp_path.iterdir()) == []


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
