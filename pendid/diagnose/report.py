"""diagnosis.md and diagnosis.html from diagnosis.json, and the figures of a diagnosis.

The Markdown is a function of the JSON dict and the figure file names, so a
report can be re-rendered without rerunning the diagnosis; the HTML is
:func:`pendid.report.render_html` of the Markdown (figures embedded).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from pendid.diagnose.refit import series_groups
from pendid.effects import effect_info
from pendid.report import figure_lines, md_code, md_text

__all__ = ["render_markdown", "write_reports", "write_figures", "signature_signal_name"]


def _num(v: Any, digits: int = 4) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        return f"{v:.{digits}g}" if math.isfinite(v) else "–"
    return md_text(v)


def _pct(v: Any) -> str:
    return f"{v:.1f} %" if isinstance(v, (int, float)) and v is not None and math.isfinite(v) else "–"


def _p(v: Any) -> str:
    if v is None:
        return "–"
    if v < 1e-300:
        return "< 1e-300"
    return f"{v:.2g}"


def render_markdown(data: dict, figures: list[str] | None = None) -> str:
    """The diagnosis report as Markdown, verdict first (every text from ``data`` escaped as text)."""
    figures = list(data.get("figures", [])) if figures is None else figures
    lines = _summary_lines(data)
    lines += _ladder_lines(data)
    lines += _effect_parameter_lines(data)
    lines += _unseen_lines(data)
    lines += _step_lines(data)
    lines += _residual_lines(data)
    lines += figure_lines(figures, data.get("figures_skipped", False))
    lines += _provenance_lines(data)
    return "\n".join(lines) + "\n"


def _summary_lines(data: dict) -> list[str]:
    """Title, verdict, cause and the model diagnosed."""
    lines = [f"# Diagnosis: {md_text(data.get('name') or data.get('model'))}", "",
             f"**{md_text(data.get('verdict', ''))}**", ""]
    cause = data.get("cause", [])
    lines += [
        "Cause: " + (", ".join(md_code(c) for c in cause) if cause else "none found") + ".",
        "",
        f"Model {md_code(data.get('model'))}" + (f" with effects {', '.join(md_code(e) for e in data.get('effects', []))}"
                                                if data.get("effects") else "")
        + f"; base {md_text(data.get('base', 'identified'))}; diagnosis took {_num((data.get('timing') or {}).get('total_s'), 3)} s.",
        "",
    ]
    if data.get("objective") == "prediction_error":
        lines += ["Objective: prediction error (every rung fitted by the likelihood of the Kalman filter's "
                  "innovations; fit % and SSE are the one-step predictions', the residuals the innovations, "
                  "BIC = -2 log L + k log N, k counting the free noise terms).", ""]
    return lines


def _ladder_lines(data: dict) -> list[str]:
    """The ladder table: fit of each model of the search on the training and validation runs."""
    lines: list[str] = []
    ladder = data.get("ladder", [])
    restart = data.get("base_restart")
    if restart:  # the base fit from the config's start, which did not follow the runs, first
        ladder = [{**restart["original"], "label": "base from the config's start (replaced)"}] + ladder
    outputs: list[str] = []
    for rung in ladder:
        for role in ("mean_train_fit", "mean_validation_fit"):
            for o in rung.get(role, {}):
                if o not in outputs:
                    outputs.append(o)
    lines += ["## Ladder", "",
              "Fit % = 100 (1 - ||y - ŷ|| / ||y - mean(y)||) (seed 002 eq. A2), mean over the runs of each role.", "",
              "| model | " + " | ".join(f"train {md_text(o)}" for o in outputs) + " | "
              + " | ".join(f"validation {md_text(o)}" for o in outputs) + " | validation SSE | AIC | BIC | estimated |",
              "|---|" + "---|" * (2 * len(outputs) + 4)]
    for rung in ladder:
        lines.append(
            f"| {md_text(rung['label'])} | " + " | ".join(_pct(rung['mean_train_fit'].get(o)) for o in outputs) + " | "
            + " | ".join(_pct(rung['mean_validation_fit'].get(o)) for o in outputs)
            + f" | {_num(rung.get('validation_sse'))} | {_num(rung.get('aic'), 6)} | {_num(rung.get('bic'), 6)} "
            f"| {rung.get('n_estimated')} |"
        )
    lines.append("")
    return lines


def _effect_parameter_lines(data: dict) -> list[str]:
    """Estimates of the effects found, and every value of the final fit (nothing when no cause was found)."""
    lines: list[str] = []
    cause = data.get("cause", [])
    ladder = data.get("ladder", [])
    if cause and ladder:
        final = ladder[-1]
        lines += ["## Parameters of the effects found", "",
                  "Estimates of the final model (all effects together).", "",
                  "| effect | parameter | value | std | 95 % interval | unit |", "|---|---|---|---|---|---|"]
        found = data.get("effects_found", {})
        for name in cause:
            for pname, p in found.get(name, {}).items():
                ci = p.get("ci95")
                ci_text = f"[{_num(ci[0])}, {_num(ci[1])}]" if ci else "–"
                lines.append(f"| {md_code(name)} | {md_text(pname)} | {_num(p.get('value'))} | {_num(p.get('std'), 2)} "
                             f"| {ci_text} | {md_text(p.get('unit', ''))} |")
        lines += ["", "Values of the final fit (all effects):", ""]
        lines += [f"- {md_code(k)} = {_num(v.get('value'))} {md_text(v.get('unit', ''))}" + (
            f" ± {_num(v.get('std'), 2)}" if v.get("std") is not None else "") for k, v in final.get("parameters", {}).items()]
        lines.append("")
    return lines


def _unseen_lines(data: dict) -> list[str]:
    """What these runs cannot show (candidates they cannot see or tell apart) and a base fit not to be trusted."""
    lines: list[str] = []
    if data.get("base_warnings"):
        lines += ["## The base fit is not final", ""]
        lines += [f"- {md_text(w)}" for w in data["base_warnings"]] + [""]
    refits = [c for c in data.get("candidates", []) if c.get("warnings")]
    if refits:
        lines += ["## Refits not to be used as they stand", ""]
        lines += [f"- {md_code(c['name'])} (step {_num(c.get('step'))}): {md_text('; '.join(c['warnings']))}"
                  for c in refits] + [""]
    if data.get("unseen"):
        lines += ["## What these runs cannot show", "",
                  "Candidates the base model's runs cannot see, or cannot tell from a base parameter or from "
                  "each other (the score test's columns, pendid.diagnose.score), with what would tell them apart.", ""]
        lines += [f"- {md_code(i['name'])}: {md_text(i['why'])}" for i in data["unseen"]] + [""]
    return lines


def _step_lines(data: dict) -> list[str]:
    """One section per search step: the candidates' score tests and refit decisions."""
    lines: list[str] = []
    steps = data.get("steps", [])
    for step in steps:
        k = step["step"]
        cands = [c for c in data.get("candidates", []) if c.get("step") == k]
        lines += [f"## Step {_num(k)}: candidates at {md_code(step['start'])}", ""]
        if not cands:
            lines += [f"Stopped: {md_text(step.get('stop_reason') or '–')}.", ""]
            continue
        lines += ["Score test at the fit (no refit): LM statistic with its degrees of freedom, p-value (one-sided "
                  "where the effect's parameter is bounded at neutral; corrected for correlated residuals), the "
                  "p-value times the number of candidates (Bonferroni), the share of the residual the linearised "
                  "effect explains; for refitted candidates the validation SSE change, the share of it due to the "
                  "effect itself, and the change of the information criterion.", "",
                  "| candidate | status | LM | dof | p | p × m | explained | Δ validation SSE | effect's own | Δ criterion | decision |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for c in sorted(cands, key=lambda c: (c.get("status") != "tested", c.get("log10_p") or 0.0)):
            gain = c.get("validation_gain")
            own = c.get("effect_contribution")
            decision = md_text(c.get("decision") or c.get("note") or "")
            if c.get("chosen"):
                decision = "**chosen**: " + decision
            lines.append(
                f"| {md_code(c['name'])} | {md_text(c.get('status'))} | {_num(c.get('statistic'))} | {_num(c.get('dof') or '–')} "
                f"| {_p(c.get('p_value'))} | {_p(c.get('p_adjusted'))} | {_pct(100 * c['explained']) if c.get('explained') is not None else '–'} "
                f"| {_pct(-100 * gain) if gain is not None else '–'} | {_pct(100 * own) if own is not None else '–'} "
                f"| {_num(c.get('delta_criterion'), 5)} | {decision} |"
            )
        lines += ["", f"Step result: {'kept ' + md_code(step['chosen']) if step.get('chosen') else 'nothing kept'}"
                  + (f"; stopped: {md_text(step['stop_reason'])}" if step.get("stop_reason") else "") + ".", ""]
        lines += _choice_lines(step)
    return lines


def _choice_lines(step: dict) -> list[str]:
    """How the step's chosen candidate was chosen, its near ties, and the refit with a friction's width free."""
    lines: list[str] = []
    choice = step.get("choice")
    if choice:
        basis = {"validation": "the validation runs (largest fall of the validation SSE)",
                 "criterion": "the training criterion (the validation runs do not separate the kept)"}.get(
            choice.get("basis"), "the training data only")
        text = f"Chosen by {basis}"
        if choice.get("note"):
            text += f": {md_text(choice['note'])}"
        lines += [text + ".", ""]
        for tie in choice.get("ties", []):
            lines += [f"Near tie: {md_code(tie['name'])} (criterion {_num(tie.get('delta_criterion'), 4)} against the "
                      f"chosen): these runs cannot separate them; {md_text(tie['experiment'])} would.", ""]
    width = step.get("width_refit")
    if width:
        lines += [f"Refit with {', '.join(md_code(n) for n in width.get('parameters', []))} free: "
                  f"{md_text(width.get('reason', ''))}.", ""]
    return lines


def _residual_lines(data: dict) -> list[str]:
    """Residual statistics of the first and the last model of the search."""
    lines: list[str] = []
    steps = data.get("steps", [])
    if steps:
        lines += ["## What the simulation gets wrong", ""]
        for step in (steps[0], steps[-1]) if len(steps) > 1 else (steps[0],):
            res = step.get("residuals", {})
            lines += [f"Residuals of {md_code(step['start'])} (white: {_num(res.get('white'))}).", "",
                      "| run | output | rms | noise std | mean | autocorr. lags outside | cross-corr. lags outside | white "
                      "| power > 10× noise floor | strongest signature (corr. / 99 % band) |",
                      "|---|---|---|---|---|---|---|---|---|---|"]
            for o in res.get("outputs", []):
                sigs = [s for s in o.get("signatures", []) if s.get("correlation") is not None]
                top = max(sigs, key=lambda s: abs(s["correlation"]) / max(s["band"], 1e-12), default=None)
                top_text = (f"{md_text(top['signal'])} ({top['correlation']:+.2f} / {top['band']:.2f})" if top else "–")
                lines.append(
                    f"| {md_text(o['run'])} | {md_text(o['output'])} | {_num(o['rms'], 3)} {md_text(o['unit'])} "
                    f"| {_num(o['noise_std'], 3)} | "
                    f"{_num(o['mean'], 3)} | {_pct(100 * o['auto_outside'])} | {_pct(100 * o['cross_outside'])} "
                    f"| {_num(o['white'])} | {_pct(100 * o['excess_power'])} | {top_text} |"
                )
            lines.append("")
    return lines


def _provenance_lines(data: dict) -> list[str]:
    """pendid version, config and data files with their hashes."""
    lines: list[str] = []
    lines += ["## Provenance", "",
              f"- pendid {md_text(data.get('pendid_version'))}, config {md_code(data.get('config'))} "
              f"(sha256 {md_code(str(data.get('config_sha256'))[:12])}…)"]
    for run, d in (data.get("data") or {}).items():
        lines.append(f"- run {md_code(run)}: {md_code(d.get('file'))} (sha256 {md_code(str(d.get('sha256'))[:12])}…)")
    return lines


def write_reports(directory: Path, data: dict) -> None:
    """Write ``diagnosis.md`` and ``diagnosis.html`` into ``directory``."""
    from pendid.io import write_text
    from pendid.report import figures_in, render_html

    md = render_markdown(data, figures_in(directory, data.get("figures", [])))
    write_text(directory / "diagnosis.md", md)
    write_text(directory / "diagnosis.html", render_html(md, directory).replace("pendid report", "pendid diagnosis"))


# ------------------------------------------------------------------ figures
def signature_signal_name(effect: str, model, output: str) -> str:
    """Which signature signal shows ``effect`` (a key of :func:`pendid.diagnose.residuals.signature_signals`)."""
    info = effect_info(effect, model)
    kind, target = info.kind, info.target
    inp = target if kind.startswith("input") and target else model.input_names[0]
    table = {
        "coulomb_friction": f"sign of velocity of {target}",
        "stiction": f"sign of velocity of {target}",
        "viscous_friction": f"velocity of {target}",
        "spring": f"position of {target}",
        "input_saturation": f"input {inp} near its limits",
        "input_deadzone": f"sign of input {inp}",
        "input_delay": f"change of input {inp}",
        "input_gain": f"simulated {output}",
        "input_offset": f"simulated {output}",
        "input_sign": f"simulated {output}",
        "output_offset": f"simulated {target}",
        "output_sign": f"simulated {target}",
    }
    return table.get(kind, f"simulated {output}")


def _stack(parts: list) -> np.ndarray:
    """Arrays of consecutive pieces joined with one NaN row between them (a gap in a line plot)."""
    if len(parts) == 1:
        return parts[0]
    out = []
    for k, a in enumerate(parts):
        if k:
            out.append(np.full((1,) + a.shape[1:], np.nan))
        out.append(a)
    return np.concatenate(out)


def _safe(name: str) -> str:
    from pendid.io import safe_file_name

    return safe_file_name(name, f"name {name!r}")


def write_figures(diagnosis, directory: Path) -> list[str]:
    """Figures of a diagnosis into ``directory``; returns the file names.

    The drawing is :mod:`pendid.plotting`'s; the functions below choose what each figure shows.
    """
    files = _score_figures(diagnosis, directory)
    files += _signature_figures(diagnosis, directory)
    files += _validation_figures(diagnosis, directory)
    files += _residual_figures(diagnosis, directory)
    files += _spectrum_figures(diagnosis, directory)
    if diagnosis.discovery is not None:  # beyond the library: the estimated force against the term, or its map
        from pendid.plotting.forces import write_discovery_figures

        files += [f.name for f in write_discovery_figures(diagnosis.discovery, directory)]
    return files


def _score_figures(diagnosis, directory: Path) -> list[str]:
    """The evidence for each candidate at each step (one figure per step with a tested candidate)."""
    from pendid import plotting

    files: list[str] = []
    # evidence of the candidates at each step
    for step in diagnosis.steps:
        cands = [c for c in step.candidates if c.score.status == "tested"]
        if not cands:
            continue
        cands.sort(key=lambda c: c.score.log10_p)
        n_tested = len(cands)
        fig = plotting.plot_score_ranking(
            [c.name for c in cands], [-(c.score.log10_p) for c in cands],
            threshold=-math.log10(diagnosis.options.alpha / max(n_tested, 1)),
            refitted=[c.fit is not None for c in cands], kept=[c.chosen for c in cands],
            title=f"step {step.index}: evidence for each candidate at {step.start.label}",
        )
        files.append(plotting.save(fig, directory / f"scores_step{step.index}.png").name)
    return files


def _signature_figures(diagnosis, directory: Path) -> list[str]:
    """Residual against the signature signal of each chosen effect, before and after adding it."""
    from pendid import plotting

    ctx = diagnosis.context
    model = diagnosis.model
    files: list[str] = []
    # residual against the signature of each chosen effect, before and after
    for step in diagnosis.steps:
        if step.chosen is None:
            continue
        before, after = step.start, step.rung
        name = step.chosen.name
        best = None
        for run in ctx.runs:
            for i, out in enumerate(model.output_names):
                if out not in run.measured:
                    continue
                yb, ya = before.y_sim[run.name][:, i], after.y_sim[run.name][:, i]
                if not (np.all(np.isfinite(yb)) and np.all(np.isfinite(ya))):
                    continue
                y = run.y[:, i]
                gain = np.nansum((y - yb) ** 2) - np.nansum((y - ya) ** 2)
                key = (run.role != "train", gain)
                if best is None or key > best[0]:
                    best = (key, run, i, out)
        if best is None:
            continue
        _, run, i, out = best
        signals = step.analysis.signals.get(run.name, {})
        sname = signature_signal_name(name, model if name not in model.effects else after.model, out)
        if sname not in signals:
            sname = f"simulated {out}" if f"simulated {out}" in signals else next(iter(signals), None)
        if sname is None:
            continue
        unit = model.outputs[i].unit
        fig = plotting.plot_signature(
            run.t, run.y[:, i] - before.y_sim[run.name][:, i], run.y[:, i] - after.y_sim[run.name][:, i],
            signals[sname], residual_label=f"e {out} [{unit}]", signal_label=sname,
            title=f"{name}: residual of {out} against {sname} ({run.name}, {run.role})",
        )
        files.append(plotting.save(fig, directory / f"signature_{_safe(name)}.png").name)
    return files


def _validation_figures(diagnosis, directory: Path) -> list[str]:
    """Each validation series simulated by the base and the final model."""
    from pendid import plotting

    ctx = diagnosis.context
    model = diagnosis.model
    files: list[str] = []
    base, final = diagnosis.ladder[0], diagnosis.final
    # validation runs simulated by the base and the final model
    # (a run split into pieces is drawn as one series, the pieces separated by gaps)
    for series, pieces in series_groups(ctx.validation).items():
        t, y, u = (_stack([getattr(r, a) for r in pieces]) for a in ("t", "y", "u"))
        sims = {"base": _stack([base.y_sim[r.name] for r in pieces])}
        if final is not base:
            sims[f"extended ({', '.join(final.effects)})"] = _stack([final.y_sim[r.name] for r in pieces])
        fig = plotting.plot_measured_vs_simulated(
            t, y, sims, model.output_names, [s.unit for s in model.outputs],
            title=f"{model.name}: {series}", u=u, input_names=model.input_names,
            input_units=[s.unit for s in model.inputs], role="validation",
        )
        files.append(plotting.save(fig, directory / f"validation_{_safe(series)}.png").name)
    return files


def _residual_figures(diagnosis, directory: Path) -> list[str]:
    """Residuals over time of the base and the final model, per training series."""
    from pendid import plotting

    ctx = diagnosis.context
    model = diagnosis.model
    files: list[str] = []
    base, final = diagnosis.ladder[0], diagnosis.final
    # residuals over time of the base and the final model, training runs
    names = model.output_names
    for series, pieces in series_groups(ctx.train).items():
        meas = [i for i, n in enumerate(names) if n in pieces[0].measured]
        t, y = _stack([r.t for r in pieces]), _stack([r.y for r in pieces])
        for label, fit in (("base", base), ("final", final)):
            if label == "final" and fit is base:
                continue
            resid = y[:, meas] - _stack([fit.y_sim[r.name] for r in pieces])[:, meas]
            if not np.all(np.isfinite(resid[np.isfinite(y[:, meas])])):
                continue
            fig = plotting.plot_residuals(t, resid, [names[i] for i in meas], [model.outputs[i].unit for i in meas],
                                          title=f"residuals of the {label} model ({fit.label}): {series}")
            files.append(plotting.save(fig, directory / f"residuals_{label}_{_safe(series)}.png").name)
    return files


def _spectrum_figures(diagnosis, directory: Path) -> list[str]:
    """Residual spectra and autocorrelation of the base and the final model, training runs."""
    from pendid import plotting
    from pendid.metrics import residual_autocorrelation

    ctx = diagnosis.context
    model = diagnosis.model
    files: list[str] = []
    base, final = diagnosis.ladder[0], diagnosis.final
    # residual spectra and autocorrelation of the base and the final model
    first = diagnosis.steps[0].analysis
    last = diagnosis.steps[-1].analysis
    first_pieces = {pieces[0].name for pieces in series_groups(ctx.runs).values()}  # one curve per series
    spectra, floors, auto = {}, {}, {}
    band = 0.0
    for label, analysis, fit in (("base", first, base), ("final", last, final)):
        if label == "final" and fit is base:
            continue
        for o in analysis.outputs:
            if o.role != "train" or o.frequency is None or o.run not in first_pieces:
                continue
            spectra[f"{o.output} ({o.run}), {label}"] = (o.frequency, o.psd)
            floors[f"{o.output} ({o.run})"] = o.noise_psd
            run = next(r for r in ctx.runs if r.name == o.run)
            e = run.y[:, model.output_index(o.output)] - fit.y_sim[o.run][:, model.output_index(o.output)]
            e = np.where(np.isfinite(e), e, 0.0)
            a = residual_autocorrelation(e, diagnosis.options.max_lag)
            auto[f"{o.output} ({o.run}), {label}"] = a.values
            band = a.band
            lags = a.lags
    if spectra:
        fig = plotting.plot_residual_spectrum(spectra, floors, title="residual spectra (training runs)")
        files.append(plotting.save(fig, directory / "residual_spectrum.png").name)
    if auto:
        fig = plotting.plot_correlations(lags, auto, {}, band, title="residual autocorrelation, base and final model")
        files.append(plotting.save(fig, directory / "residual_autocorrelation.png").name)
    return files
