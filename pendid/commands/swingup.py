"""``pendid swingup CONFIG --out DIR``: swing-up in closed loop on the virtual lab's true plant.

Reads an experiment config with a ``swingup:`` section (:mod:`pendid.nmpc.config`),
runs every controller it names on the same true plant and writes their
trajectories, metrics (``swingup.json``) and figures into ``DIR``
(atomically: all or nothing); the work is :mod:`pendid.nmpc.results`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pendid.config import load_config
from pendid.io import config_inputs, file_stems, output_dir
from pendid.nmpc.config import parse_swingup_config
from pendid.nmpc.experiment import setup_swingup
from pendid.nmpc.results import SWINGUP_FILES, run_swingup_experiment, write_swingup

__all__ = ["run", "run_swingup"]


def run_swingup(config: str | Path, out: str | Path, *, overwrite: bool = False, params=None,
                figures: bool = True, animation: bool = True) -> dict:
    """Run every controller of ``config`` and write the results into ``out``; returns swingup.json's content.

    ``figures`` False: no PNG and no GIF (``--no-figures``); ``animation`` False: no GIF (``--no-animation``).
    """
    cfg = load_config(config, params=params)  # params: --params result.json
    sw = parse_swingup_config(cfg)
    if sw.animation and not (figures and animation):
        sw = sw.model_copy(update={"animation": False})
    file_stems([(Path(rc.file).name, f"{cfg.path}: runs[{i}].file") for i, rc in enumerate(cfg.runs)],
               clean=False, reserved=SWINGUP_FILES)
    setup = setup_swingup(cfg, sw)
    # the runs' files are what this command writes, not inputs that --overwrite must keep
    with output_dir(out, overwrite=overwrite, inputs=config_inputs(cfg, run_files=False)) as tmp:
        outcome = run_swingup_experiment(setup)
        write_swingup(tmp, setup, outcome, figures=figures)
    return outcome.summary


def _fmt(value, unit: str = "", digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}g}{unit}"


def run(args: argparse.Namespace) -> int:
    summary = run_swingup(args.config, args.out, overwrite=args.overwrite, params=args.params,
                          figures=not getattr(args, "no_figures", False),
                          animation=not getattr(args, "no_animation", False))
    print(f"{summary['model']} swing-up on the {summary['plant']['preset']} plant "
          f"({', '.join(summary['plant']['effects']) or 'no effects'}), observer {summary['observer']['type']}")
    for name, entry in summary["controllers"].items():
        m = entry["metrics"]
        line = (f"  {name}: {'success' if m['success'] else 'FAILED'}, swing-up time {_fmt(m['swingup_time'], ' s')}, "
                f"peak input {', '.join(f'{k} {v:.3g}' for k, v in m['peak_input'].items())}, "
                f"at limit {', '.join(f'{v:.3g} s' for v in m['time_at_input_limit'].values())}")
        if m["peak_positions"]:
            line += f", peak {', '.join(f'|{k}| {v:.3g}' for k, v in m['peak_positions'].items())}"
        sv = m.get("solver")
        if sv:
            line += (f"; solve median {1e3 * sv['median']:.3g} ms, p95 {1e3 * sv['p95']:.3g} ms, "
                     f"max {1e3 * sv['max']:.3g} ms (period {1e3 * sv['period']:.3g} ms)")
        print(line)
    print(f"wrote swingup.json, trajectories, figures to {args.out}")
    return 0
