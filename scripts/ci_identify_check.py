"""CI: one identification end to end on shipped data, then check what it wrote.

Runs `pendid identify configs/identify_furuta_srv02.yaml` (the README
quickstart's job) into a temporary directory and checks that result.json,
report.md, report.html and every figure the report names exist, that the
solver converged, and that the training fit is at least 70 % on theta and
alpha. Why 70 %: the nominal model (the fit's start) scores 57.7 % (theta)
and 41.3 % (alpha) on the training run, so a solver that does not move, or
moves the wrong way, fails; seed 002's own SEM identification reached
68.7 % and 82.97 % on its training pulses (seed 002 sec. 2.1.1); pendid
measures 83.3 % and 78.7 % on the shipped runs (README), which leaves room
for platform differences.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
THRESHOLD = 70.0


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "furuta_srv02"
        cmd = ["pendid", "identify", str(ROOT / "configs" / "identify_furuta_srv02.yaml"), "--out", str(out)]
        res = subprocess.run(cmd, capture_output=True, text=True)
        print(res.stdout)
        if res.returncode != 0:
            print(res.stderr, file=sys.stderr)
            print(f"ci_identify_check: pendid identify exited {res.returncode}", file=sys.stderr)
            return 1
        problems = []
        for name in ("result.json", "report.md", "report.html"):
            if not (out / name).is_file():
                problems.append(f"missing {name}")
        data = json.loads((out / "result.json").read_text())
        for fig in data.get("figures", []):
            if not (out / fig).is_file() or (out / fig).stat().st_size == 0:
                problems.append(f"missing figure {fig}")
        if not data.get("figures"):
            problems.append("no figures listed")
        if data["status"] != "converged":
            problems.append(f"status {data['status']!r}, expected 'converged'")
        for output, fit in data["fit"]["train"]["train_pulses"].items():
            if fit is None or fit < THRESHOLD:
                problems.append(f"training fit on {output} {fit} % < {THRESHOLD} %")
        html = (out / "report.html").read_text()
        if "data:image/png;base64," not in html:
            problems.append("report.html has no embedded figure")
        for p in problems:
            print(f"ci_identify_check: {p}", file=sys.stderr)
        if problems:
            print("ci_identify_check: 0 passed, 1 failed")
            return 1
        print(f"identification end to end: {len(data['figures'])} figures, training fit "
              + ", ".join(f"{k} {v:.1f} %" for k, v in data["fit"]["train"]["train_pulses"].items()))
        print("ci_identify_check: 1 passed, 0 failed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
