"""``pendid record CONFIG --out DIR``: record virtual-lab runs from a rig's true plant.

Reads an experiment config with a ``record:`` section (:mod:`pendid.record`),
simulates every run on the true plant, and writes into ``DIR`` (atomically:
all or nothing) one CSV file per run, ``truth.yaml`` and ``README.md``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pendid import progress
from pendid.config import load_config
from pendid.io import config_inputs, file_stems, output_dir
from pendid.record import Recording, parse_record_config, record, write_recording

__all__ = ["run", "run_record"]


def run_record(config: str | Path, out: str | Path, *, overwrite: bool = False, params=None) -> Recording:
    """Record every run of ``config`` into the directory ``out``; returns the recording."""
    cfg = load_config(config, params=params)  # params: --params result.json
    rec = parse_record_config(cfg)
    # each run's CSV is named by the file name of its ``file:`` (directories dropped), written as it is
    file_stems([(Path(rc.file).name, f"{cfg.path}: runs[{i}].file") for i, rc in enumerate(cfg.runs)],
               clean=False, reserved=("truth.yaml", "README.md"))
    # the runs' files are what this command writes, not inputs that --overwrite must keep
    with output_dir(out, overwrite=overwrite, inputs=config_inputs(cfg, run_files=False)) as tmp:
        with progress.phase("recording", total=len(cfg.runs), unit="runs") as ph:
            recording = record(cfg, rec)
            ph.done = len(recording.runs)
        with progress.phase("writing"):
            write_recording(cfg, recording, tmp)
    return recording


def run(args: argparse.Namespace) -> int:
    recording = run_record(args.config, args.out, overwrite=args.overwrite, params=args.params)
    truth = recording.truth
    effects = ", ".join(e["name"] for e in truth["effects"]) or "no effects"
    print(f"{truth['model']} true plant: preset {truth['preset']}, {effects}; seed {truth['seed']}, "
          f"{1.0 / truth['dt']:g} Hz")
    for r in recording.runs:
        print(f"  {r.file}: {r.role}, {r.t.size} samples, {r.t[-1]:g} s, columns {', '.join(r.columns)}")
    print(f"wrote {len(recording.runs)} runs, truth.yaml and README.md to {args.out}")
    return 0
