"""Benchmark pendid's identification against the fit a user would otherwise write.

The problem (issue 3, "Speed"): the Furuta model (``pendid.get_model("furuta")``,
preset ``srv02_seed003`` as the truth) on 10 000 samples at 500 Hz (20 s of
voltage pulses from the hanging position, 4096-count encoders), 7 free
parameters ``Rm, lp, r, Jp, Jarm, Br, Bp`` started 15-30 % off.  ``mp`` and
``km`` stay fixed: with them free the fit has a flat direction (a common scale
of the equations, and ``km`` acting like ``Br``; see pendid/models/furuta.py,
"Identifiability").

- **pendid**: ``Identifier(...).fit(runs)`` with the bounded Gauss-Newton solver,
  single shooting, RK4 with 4 sub-steps per sample; wall time of the whole fit
  (problem set-up, solve, covariance, simulation of the result), with the
  one-time JIT compilation of the residual/Jacobian functions timed apart
  (a first fit compiles, the timed fits reuse it); with ``identify.threads``
  1 and 2 (``--threads``): the Jacobian chunks of the run evaluated in
  parallel (on two threads a piece of consecutive chunks each, the second
  started by a rollout: :mod:`pendid.identify.pieces`), the result the same
  to the last bit (checked).  The time inside the compiled kernel (Jacobian
  chunks and rollout chunks, :class:`KernelTimer`) is reported against the
  whole fit.
- **numba peer** (when numba is installed: ``pip install "pendid[bench]"``): the same
  ``least_squares`` over the baseline's RK4 compiled with numba ``@njit``,
  the strongest peer a user would write without automatic differentiation;
  timed like pendid (best of ``--repeats``, after a first call compiles it).
- **JAX peer** (when jax is installed, the same extra): the same equations and
  RK4 as ``jax.jit`` + ``lax.scan``, the Jacobian by ``jax.jacfwd``, and the
  same ``least_squares`` (trf) with it; timed like the others after a first
  fit compiles it.
- **baseline**: ``scipy.optimize.least_squares`` (``trf``, finite-difference
  Jacobian ``2-point``) on the same weighted residuals, over a hand-written
  numpy/math RK4 simulation of the same equations with the same 4 sub-steps,
  started from the same point, with the same bounds and parameter scaling.

All must reach the same final cost (relative difference 1e-6); the script
prints a markdown table (wall and CPU time, the spread over the repeats, the
load average) and exits non-zero if they do not.  ``--scaling`` also times
pendid from 1 000 to 100 000 samples.

Usage::

    python scripts/bench_identify.py            # 10 000 samples, pendid (1 and 2 threads) vs the peers
    python scripts/bench_identify.py --scaling  # plus 1 000 ... 100 000 samples
    python scripts/bench_identify.py --no-baseline --scaling
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

import pendid
from pendid.config import IdentifyConfig, ParameterConfig
from pendid.data import Run
from pendid.identify import Identifier, output_weights
from pendid.simulate import simulate

FREE = ["Rm", "lp", "r", "Jp", "Jarm", "Br", "Bp"]
START_FACTOR = {"Rm": 1.2, "lp": 0.85, "r": 1.15, "Jp": 1.25, "Jarm": 0.8, "Br": 1.3, "Bp": 0.7}
DT = 0.002  # s, 500 Hz (seed 002 §1.4.2)
SUBSTEPS = 4
ENCODER = 2 * math.pi / 4096  # rad per count (seed 002 §1.4.2)


def make_run(model, p_true: np.ndarray, n: int, seed: int = 3) -> Run:
    """Voltage pulses of 2-3 V, 0.1 s long, every 1.5 s, alternating sign, from hanging at rest."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    u = np.zeros(n)
    period = int(round(1.5 / DT))
    width = int(round(0.1 / DT))
    for k, start in enumerate(range(int(0.5 / DT), n, period)):
        u[start : start + width] = (-1) ** k * rng.uniform(2.0, 3.0)
    x0 = np.array([0.0, math.pi, 0.0, 0.0])
    sim = simulate(model, p_true, x0, u[:, None], DT, method="rk4", substeps=SUBSTEPS)
    y = np.round(sim.y / ENCODER) * ENCODER + 0.3 * ENCODER * rng.standard_normal(sim.y.shape)
    return Run(
        name=f"pulses_{n}", role="train", file=Path(f"pulses_{n}.csv"), sha256="-", dt=DT, t=t,
        u=u[:, None], y=y, measured=("theta", "alpha"), x0=x0,
    )


