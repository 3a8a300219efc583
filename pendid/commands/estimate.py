"""``pendid estimate CONFIG --out DIR``: extended Kalman filter over every run of a config.

For each run the EKF of :mod:`pendid.estimate` (the model's own discretised
step, Jacobians by CasADi AD, the whole run in one CasADi call) filters the
measured outputs with the recorded input; the parameters are the config's
(preset, overrides) or an identification's ``result.json``
(``estimate.parameters_from``).  Optionally a linear Kalman filter at an
equilibrium runs alongside, and every velocity whose position is measured is
also estimated by seed 002 section 4.1's ``s / (1 + s / 125)``.

Writes, per run (``<run>``: the run's name as a file name), ``<run>.csv``
(time, input, every filtered state and its standard deviation, measured /
predicted / filtered outputs, innovations and their standard deviations,
NIS, and the comparison signals),
``<run>_outputs.png``, ``<run>_velocities.png`` (estimates with ±2σ bands),
``<run>_nis.png`` (NIS against its chi-square band) and, with augmented
states, ``<run>_augmented.png``; and ``estimate.json`` (NIS statistics,
innovation RMS, RMSE against reference states, final augmented estimates,
noise settings, provenance).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from pendid.config import config_model, load_config
from pendid.parameters import config_parameter_values
from pendid.data import Run, column_values, load_runs, read_csv, time_values
from pendid.discretization import Discretization
from pendid.estimate.baseline import derivative_lowpass
from pendid.estimate.config import (
    EstimateConfig,
    build_filter,
    filter_run,
    parse_estimate_config,
    read_parameters_from,
)
from pendid.estimate.ekf import FilterResult
from pendid.io import config_inputs, output_dir, provenance, run_file_stems, write_json, write_text

__all__ = ["run", "run_estimate", "reference_signals"]


def reference_signals(cfg, est: EstimateConfig, index: int, run_: Run, model) -> dict[str, np.ndarray]:
    """``estimate.reference_states`` of one run: state name -> column on the run's time grid.

    The column is read from the run's CSV, mapped as a run's columns are
    (:func:`pendid.data.column_values`: unit, scale, sign, offset) and linearly interpolated onto the run's (windowed,
    resampled) time stamps.
    """
    if not est.reference_states:
        return {}
    run_cfg = cfg.runs[index]
    frame = read_csv(run_.file, f"{cfg.path}: runs[{index}].file", run_cfg.delimiter)
    t_file = time_values(frame, run_cfg, run_.file, index)
    out = {}
    for state, spec in est.reference_states.items():
        values = column_values(frame, spec, run_.file, f"estimate.reference_states.{state}")
        out[state] = np.interp(run_.t, t_file, values)
    return out


def _nis_summary(res: FilterResult, est: EstimateConfig) -> dict:
    lo, hi = res.nis_band(est.nis_confidence)
    below, above = res.nis_outside(est.nis_confidence, start=est.settle_time)
    return {
        "dof": res.dof,
        "band": [lo, hi],
        "confidence": est.nis_confidence,
        "fraction_inside": res.nis_fraction(est.nis_confidence, start=est.settle_time),
        "fraction_below": below,
        "fraction_above": above,
        "mean": res.mean_nis(start=est.settle_time),
    }


def _rmse(a: np.ndarray, b: np.ndarray, keep: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a[keep] - b[keep]) ** 2)))


def run_estimate(config: str | Path, out: str | Path, *, overwrite: bool = False, params=None,
                 figures: bool = True) -> dict:
    """Filter every run of ``config`` and write the result directory ``out`` (see the module docstring).

    ``figures`` False: none drawn, whatever ``estimate.figures`` says (``--no-figures``).
    """
    from pendid import progress

    cfg = load_config(config, params=params)  # params: --params result.json
    est = parse_estimate_config(cfg)
    skipped = est.figures and not figures
    if skipped:
        est = est.model_copy(update={"figures": False})
    model = config_model(cfg)
    p = config_parameter_values(cfg, model)
    p, parameters_file = read_parameters_from(cfg, est, model, p)
    runs = load_runs(cfg, model)
    stems = run_file_stems(cfg, runs)
    plotting = None
    if est.figures:
        from pendid import plotting

    filters: dict = {}
    summary: dict = {
        "model": model.name,
        "preset": cfg.preset or model.default_preset,
        "effects": list(model.effects),
        "parameters": dict(zip(model.parameter_names, p.tolist())),
        "parameters_from": parameters_file,
        "filter": {
            "integrator": Discretization(est.integrator or cfg.simulation.integrator).resolved(model).method,
            "substeps": est.substeps if est.substeps is not None else cfg.simulation.substeps,
            "jit": est.jit,
            "augmented_parameters": list(est.augment_parameters),
            "input_disturbances": list(est.input_disturbance),
            "linear_kf": None if est.linear_kf is None else est.linear_kf.equilibrium,
            "measurement_variance": {k: v.value() for k, v in est.measurement_noise.items()},
        },
        "runs": {},
        **provenance(cfg, runs),
        **({"figures_skipped": True} if skipped else {}),
    }
    with (output_dir(out, overwrite=overwrite, inputs=config_inputs(cfg, runs)) as tmp,
          progress.phase("filtering", total=len(runs), unit="runs") as ph):
        for index, run_ in enumerate(runs):
            key = (round(run_.dt, 12), run_.measured)  # median steps differ in the last digits
            if key not in filters:
                filters[key] = (
                    build_filter(cfg, est, model, p, run_.dt, run_.measured),
                    build_filter(cfg, est, model, p, run_.dt, run_.measured, linear=True) if est.linear_kf else None,
                )
            ekf, lkf = filters[key]
            start = time.perf_counter()
            res = filter_run(ekf, run_, est)
            seconds = time.perf_counter() - start
            res_lin = filter_run(lkf, run_, est) if lkf is not None else None
            refs = reference_signals(cfg, est, index, run_, model)
            direct = ekf.direct_states()
            baseline = {}
            for joint in model.joints:
                for output, state in direct.items():
                    if state == joint.position and joint.velocity in model.state_names:
                        position = run_.y[:, model.output_index(output)]
                        baseline[joint.velocity] = derivative_lowpass(
                            position, run_.dt, cutoff=est.derivative_cutoff, method=est.derivative_discretisation
                        )
            info = _run_summary(run_, est, res, res_lin, refs, baseline, seconds, model.state_names)
            info["noise"] = {
                "measurement_variance": dict(zip(ekf.measured, np.diag(ekf.R).tolist())),
                "process_variance_per_sample": dict(zip(ekf.names, np.diag(ekf.Q).tolist())),
                "input_variance_per_sample": dict(zip(model.input_names, ekf.input_variance.tolist())),
            }
            summary["runs"][run_.name] = info
            _write_csv(tmp / f"{stems[run_.name]}.csv", model, run_, res, res_lin, refs, baseline)
            if est.figures:
                with progress.phase("figures", unit="figures"):  # inside filtering: its detail
                    _figures(plotting, tmp / stems[run_.name], model, run_, est, res, res_lin, refs, baseline, direct)
            ph.update(info=run_.name)
        write_json(tmp / "estimate.json", summary)
    return summary


def _run_summary(run_: Run, est, res: FilterResult, res_lin, refs, baseline, seconds: float, model_states) -> dict:
    keep = run_.t >= run_.t[0] + est.settle_time
    info: dict = {
        "role": run_.role,
        "samples": run_.n_samples,
        "dt": run_.dt,
        "filter_seconds": seconds,
        "diverged": res.diverged,
        "nis": _nis_summary(res, est),
        "innovation_rms": {
            name: float(np.sqrt(np.mean(res.innovation[keep, i] ** 2))) for i, name in enumerate(res.output_names)
        },
        "notes": list(run_.notes),
    }
    if res_lin is not None:
        info["linear_kf"] = {"diverged": res_lin.diverged, "nis": _nis_summary(res_lin, est)}
    augmented = [n for n in res.names if n not in model_states]
    if augmented:
        info["augmented_final"] = {
            name: {"value": float(res.estimate(name)[-1]), "std": float(res.std_of(name)[-1])} for name in augmented
        }
    if refs:
        comparison = {}
        for state, ref in refs.items():
            entry = {"ekf": _rmse(res.estimate(state), ref, keep)}
            if res_lin is not None:
                entry["linear_kf"] = _rmse(res_lin.estimate(state), ref, keep)
            if state in baseline:
                entry["derivative_lowpass"] = _rmse(baseline[state], ref, keep)
            comparison[state] = entry
        info["rmse_against_reference"] = comparison
    return info


def _write_csv(path: Path, model, run_: Run, res: FilterResult, res_lin, refs, baseline) -> None:
    header = ["t"] + list(model.input_names)
    cols = [run_.t, *run_.u.T]
    for i, name in enumerate(res.names):
        header += [name, f"{name}_std"]
        cols += [res.x[:, i], res.std[:, i]]
    for i, name in enumerate(res.output_names):
        header += [f"{name}_measured", f"{name}_predicted", f"{name}_filtered", f"{name}_innovation", f"{name}_innovation_std"]
        cols += [res.y[:, i], res.y_pred[:, i], res.y_est[:, i], res.innovation[:, i], res.innovation_std[:, i]]
    header.append("nis")
    cols.append(res.nis)
    if res_lin is not None:
        for i, name in enumerate(res_lin.names):
            header += [f"{name}_lkf", f"{name}_lkf_std"]
            cols += [res_lin.x[:, i], res_lin.std[:, i]]
        header.append("nis_lkf")
        cols.append(res_lin.nis)
    for state, values in baseline.items():
        header.append(f"{state}_derivative_lowpass")
        cols.append(values)
    for state, values in refs.items():
        header.append(f"{state}_reference")
        cols.append(values)
    table = np.column_stack(cols)
    lines = [",".join(header)]
    lines += [",".join(f"{v:.10g}" for v in row) for row in table]
    write_text(path, "\n".join(lines) + "\n")


def _figures(plotting, stem: Path, model, run_: Run, est, res: FilterResult, res_lin, refs, baseline, direct) -> None:
    """The figures of one run, written to ``<stem>_outputs.png`` etc. (``stem``: result directory / run's file stem)."""
    title = f"{model.name}: {run_.name}"
    # measured and filtered outputs (all model outputs; unmeasured columns NaN)
    y_est = np.full((run_.n_samples, model.ny), np.nan)
    y_est[:, [model.output_index(n) for n in res.output_names]] = res.y_est
    curves = {"EKF (filtered)": y_est}
    if res_lin is not None:
        y_lin = np.full_like(y_est, np.nan)
        y_lin[:, [model.output_index(n) for n in res_lin.output_names]] = res_lin.y_est
        curves["linear KF"] = y_lin
    fig = plotting.plot_measured_vs_simulated(
        run_.t, run_.y, curves, model.output_names, [s.unit for s in model.outputs],
        title=f"{title}: measured and estimated outputs", u=run_.u, input_names=model.input_names,
        input_units=[s.unit for s in model.inputs], role=run_.role,
    )
    plotting.save(fig, stem.with_name(f"{stem.name}_outputs.png"))
    # states the outputs do not read directly: velocities (and any other hidden state)
    hidden = [s for s in model.state_names if s not in direct.values()]
    if hidden:
        idx = [res.index(s) for s in hidden]
        others = {}
        for label, source in (("reference", refs), ("s/(1+s/125)" if est.derivative_cutoff == 125.0 else "derivative low-pass", baseline)):
            if any(s in source for s in hidden):
                others[label] = np.column_stack([source.get(s, np.full(run_.n_samples, np.nan)) for s in hidden])
        if res_lin is not None:
            others["linear KF"] = res_lin.x[:, idx]
        fig = plotting.plot_estimates_with_bands(
            run_.t, res.x[:, idx], res.std[:, idx], hidden, [res.units[i] for i in idx],
            title=f"{title}: estimated states, ±2σ", others=others,
        )
        plotting.save(fig, stem.with_name(f"{stem.name}_velocities.png"))
    augmented = [n for n in res.names if n not in model.state_names]
    if augmented:
        idx = [res.index(n) for n in augmented]
        fig = plotting.plot_estimates_with_bands(
            run_.t, res.x[:, idx], res.std[:, idx], augmented, [res.units[i] for i in idx],
            title=f"{title}: augmented states, ±2σ",
        )
        plotting.save(fig, stem.with_name(f"{stem.name}_augmented.png"))
    nis = {"EKF": res.nis}
    fractions = {"EKF": res.nis_fraction(est.nis_confidence)}
    if res_lin is not None:
        nis["linear KF"] = res_lin.nis
        fractions["linear KF"] = res_lin.nis_fraction(est.nis_confidence)
    fig = plotting.plot_nis(
        run_.t, nis, res.nis_band(est.nis_confidence), title=f"{title}: NIS ({res.dof} output{'s' if res.dof > 1 else ''})",
        confidence=est.nis_confidence, fractions=fractions,
    )
    plotting.save(fig, stem.with_name(f"{stem.name}_nis.png"))


def run(args: argparse.Namespace) -> int:
    summary = run_estimate(args.config, args.out, overwrite=args.overwrite, params=args.params,
                           figures=not getattr(args, "no_figures", False))
    for name, info in summary["runs"].items():
        nis = info["nis"]
        text = (
            f"{name} ({info['samples']} samples): NIS inside its {100 * nis['confidence']:g} % band "
            f"{100 * nis['fraction_inside']:.1f} % ({100 * nis['fraction_below']:.1f} % below, "
            f"{100 * nis['fraction_above']:.1f} % above; mean {nis['mean']:.3g}, {nis['dof']} dof)"
        )
        if "linear_kf" in info:
            text += f"; linear KF {100 * info['linear_kf']['nis']['fraction_inside']:.1f} %"
        for state, entry in info.get("rmse_against_reference", {}).items():
            text += "; RMSE " + state + " " + ", ".join(f"{k} {v:.4g}" for k, v in entry.items())
        if info["diverged"]:
            text += " DIVERGED"
        print(text)
    print(f"wrote {args.out}")
    return 0
