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
  (a first fit compiles, the timed fits reuse it).
- **numba peer** (when numba is installed: ``pip install numba``): the same
  ``least_squares`` over the baseline's RK4 compiled with numba ``@njit``,
  the strongest peer a user would write without automatic differentiation;
  timed like pendid (best of ``--repeats``, after a first call compiles it).
- **baseline**: ``scipy.optimize.least_squares`` (``trf``, finite-difference
  Jacobian ``2-point``) on the same weighted residuals, over a hand-written
  numpy/math RK4 simulation of the same equations with the same 4 sub-steps,
  started from the same point, with the same bounds and parameter scaling.

Both must reach the same final cost (relative difference 1e-6); the script
prints a markdown table and exits non-zero if they do not.  ``--scaling``
also times pendid from 1 000 to 100 000 samples.

Usage::

    python scripts/bench_identify.py            # 10 000 samples, pendid vs baseline
    python scripts/bench_identify.py --scaling  # plus 1 000 ... 100 000 samples
    python scripts/bench_identify.py --no-baseline --scaling
"""

from __future__ import annotations

import argparse
import math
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

    t0 = time.perf_counter()
    sol = least_squares(
        residuals, np.ones(len(FREE)), jac="2-point", method="trf", bounds=(lower, upper),
        ftol=1e-12, xtol=1e-12, gtol=1e-12, max_nfev=2000,
    )
    wall = time.perf_counter() - t0
    p = dict(base)
    p.update(zip(FREE, sol.x * scale))
    return {"time": wall, "cost": float(sol.fun @ sol.fun), "nfev": calls[0], "njev": sol.njev,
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
        t0 = time.perf_counter()
        est = Identifier(model, parameters=params, preset="srv02_seed003", options=opts, jit=jit).fit([run])
        wall = time.perf_counter() - t0
    res = est.result_
    return {"time": wall, "solve": res.solve_time, "compile": res.compile_time, "cost": res.cost,
            "iterations": res.iterations, "evaluations": res.evaluations, "status": res.status,
            "values": np.array([res.value(n) for n in FREE]), "jit": res.jit,
            "kernel": kernel.jacobian + kernel.residual, "kernel_jacobian": kernel.jacobian,
            "kernel_residual": kernel.residual, "kernel_calls": dict(kernel.calls)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=10_000)
    ap.add_argument("--scaling", action="store_true", help="also time pendid on 1 000 ... 100 000 samples")
    ap.add_argument("--no-baseline", action="store_true", help="skip the (slow) scipy baseline")
    ap.add_argument("--no-numba", action="store_true", help="skip the numba peer (also skipped without numba)")
    ap.add_argument("--repeats", type=int, default=3, help="timed pendid fits (best is reported)")
    args = ap.parse_args(argv)

    model = pendid.get_model("furuta")
    p_true = model.parameter_vector("srv02_seed003")
    p_start = p_true.copy()
    for n, f in START_FACTOR.items():
        p_start[model.parameter_index(n)] *= f
    print(f"pendid {pendid.__version__}, Python {platform.python_version()}, {platform.machine()}, "
          f"CPU cores: {__import__('os').cpu_count()}")
    run = make_run(model, p_true, args.samples)
    weights = output_weights(model, [run], "auto")

    # sanity: the baseline simulates the same model as pendid
    ref = simulate(model, p_start, run.x0, run.u, DT, method="rk4", substeps=SUBSTEPS).y
    mine = baseline_simulate(dict(zip(model.parameter_names, p_start)), run.x0, run.u[:, 0], DT, SUBSTEPS)
    print(f"baseline vs pendid simulation: max |diff| = {np.max(np.abs(ref - mine)):.2e} rad")

    first = pendid_fit(model, run, p_start)
    timed = [pendid_fit(model, run, p_start) for _ in range(max(1, args.repeats))]
    best = min(timed, key=lambda r: r["time"])
    rows = [
        ("pendid (bounded Gauss-Newton, CasADi AD, JIT)", best["time"], best["cost"],
         f"{best['iterations']} iterations, {best['evaluations']} simulations", best["status"]),
    ]
    ok = True
    simulate_numba = None if args.no_numba else numba_simulator()
    if simulate_numba is not None:
        pd = dict(zip(model.parameter_names, p_start))
        print(f"numba vs pendid simulation: max |diff| = "
              f"{np.max(np.abs(ref - simulate_numba(pd, run.x0, run.u[:, 0], DT, SUBSTEPS))):.2e} rad")
        baseline_fit(model, run, p_start, weights[[0, 1]], simulate_numba)  # numba compiles on the first call
        peer = min((baseline_fit(model, run, p_start, weights[[0, 1]], simulate_numba)
                    for _ in range(max(1, args.repeats))), key=lambda r: r["time"])
        rows.append(("numba @njit RK4 + scipy least_squares trf, 2-point FD", peer["time"], peer["cost"],
                     f"{peer['njev']} Jacobians, {peer['nfev']} simulations", peer["status"]))
        ok = ok and abs(peer["cost"] - best["cost"]) / best["cost"] <= 1e-6
    if not args.no_baseline:
        print("running the scipy baseline (takes a while) ...", flush=True)
        base = baseline_fit(model, run, p_start, weights[[0, 1]])
        rows.append(("scipy least_squares trf, 2-point FD, numpy RK4", base["time"], base["cost"],
                     f"{base['njev']} Jacobians, {base['nfev']} simulations", base["status"]))
        rel = abs(base["cost"] - best["cost"]) / best["cost"]
        ok = ok and rel <= 1e-6
    print()
    print(f"Furuta model, {args.samples} samples at {1 / DT:.0f} Hz, {len(FREE)} free parameters "
          f"({', '.join(FREE)}), RK4 with {SUBSTEPS} sub-steps")
    print()
    print("| method | wall time (s) | final cost | work | stop |")
    print("|---|---:|---:|---|---|")
    for name, t, c, work, st in rows:
        print(f"| {name} | {t:.3f} | {c:.9g} | {work} | {st} |")
    print()
    print(f"pendid one-time JIT compilation: {first['compile']:.2f} s (first fit, wall {first['time']:.2f} s); "
          f"solver alone: {best['solve']:.3f} s")
    print(f"where pendid's fit goes: compiled kernel {best['kernel']:.3f} s ({best['kernel_calls']['jacobian']} "
          f"Jacobian chunks {best['kernel_jacobian']:.3f} s, {best['kernel_calls']['residual']} rollout chunks "
          f"{best['kernel_residual']:.3f} s), the rest {best['time'] - best['kernel']:.3f} s; "
          f"whole fit / kernel = {best['time'] / best['kernel']:.2f} (target 1.5)")
    if simulate_numba is not None:
        print(f"numba peer / pendid wall time: {peer['time'] / best['time']:.2f} (above 1: pendid faster); "
              f"relative cost difference {abs(peer['cost'] - best['cost']) / best['cost']:.1e}")
    if not args.no_baseline:
        print(f"speed-up: {base['time'] / best['time']:.0f}x; relative cost difference "
              f"{abs(base['cost'] - best['cost']) / best['cost']:.1e} ({'ok' if ok else 'NOT within 1e-6'})")
        print("identified (pendid / baseline / truth):")
        for i, n in enumerate(FREE):
            print(f"  {n:>5}: {best['values'][i]:.6g} / {base['values'][i]:.6g} / {p_true[model.parameter_index(n)]:.6g}")
    if args.scaling:
        print()
        print("| samples | pendid wall time (s) | iterations | time per iteration (ms) | per iteration and sample (us) |")
        print("|---:|---:|---:|---:|---:|")
        for n in (1_000, 3_000, 10_000, 30_000, 100_000):
            r = make_run(model, p_true, n)
            pendid_fit(model, r, p_start)  # compiles a new chunk length if needed
            res = min((pendid_fit(model, r, p_start) for _ in range(max(1, args.repeats))), key=lambda x: x["time"])
            per_it = res["time"] / max(res["iterations"], 1)
            print(f"| {n} | {res['time']:.3f} | {res['iterations']} | {1e3 * per_it:.1f} | {1e6 * per_it / n:.2f} |")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
