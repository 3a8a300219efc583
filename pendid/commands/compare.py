"""``pendid compare DIR_A DIR_B``: two identification results side by side (:mod:`pendid.compare`).

Prints each free parameter in A and B with its 95 % interval and the drift
from A to B in units of the two intervals, and each run's fit in A and B.
``--fail-drift K``: exit 1 when a parameter drifted by more than K
(:func:`pendid.checks.drift_checks`); ``--summary`` / ``--junit`` /
``$GITHUB_STEP_SUMMARY`` as for ``pendid identify``.  ``--out DIR`` writes
``compare.json`` and one figure per run of B, measured against B's runs
simulated with A's and with B's parameters.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pendid.checks import CheckOutputs, CheckReport, drift_checks, read_reference, report_checks
from pendid.compare import compare_results, comparison_lines, comparison_markdown, overlay_figures
from pendid.errors import ConfigError

__all__ = ["run"]


def run(args: argparse.Namespace) -> int:
    if args.fail_drift is not None and not args.fail_drift > 0:
        raise ConfigError(f"--fail-drift: expected a positive number of intervals, found {args.fail_drift:g}")
    outputs = CheckOutputs.from_args(args)
    a = read_reference(Path(args.dir_a), "DIR_A")
    b = read_reference(Path(args.dir_b), "DIR_B")
    cmp = compare_results(a, b)
    report = CheckReport()
    if args.fail_drift is not None:
        report.checks = drift_checks(a, b, args.fail_drift, args.parameters, report.notes)
        cmp["checks"] = report.to_json()
    if args.out:
        from pendid.io import output_dir, write_json

        inputs = [Path(args.dir_a).resolve(), Path(args.dir_b).resolve()]
        with output_dir(args.out, overwrite=args.overwrite, inputs=inputs) as tmp:
            cmp["figures"] = overlay_figures(Path(args.dir_a), Path(args.dir_b), b, tmp)
            write_json(tmp / "compare.json", cmp)
    if args.json:
        print(json.dumps(cmp, indent=2))
    else:
        print(f"A: {args.dir_a}\nB: {args.dir_b}")
        print("\n".join(comparison_lines(cmp)))
        if args.out:
            print(f"wrote {args.out}")
    data = {"checks": cmp.get("checks")}
    return report_checks(data, outputs, f"pendid compare {Path(args.dir_a).name} {Path(args.dir_b).name}",
                         lines=comparison_markdown(cmp), to_stderr=args.json)