# ----------------------------------------------------------------- the baseline
def _furuta_rhs(th, a, thd, ad, V, pv):
    """The Furuta equations (pendid/models/furuta.py) in plain math; ``pv`` from :func:`_constants`."""
    gain, Kg, km, mp, lp, r, D22, Jarm, Br, Bp, g = pv
    sa, ca = math.sin(a), math.cos(a)
    D11 = Jarm + mp * r * r + mp * lp * lp * sa * sa
    D12 = -mp * lp * r * ca
    tau_m = gain * (V - Kg * km * thd)
    h1 = tau_m - Br * thd - 2.0 * mp * lp * lp * sa * ca * thd * ad - mp * lp * r * sa * ad * ad
    h2 = -Bp * ad + mp * lp * lp * sa * ca * thd * thd + mp * g * lp * sa
    det = D11 * D22 - D12 * D12
    return thd, ad, (D22 * h1 - D12 * h2) / det, (D11 * h2 - D12 * h1) / det


def _constants(p: dict) -> tuple:
    """The right-hand side's constants from the parameters, computed once per simulation."""
    gain = p["eta_g"] * p["Kg"] * p["eta_m"] * p["kt"] / p["Rm"]
    D22 = p["Jp"] + p["mp"] * p["lp"] ** 2
    return tuple(float(v) for v in (gain, p["Kg"], p["km"], p["mp"], p["lp"], p["r"], D22, p["Jarm"], p["Br"],
                                    p["Bp"], 9.81))


def _rk4_loop(f):
    """The RK4 simulation over a run with ``substeps`` steps per sample, of the right-hand side ``f``.

    One body for both peers: run by the interpreter (the baseline) or compiled
    with ``f`` by numba (:func:`numba_simulator`).
    """

    def run(pv, x0, u, dt, substeps):
        n = len(u)
        y = np.empty((n, 2))
        th, a, thd, ad = float(x0[0]), float(x0[1]), float(x0[2]), float(x0[3])
        h = dt / substeps
        for k in range(n):
            y[k, 0], y[k, 1] = th, a
            V = float(u[k])
            for _ in range(substeps):
                k1 = f(th, a, thd, ad, V, pv)
                k2 = f(th + h / 2 * k1[0], a + h / 2 * k1[1], thd + h / 2 * k1[2], ad + h / 2 * k1[3], V, pv)
                k3 = f(th + h / 2 * k2[0], a + h / 2 * k2[1], thd + h / 2 * k2[2], ad + h / 2 * k2[3], V, pv)
                k4 = f(th + h * k3[0], a + h * k3[1], thd + h * k3[2], ad + h * k3[3], V, pv)
                th += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
                a += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
                thd += h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
                ad += h / 6 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
            if not (math.isfinite(th) and math.isfinite(a)):
                y[k:] = np.nan
                break
        return y

    return run


_python_run = _rk4_loop(_furuta_rhs)


def baseline_simulate(p: dict, x0: np.ndarray, u: np.ndarray, dt: float, substeps: int) -> np.ndarray:
    """RK4 simulation of the Furuta equations in plain numpy/math, run by the interpreter."""
    return _python_run(_constants(p), np.asarray(x0, dtype=float), np.asarray(u, dtype=float), float(dt), int(substeps))


def numba_simulator():
    """:func:`baseline_simulate`'s code compiled by numba (``@njit``), or None without numba (``pip install numba``).

    The same equations, loop and RK4 as the baseline, as a capable user would
    compile them: the peer of the issue's table (numba RK4 + scipy ``trf``
    with finite differences).
    """
    try:
        from numba import njit
    except ImportError:
        return None
    run = njit(_rk4_loop(njit(_furuta_rhs)))

    def simulate_numba(p: dict, x0: np.ndarray, u: np.ndarray, dt: float, substeps: int) -> np.ndarray:
        return run(_constants(p), np.asarray(x0, dtype=float), np.ascontiguousarray(u, dtype=float), float(dt),
                   int(substeps))

    return simulate_numba


