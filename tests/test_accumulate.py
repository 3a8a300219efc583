"""pendid.accumulate: mapping a step over samples gives what CasADi's own ``mapaccum`` gives, bit for bit."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from pendid.accumulate import accumulate_to_end, mapaccum


def _step(sym):
    """``f(x, s, u, q, p) -> (x_next, s_next, y)``: two accumulators, an empty input ``q`` (0 x 1), a sparse ``p``."""
    x, s, u, q = sym.sym("x", 3), sym.sym("s", 2), sym.sym("u", 1), sym.sym("q", 0)
    p = sym.sym("p", ca.Sparsity.triplet(3, 1, [0, 2], [0, 0]))  # p[1] structurally zero
    x_next = x + 0.01 * ca.vertcat(x[1], -p[0] * ca.sin(x[0]) - p[2] * x[1] + u, ca.tanh(x[2]) * x[0])
    s_next = s * ca.cos(x[0]) + u
    return ca.Function("f", [x, s, u, q, p], [x_next, s_next, ca.sin(x_next[0]) * s_next[1]],
                       ["x", "s", "u", "q", "p"], ["x_next", "s_next", "y"])


def _values(f, n, rng):
    """Inputs of ``f``'s mapping over ``n`` samples (the accumulators one column), with their sparsity."""
    M = f.mapaccum("ref", n, 2)
    return [ca.DM(M.sparsity_in(i), rng.standard_normal(M.nnz_in(i))) for i in range(M.n_in())]


@pytest.mark.parametrize("sym", [ca.SX, ca.MX])
def test_mapaccum_without_the_empty_input_is_casadis_mapaccum(sym):
    f = _step(sym)
    n = 37
    ours, theirs = mapaccum(f, "acc", n, 2), f.mapaccum("acc", n, 2)
    assert [ours.sparsity_in(i) for i in range(5)] == [theirs.sparsity_in(i) for i in range(5)]
    assert ours.name_in() == theirs.name_in() and ours.name_out() == theirs.name_out()
    assert [ours.sparsity_out(i) for i in range(3)] == [theirs.sparsity_out(i) for i in range(3)]
    args = _values(f, n, np.random.default_rng(3))
    for a, b in zip(ours(*args), theirs(*args)):
        assert np.array_equal(np.array(a), np.array(b))


def test_accumulate_to_end_with_an_empty_input_is_the_last_sample_of_one_mapaccum():
    f = _step(ca.SX)
    n = 75  # two blocks of 32 and a remainder of 11
    args = _values(f, n, np.random.default_rng(5))
    ins = [ca.MX.sym(f"a{i}", a.sparsity()) for i, a in enumerate(args)]
    blocked = ca.Function("blocked", ins, accumulate_to_end(f, "acc", ins, 2, n))
    X, S, Y = f.mapaccum("one", n, 2)(*args)
    x_end, s_end, ys = blocked(*args)
    assert np.array_equal(np.array(x_end).ravel(), np.array(X)[:, -1])
    assert np.array_equal(np.array(s_end).ravel(), np.array(S)[:, -1]) and np.array_equal(np.array(ys), np.array(Y))
