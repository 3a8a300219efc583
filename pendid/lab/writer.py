"""The virtual lab's writer: a recording's CSV files, ``truth.yaml`` and dataset ``README.md``.

Numbers are written with :func:`repr`, which is exact (round trip) and
reproducible, so the same seed gives the same files byte for byte.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from pendid._version import __version__
from pendid.lab.programmes import describe_programmes
from pendid.lab.schema import RecordConfig
from pendid.models.base import PlantModel

if TYPE_CHECKING:
    from pendid.lab.recorder import Recording

__all__ = ["truth_document", "format_csv", "dataset_readme", "write_recording"]


def _plain(value: Any) -> Any:
    """numpy and tuples to plain YAML types (floats stay exact: YAML writes repr)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    return value



def truth_document(cfg, rec: RecordConfig, model: PlantModel, p: np.ndarray, method: str, runs, controller) -> dict:
    """The ``truth.yaml`` document: the true plant, sensors, seed, integrator, controller and runs."""
    sensors = {}
    for name in model.output_names:
        s = rec.sensors.get(name)
        sensors[name] = {
            "counts_per_rev": None if s is None else s.counts_per_rev,
            "quantisation_step": None if s is None else s.step,
            "noise_std": 0.0 if s is None else s.noise_std,
            "unit": model.outputs[model.output_index(name)].unit,
        }
    effects = []
    for spec in rec.truth.effects:
        effects.append({"name": spec, "values": {}} if isinstance(spec, str) else dict(spec))
    doc = {
        "pendid_version": __version__,
        "config": _config_name(cfg),
        "config_sha256": cfg.sha256,
        "model": model.name,
        "preset": rec.truth.preset or cfg.preset or model.default_preset,
        "effects": effects,
        "parameter_overrides": dict(rec.truth.parameters),
        "parameters": {name: float(v) for name, v in zip(model.parameter_names, p)},
        "parameter_units": {q.name: q.unit for q in model.parameters},
        "states": model.state_names,
        "seed": rec.seed,
        "dt": rec.dt,
        "time_jitter": rec.time_jitter,
        "integration": {"method": method, "substeps": rec.integration.substeps},
        "sensors": sensors,
        "controller": controller.describe() if controller is not None else None,
        "runs": {
            r.name: {
                "file": r.file,
                "role": r.role,
                "samples": int(r.t.size),
                "duration": float(r.t[-1]),
                "closed_loop": r.closed_loop,
                "initial_state": {s: float(v) for s, v in zip(model.state_names, r.x[0])},
                "columns": list(r.columns),
            }
            for r in runs
        },
    }
    from pendid.config import config_model_source

    source = config_model_source(cfg)
    if source["kind"] != "built-in":  # (the built-in rigs' datasets stay byte for byte as they were)
        doc["model_source"] = source
    return _plain(doc)


def format_csv(columns, table: np.ndarray) -> str:
    """CSV text: a ``t, a, b`` header line and one line per sample, numbers by :func:`repr`."""
    lines = [", ".join(columns)]
    for row in np.asarray(table, dtype=float).tolist():
        lines.append(", ".join(repr(v + 0.0) for v in row))
    return "\n".join(lines) + "\n"


def _config_name(cfg) -> str:
    """``configs/x.yaml``: the config's folder and name (no absolute path, so files stay reproducible)."""
    if cfg.path is None:
        return "CONFIG"
    return f"{cfg.path.parent.name}/{cfg.path.name}" if cfg.path.parent.name else cfg.path.name



def dataset_readme(cfg, rec: RecordConfig, recording: "Recording") -> str:
    """The dataset README of a recording (markdown)."""
    model = recording.model
    title = cfg.name or f"{model.name} virtual-lab recording"
    lines = [f"# {title}", ""]
    if cfg.description:
        lines += [cfg.description.strip(), ""]
    lines += [
        f"Recorded by `pendid record {_config_name(cfg)} --out DIR` "
        f"(pendid {__version__}, seed {rec.seed}); running it again gives these files byte for byte.",
        "",
        f"- rig model: `{model.name}` ({model.description})",
        f"- sampling: {1.0 / rec.dt:g} Hz (dt = {rec.dt:g} s)"
        + (f", time-stamp jitter {rec.time_jitter:g} s (std)" if rec.time_jitter else ", no time-stamp jitter"),
        f"- true plant integrated with {recording.method}, {rec.integration.substeps} sub-steps per sample",
    ]
    for name in model.output_names:
        s = rec.sensors.get(name)
        unit = model.outputs[model.output_index(name)].unit
        if s is None:
            lines.append(f"- `{name}` [{unit}]: exact (no quantisation, no noise)")
            continue
        q = (
            f"encoder {s.counts_per_rev} counts/rev (steps of 2 pi/{s.counts_per_rev} rad)"
            if s.counts_per_rev
            else (f"steps of {s.resolution:g} {unit}" if s.resolution else "not quantised")
        )
        noise = f"additive noise std {s.noise_std:g} {unit}" if s.noise_std else "no noise"
        lines.append(f"- `{name}` [{unit}]: {q}, {noise}")
    lines += ["", "| file | role | samples | duration (s) | experiment |", "|---|---|---|---|---|"]
    for r in recording.runs:
        spec = rec.runs[r.name]
        what = spec.description or ""
        if not what:
            if spec.closed_loop:
                what = "closed loop with the config's controller"
            elif spec.inputs:
                what = "; ".join(f"{k}: {describe_programmes(v)}" for k, v in spec.inputs.items())
            else:
                what = "zero input"
            if spec.initial_state:
                what += "; from " + ", ".join(f"{k} = {v:g}" for k, v in spec.initial_state.items())
        lines.append(f"| `{r.file}` | {r.role} | {r.t.size} | {r.t[-1]:g} | {what} |")
    headers = {r.columns for r in recording.runs}
    if len(headers) == 1:
        columns = "Columns of every file: " + ", ".join(f"`{c}`" for c in recording.runs[0].columns)
    else:
        columns = "Columns: " + "; ".join(f"`{r.file}`: " + ", ".join(r.columns) for r in recording.runs)
    units = {"t": "s"}
    for sig in (*model.inputs, *model.outputs):
        units[sig.name] = sig.unit
    lines += [
        "",
        columns + " (time in s, signals in the model's units: "
        + ", ".join(f"{k} {v}" for k, v in units.items() if k != "t") + ", unless a column mapping scales them).",
        "",
        "`truth.yaml` holds the true plant: preset, every parameter value (effect parameters included), "
        "the effects, the sensor quantisation and noise, the seed, the integrator and the pendid version. "
        "Identification never reads it; tests and benchmarks do.",
        "",
    ]
    if rec.notes:
        lines += [rec.notes.strip(), ""]
    return "\n".join(lines)


def write_recording(cfg, recording: "Recording", directory: Path) -> list[Path]:
    """Write the runs' CSV files, ``truth.yaml`` and ``README.md`` into ``directory``."""
    from pendid.io import write_text

    directory = Path(directory)
    written = []
    for r in recording.runs:
        path = directory / r.file
        write_text(path, format_csv(r.columns, r.table))
        written.append(path)
    truth_text = "# pendid record: the true plant of these runs (identification never reads this file)\n"
    truth_text += yaml.safe_dump(recording.truth, sort_keys=False, default_flow_style=False, width=100)
    write_text(directory / "truth.yaml", truth_text)
    write_text(directory / "README.md", dataset_readme(cfg, recording.config, recording))
    return written + [directory / "truth.yaml", directory / "README.md"]