def jax_functions(model, run: Run, p_start: np.ndarray, weights: np.ndarray):
    """The JAX peer's residuals and Jacobian over the scaled free parameters, or None without JAX (``pip install jax``).

    The same equations (:func:`_furuta_rhs` written on ``jax.numpy``), RK4 with
    the same sub-steps as ``lax.scan`` over the samples, compiled with
    ``jax.jit``; the Jacobian by forward-mode AD (``jax.jacfwd``), compiled too.
    In float64 (``jax_enable_x64``).  Returns ``(residuals, jacobian)``, numpy in
    and out, non-finite residuals replaced by 1e6 as in :func:`baseline_fit`.
    """
    try:
        import jax
    except ImportError:
        return None
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    names = model.parameter_names
    base = dict(zip(names, p_start))
    scale = np.array([abs(base[n]) for n in FREE])
    sw = jnp.asarray(np.sqrt(weights))
    y_meas, u = jnp.asarray(run.y), jnp.asarray(run.u[:, 0])
    x0 = jnp.asarray(run.x0, dtype=float)
    h = run.dt / SUBSTEPS
    fixed = {n: float(v) for n, v in base.items()}

    def rhs(x, V, pv):
        gain, Kg, km, mp, lp, r, D22, Jarm, Br, Bp, g = pv
        th, a, thd, ad = x
        sa, ca_ = jnp.sin(a), jnp.cos(a)
        D11 = Jarm + mp * r * r + mp * lp * lp * sa * sa
        D12 = -mp * lp * r * ca_
        tau_m = gain * (V - Kg * km * thd)
        h1 = tau_m - Br * thd - 2.0 * mp * lp * lp * sa * ca_ * thd * ad - mp * lp * r * sa * ad * ad
        h2 = -Bp * ad + mp * lp * lp * sa * ca_ * thd * thd + mp * g * lp * sa
        det = D11 * D22 - D12 * D12
        return jnp.stack([thd, ad, (D22 * h1 - D12 * h2) / det, (D11 * h2 - D12 * h1) / det])

    def residuals(theta):
        p = dict(fixed)
        p.update(zip(FREE, theta * scale))
        gain = p["eta_g"] * p["Kg"] * p["eta_m"] * p["kt"] / p["Rm"]
        pv = (gain, p["Kg"], p["km"], p["mp"], p["lp"], p["r"], p["Jp"] + p["mp"] * p["lp"] ** 2, p["Jarm"],
              p["Br"], p["Bp"], 9.81)

        def sample(x, V):
            y = x[:2]
            for _ in range(SUBSTEPS):
                k1 = rhs(x, V, pv)
                k2 = rhs(x + h / 2 * k1, V, pv)
                k3 = rhs(x + h / 2 * k2, V, pv)
                k4 = rhs(x + h * k3, V, pv)
                x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            return x, y

        _, y = jax.lax.scan(sample, x0, u)
        return ((y_meas - y) * sw).ravel()

    res_jit, jac_jit = jax.jit(residuals), jax.jit(jax.jacfwd(residuals))

    def fun(theta):
        r = np.asarray(res_jit(jnp.asarray(theta)))
        return np.where(np.isfinite(r), r, 1e6)

    def jac(theta):
        J = np.asarray(jac_jit(jnp.asarray(theta)))
        return np.where(np.isfinite(J), J, 0.0)

    return fun, jac


def jax_fit(model, run: Run, p_start: np.ndarray, funs):
    """``least_squares`` (trf, the JAX Jacobian) from the baseline's start, bounds and scaling."""
    fun, jac = funs
    names = model.parameter_names
    base = dict(zip(names, p_start))
    scale = np.array([abs(base[n]) for n in FREE])
    lower = np.array([model.parameter(n).lower for n in FREE]) / scale
    upper = np.array([model.parameter(n).upper for n in FREE]) / scale
    t0, c0 = time.perf_counter(), time.process_time()
    sol = least_squares(fun, np.ones(len(FREE)), jac=jac, method="trf", bounds=(lower, upper),
                        ftol=1e-12, xtol=1e-12, gtol=1e-12, max_nfev=2000)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"time": wall, "cpu": cpu, "cost": float(sol.fun @ sol.fun), "nfev": sol.nfev, "njev": sol.njev,
            "status": sol.message, "values": sol.x * scale}


