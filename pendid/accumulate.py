"""Stepping a sample function over a chunk of samples in blocks, keeping only the accumulators' last values.

:func:`accumulate_to_end` is what identify's Jacobian chunks are built from
(:mod:`pendid.identify.chunks`): ``mapaccum`` in blocks, so that the
accumulators (the state and its sensitivities) are written once per block,
not per sample.  Its sibling that keeps the history, for simulations, is
``pendid.simulate._accumulate`` (blocks of up to 999 steps).
"""

from __future__ import annotations

import casadi as ca

__all__ = ["ACCUMULATION_BLOCK", "accumulate_to_end", "mapaccum"]

#: samples per block of :func:`accumulate_to_end`
ACCUMULATION_BLOCK = 32


def mapaccum(F: ca.Function, name: str, n: int, n_acc: int = 1) -> ca.Function:
    """``F.mapaccum(name, n, n_acc)`` (its first ``n_acc`` inputs fed by its first ``n_acc`` outputs), built
    without ``F``'s empty inputs.

    CasADi builds the ``mapaccum`` of a function with an empty input (a 0 x 1
    ``q`` where a refit has no free parameter) far slower: a 3 600-instruction
    step over 32 then 16 steps in 40 ms against 2 ms; the double pendulum's
    initial-state refit chunks, 501 samples, in 0.30 s against 0.10 s with
    one parameter.  So the steps are mapped without those inputs, and the
    result takes them back (0 rows, ignored), with the names and sparsity
    CasADi's would have: the same evaluations, so the same outputs bit for
    bit (its derivatives the same to rounding).
    """
    empty = [i for i in range(n_acc, F.n_in()) if F.numel_in(i) == 0]
    if not empty:
        return F.mapaccum(name, n, n_acc)
    full = F.sx_in() if F.is_a("SXFunction") else F.mx_in()
    keep = [i for i in range(F.n_in()) if i not in empty]
    inner = ca.Function(F.name(), [full[i] for i in keep], F.call(full), [F.name_in(i) for i in keep], F.name_out())
    M = inner.mapaccum(name, n, n_acc)
    args = [ca.MX.sym(F.name_in(i), F.sparsity_in(i) if i < n_acc else ca.repmat(F.sparsity_in(i), 1, n))
            for i in range(F.n_in())]
    return ca.Function(name, args, M.call([args[i] for i in keep]), F.name_in(), M.name_out())


def _accumulated(F: ca.Function, n: int, name: str, n_acc: int) -> ca.Function:
    """``F`` over ``n`` samples (``mapaccum``), its accumulator outputs the last sample's only."""
    if n == 1:
        return F
    M = mapaccum(F, name, n, n_acc)
    args = M.mx_in()
    res = M(*args)
    return ca.Function(f"{name}_end", args, [r[:, -1] if i < n_acc else r for i, r in enumerate(res)])


def accumulate_to_end(G: ca.Function, name: str, args: list, n_acc: int, length: int,
                      block: int = ACCUMULATION_BLOCK) -> list:
    """``G`` stepped over ``length`` samples on MX ``args``: the accumulators' final values, other outputs per sample.

    ``G``'s first ``n_acc`` inputs are accumulators fed by its first
    ``n_acc`` outputs; the other inputs in ``args`` have ``length`` columns,
    one per sample, and so have the other outputs.  The samples run in
    blocks of ``block`` (``mapaccum`` of ``G``, then ``mapaccum`` of the
    blocks, then the remainder), so the accumulators are written once per
    block, not per sample: the same operations in the same order as one
    ``mapaccum`` over ``length`` samples, so the same bits, without the
    per-sample history of the accumulators, which ``mapaccum`` builds and
    writes (measured on the QUBE closed loop with an input-delay window: 112
    loop states, 14 448 sensitivities, 1024 samples: one ``mapaccum`` took
    24.6 s and 5.9 GB to build and 4.76 s per call; in blocks of 32, 0.31 s
    and 1.07 s per call, bit-for-bit the same outputs).

    Parameters
    ----------
    G : casadi.Function
        One sample's step.
    name : str
        Prefix of the functions built.
    args : list of casadi.MX
        ``G``'s inputs: the ``n_acc`` accumulators' starts, then the others
        with ``length`` columns.
    n_acc : int
        Accumulated inputs and outputs (the first ones).
    length : int
        Samples.
    block : int
        Samples per block.

    Returns
    -------
    list of casadi.MX
        The accumulators after the last sample, then the other outputs with
        ``length`` columns.
    """
    nb, rest = divmod(int(length), int(block))
    state, pieces, start = list(args[:n_acc]), [], 0
    for count, size in ((nb, block), (1 if rest else 0, rest)):
        if not count:
            continue
        F = _accumulated(G, size, f"{name}_{size}", n_acc)
        F = _accumulated(F, count, f"{name}_{count}x{size}", n_acc)
        stop = start + count * size
        out = F(*state, *[a[:, start:stop] for a in args[n_acc:]])
        state, start = list(out[:n_acc]), stop
        pieces.append(out[n_acc:])
    return state + [ca.horzcat(*parts) for parts in zip(*pieces)]
