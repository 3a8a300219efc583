"""pendid.accumulate: mapping a step over samples gives what CasADi's own ``mapaccum`` gives, bit for bit."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from pendid.accumulate import accumulate_to_end, mapaccum


def _step(sym, n_empty_rows: int = 0):
    """``f(x, u, q, p) -> (x_next, y)``: a nonlinear step whose ``q`` has ``n_empty_rows`` rows (0: empty)."""
    x, u, q, p = sym.sym("x", 3), sym.sym("u", 1), sym.sym("q", n_empty_rows), sym.sym("p", 2)
    drive = u + (ca.sum1(q) if n_empty_rows else 0)
    x_next = x + 0.01 * ca.vertcat(x[1], -p[0] * ca.sin(x[0]) - p[1] * x[1] + drive, ca.tanh(x[2]) * x[0])
    return ca.Function("f", [x, u, q, p], [x_next, ca.sin(x_next[0]) * x_next[2]])


@pytest.mark.parametrize("sym", [ca.SX, ca.MX])
@pytest.mark.parametrize("rows", [0, 2])
def test_mapaccum_gives_casadis_outputs_with_and_without_an_empty_input(sym, rows):
    f = _step(sym, rows)
    n = 37
    rng = np.random.default_rng(3)
    args = [rng.standard_normal(3), rng.standard_normal((1, n)), rng.standard_normal((rows, n)),
            np.abs(rng.standard_normal((2, n)))]
    ours, theirs = mapaccum(f, "acc", n), f.mapaccum("acc", n, 1)
    assert [ours.size_in(i) for i in range(ours.n_in())] == [theirs.size_in(i) for i in range(theirs.n_in())]
    for a, b in zip(ours(*args), theirs(*args)):
        assert np.array_equal(np.array(a), np.array(b))


def test_accumulate_to_end_with_an_empty_input_is_the_last_sample_of_one_mapaccum():
    f = _step(ca.SX, 0)
    n = 75  # two blocks of 32 and a remainder of 11
    rng = np.random.default_rng(5)
    x0 = ca.MX.sym("x0", 3)
    ins = [x0, ca.MX.sym("u", 1, n), ca.MX.sym("q", 0, n), ca.MX.sym("p", 2, n)]
    blocked = ca.Function("blocked", ins, accumulate_to_end(f, "acc", ins, 1, n))
    vals = [rng.standard_normal(3), rng.standard_normal((1, n)), np.zeros((0, n)), np.abs(rng.standard_normal((2, n)))]
    X, Y = f.mapaccum("one", n, 1)(*vals)
    end, ys = blocked(*vals)
    assert np.array_equal(np.array(end).ravel(), np.array(X)[:, -1]) and np.array_equal(np.array(ys), np.array(Y))