def baseline_fit(model, run: Run, p_start: np.ndarray, weights: np.ndarray, simulator=None):
    """``least_squares`` (trf, 2-point finite differences) over ``simulator`` (default :func:`baseline_simulate`)."""
    simulator = simulator or baseline_simulate
    names = model.parameter_names
    base = dict(zip(names, p_start))
    scale = np.array([abs(base[n]) for n in FREE])
    lower = np.array([model.parameter(n).lower for n in FREE]) / scale
    upper = np.array([model.parameter(n).upper for n in FREE]) / scale
    sw = np.sqrt(weights)
    calls = [0]

    def residuals(theta):
        calls[0] += 1
        p = dict(base)
        p.update(zip(FREE, theta * scale))
        y = simulator(p, run.x0, run.u[:, 0], run.dt, SUBSTEPS)
        res = ((run.y - y) * sw).ravel()
        return np.where(np.isfinite(res), res, 1e6)

    t0, c0 = time.perf_counter(), time.process_time()
    sol = least_squares(
        residuals, np.ones(len(FREE)), jac="2-point", method="trf", bounds=(lower, upper),
        ftol=1e-12, xtol=1e-12, gtol=1e-12, max_nfev=2000,
    )
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    p = dict(base)
    p.update(zip(FREE, sol.x * scale))
    return {"time": wall, "cpu": cpu, "cost": float(sol.fun @ sol.fun), "nfev": calls[0], "njev": sol.njev,
            "status": sol.message, "values": np.array([p[n] for n in FREE])}


# ----------------------------------------------------------------- pendid
class KernelTimer:
    """Time spent inside pendid's compiled chunk functions (Jacobian chunks and residual rollouts), s.

    Wraps :meth:`pendid.identify.chunks.ChunkFunctions.call_jacobian` and
    ``call_residual`` while active (``with KernelTimer() as k: ...``): ``k.jacobian``
    and ``k.residual`` are the seconds summed over the calls (over every thread:
    CPU time of the kernel, not wall time, when chunks run in parallel), ``k.calls``
    their numbers.  The rest of a fit's time is the overhead around the kernel.
    """

    def __enter__(self):
        from pendid.identify.chunks import ChunkFunctions

        self.cls, self.saved = ChunkFunctions, (ChunkFunctions.call_jacobian, ChunkFunctions.call_residual)
        self.jacobian = self.residual = 0.0
        self.calls = {"jacobian": 0, "residual": 0}
        lock = __import__("threading").Lock()

        def timed(fun, which):
            def call(obj, *args):
                t0 = time.perf_counter()
                out = fun(obj, *args)
                with lock:
                    setattr(self, which, getattr(self, which) + time.perf_counter() - t0)
                    self.calls[which] += 1
                return out

            return call

        ChunkFunctions.call_jacobian = timed(self.saved[0], "jacobian")
        ChunkFunctions.call_residual = timed(self.saved[1], "residual")
        return self

    def __exit__(self, *exc):
        self.cls.call_jacobian, self.cls.call_residual = self.saved
        return False


def pendid_fit(model, run: Run, p_start: np.ndarray, *, jit=True, tolerance=1e-12, threads=None):
    """One timed pendid fit: wall time of ``Identifier.fit`` and the time inside its compiled kernel."""
    params = {n: ParameterConfig(value=float(p_start[model.parameter_index(n)]), free=True) for n in FREE}
    extra = {} if threads is None else {"threads": threads}
    opts = IdentifyConfig(solver="gauss_newton", shooting="single", weights="auto", tolerance=tolerance, **extra)
    with KernelTimer() as kernel:
        t0, c0 = time.perf_counter(), time.process_time()
        est = Identifier(model, parameters=params, preset="srv02_seed003", options=opts, jit=jit).fit([run])
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    res = est.result_
    return {"time": wall, "cpu": cpu, "solve": res.solve_time, "compile": res.compile_time, "cost": res.cost,
            "iterations": res.iterations, "evaluations": res.evaluations, "status": res.status,
            "values": np.array([res.value(n) for n in FREE]), "jit": res.jit,
            "kernel": kernel.jacobian + kernel.residual, "kernel_jacobian": kernel.jacobian,
            "kernel_residual": kernel.residual, "kernel_calls": dict(kernel.calls)}


