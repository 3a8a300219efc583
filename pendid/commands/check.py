"""``pendid check CONFIG``: validate a config and its run files without running (:mod:`pendid.config_check`).

One line per problem on standard error, exit 2 when there is one; else a
short summary on standard output, exit 0.
"""

from __future__ import annotations

import argparse
import sys

from pendid.config_check import check_config

__all__ = ["run"]


def run(args: argparse.Namespace) -> int:
    code = 0
    for path in args.configs:
        report = check_config(path)
        for problem in report.problems:
            text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in problem)
            print(f"pendid check: error: {text}", file=sys.stderr)
        if report.ok:
            print(f"{path}: OK: {report.summary}")
            for note in report.notes:
                print(f"  note: {note}")
        else:
            code = 2
    return code