def _best(fits: list[dict]) -> dict:
    """The fastest of repeated fits, with the spread of their wall times (``spread``: slowest / fastest)."""
    best = dict(min(fits, key=lambda r: r["time"]))
    best["spread"] = max(r["time"] for r in fits) / best["time"]
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=10_000)
    ap.add_argument("--scaling", action="store_true", help="also time pendid on 1 000 ... 100 000 samples")
    ap.add_argument("--no-baseline", action="store_true", help="skip the (slow) scipy baseline")
    ap.add_argument("--no-numba", action="store_true", help="skip the numba peer (also skipped without numba)")
    ap.add_argument("--no-jax", action="store_true", help="skip the JAX peer (also skipped without jax)")
    ap.add_argument("--threads", default="1,2", help="pendid's identify.threads to time, comma-separated")
    ap.add_argument("--repeats", type=int, default=3, help="timed fits of each method (best is reported)")
    args = ap.parse_args(argv)
    repeats = max(1, args.repeats)

    model = pendid.get_model("furuta")
    p_true = model.parameter_vector("srv02_seed003")
    p_start = p_true.copy()
    for n, f in START_FACTOR.items():
        p_start[model.parameter_index(n)] *= f
    print(f"pendid {pendid.__version__}, Python {platform.python_version()}, {platform.machine()}, "
          f"CPU cores: {os.cpu_count()}, load average at the start: {os.getloadavg()[0]:.2f}")
    run = make_run(model, p_true, args.samples)
    weights = output_weights(model, [run], "auto")

    # sanity: the baseline simulates the same model as pendid
    ref = simulate(model, p_start, run.x0, run.u, DT, method="rk4", substeps=SUBSTEPS).y
    mine = baseline_simulate(dict(zip(model.parameter_names, p_start)), run.x0, run.u[:, 0], DT, SUBSTEPS)
    print(f"baseline vs pendid simulation: max |diff| = {np.max(np.abs(ref - mine)):.2e} rad")

    rows, firsts, pendid_rows = [], {}, {}
    for th in [int(t) for t in args.threads.split(",") if t.strip()]:
        firsts[th] = pendid_fit(model, run, p_start, threads=th)  # compiles (or loads) this structure's functions
        best = pendid_rows[th] = _best([pendid_fit(model, run, p_start, threads=th) for _ in range(repeats)])
        rows.append((f"pendid (bounded Gauss-Newton, CasADi AD, JIT), {th} thread{'s' if th > 1 else ''}", best,
                     f"{best['iterations']} iterations, {best['evaluations']} simulations"))
    ref_fit = pendid_rows[min(pendid_rows)]
    ok = True
    peers = {}
    simulate_numba = None if args.no_numba else numba_simulator()
    if simulate_numba is not None:
        pd = dict(zip(model.parameter_names, p_start))
        print(f"numba vs pendid simulation: max |diff| = "
              f"{np.max(np.abs(ref - simulate_numba(pd, run.x0, run.u[:, 0], DT, SUBSTEPS))):.2e} rad")
        baseline_fit(model, run, p_start, weights[[0, 1]], simulate_numba)  # numba compiles on the first call
        peers["numba"] = _best([baseline_fit(model, run, p_start, weights[[0, 1]], simulate_numba)
                                for _ in range(repeats)])
        rows.append(("numba @njit RK4 + scipy least_squares trf, 2-point FD", peers["numba"],
                     f"{peers['numba']['njev']} Jacobians, {peers['numba']['nfev']} simulations"))
    funs = None if args.no_jax else jax_functions(model, run, p_start, weights[[0, 1]])
    if funs is not None:
        jax_fit(model, run, p_start, funs)  # jax compiles on the first calls
        peers["jax"] = _best([jax_fit(model, run, p_start, funs) for _ in range(repeats)])
        rows.append(("JAX jit lax.scan RK4 + jacfwd + scipy least_squares trf", peers["jax"],
                     f"{peers['jax']['njev']} Jacobians, {peers['jax']['nfev']} simulations"))
    if not args.no_baseline:
        print("running the scipy baseline (takes a while) ...", flush=True)
        peers["baseline"] = baseline_fit(model, run, p_start, weights[[0, 1]])
        peers["baseline"]["spread"] = 1.0
        rows.append(("scipy least_squares trf, 2-point FD, numpy RK4 (one fit)", peers["baseline"],
                     f"{peers['baseline']['njev']} Jacobians, {peers['baseline']['nfev']} simulations"))
    for fit in list(peers.values()) + list(pendid_rows.values()):
        ok = ok and abs(fit["cost"] - ref_fit["cost"]) / ref_fit["cost"] <= 1e-6
    print()
    print(f"Furuta model, {args.samples} samples at {1 / DT:.0f} Hz, {len(FREE)} free parameters "
          f"({', '.join(FREE)}), RK4 with {SUBSTEPS} sub-steps; best of {repeats} fits, spread = slowest / fastest; "
          f"load average at the end: {os.getloadavg()[0]:.2f}")
    print()
    print("| method | wall time (s) | CPU time (s) | spread | wall time / pendid 1 thread | final cost | work | stop |")
    print("|---|---:|---:|---:|---:|---:|---|---|")
    for name, r, work in rows:
        print(f"| {name} | {r['time']:.3f} | {r['cpu']:.3f} | {r['spread']:.2f} | {r['time'] / ref_fit['time']:.2f} "
              f"| {r['cost']:.9g} | {work} | {r['status']} |")
    print()
    for th, best in pendid_rows.items():
        ratio = f"whole fit / kernel = {best['time'] / best['kernel']:.2f}; " if th == 1 else ""
        print(f"pendid, {th} thread(s): JIT compilation {firsts[th]['compile']:.2f} s (first fit, wall "
              f"{firsts[th]['time']:.2f} s); solver alone {best['solve']:.3f} s; inside the compiled kernel "
              f"{best['kernel']:.3f} s (summed over threads: {best['kernel_calls']['jacobian']} Jacobian chunks "
              f"{best['kernel_jacobian']:.3f} s, {best['kernel_calls']['residual']} rollout chunks "
              f"{best['kernel_residual']:.3f} s); {ratio}identical to 1 thread: "
              f"{bool(np.array_equal(best['values'], ref_fit['values']) and best['cost'] == ref_fit['cost'])}")
    fastest = min(pendid_rows.values(), key=lambda r: r["time"])
    for name, peer in peers.items():
        print(f"{name} / pendid: wall time {peer['time'] / fastest['time']:.2f} (pendid's fastest), CPU time "
              f"{peer['cpu'] / ref_fit['cpu']:.2f} (pendid 1 thread; above 1: pendid faster); "
              f"relative cost difference {abs(peer['cost'] - ref_fit['cost']) / ref_fit['cost']:.1e}")
    print(f"final costs within 1e-6: {'ok' if ok else 'NO'}")
    if "baseline" in peers:
        print("identified (pendid / baseline / truth):")
        for i, n in enumerate(FREE):
            print(f"  {n:>5}: {ref_fit['values'][i]:.6g} / {peers['baseline']['values'][i]:.6g} / "
                  f"{p_true[model.parameter_index(n)]:.6g}")
    if args.scaling:
        print()
        print("| samples | pendid wall time (s) | iterations | time per iteration (ms) | per iteration and sample (us) |")
        print("|---:|---:|---:|---:|---:|")
        for n in (1_000, 3_000, 10_000, 30_000, 100_000):
            r = make_run(model, p_true, n)
            pendid_fit(model, r, p_start)  # compiles a new chunk length if needed
            res = min((pendid_fit(model, r, p_start) for _ in range(repeats)), key=lambda x: x["time"])
            per_it = res["time"] / max(res["iterations"], 1)
            print(f"| {n} | {res['time']:.3f} | {res['iterations']} | {1e3 * per_it:.1f} | {1e6 * per_it / n:.2f} |")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
