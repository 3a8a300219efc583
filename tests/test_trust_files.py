"""Files and output directories, tried as a hostile and as a careless user would (issue 13).

Every case drives the CLI in-process (``pendid.cli.main``) on the shipped
SRV02 dataset and config copied into ``tmp_path``, and checks what the README
promises: bad input or misuse gives exit 2 and one line on stderr without a
traceback; nothing is written outside the result directory; nothing that
was there before is lost.  Run names and output paths are fuzzed with
Hypothesis where a property can be stated.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pendid.cli import main
from pendid.errors import ConfigError, ResultExistsError
from pendid.io import MARKER, output_dir, safe_file_name

REPO = Path(__file__).resolve().parents[1]
DATASET = REPO / "datasets" / "furuta_srv02"
SLOW_FUZZ = settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
FAST_FUZZ = settings(max_examples=300, deadline=None)
#: a PNG file's first bytes (the PNG specification's signature)
PNG = b"\x89PNG\r\n\x1a\n" + b"\x00" * 32


# ------------------------------------------------------------------ helpers
@pytest.fixture()
def lab(tmp_path):
    """The shipped SRV02 dataset and its identification config, copied into ``tmp_path/lab``."""
    root = tmp_path / "lab"
    shutil.copytree(DATASET, root / "datasets" / "furuta_srv02")
    (root / "configs").mkdir()
    shutil.copy(REPO / "configs" / "identify_furuta_srv02.yaml", root / "configs")
    (root / "results").mkdir()
    return root


def config(lab: Path, *, name: str = "train_pulses", file: str = "cfg.yaml", window=(0.0, 0.1),
           validation: bool = False, **top) -> Path:
    """The shipped identify config cut to its first run (and the second) on a short window, the first named ``name``."""
    cfg = yaml.safe_load((lab / "configs" / "identify_furuta_srv02.yaml").read_text())
    cfg["runs"] = [dict(cfg["runs"][0], name=name, window=list(window))] + (
        [dict(cfg["runs"][1], window=list(window))] if validation else [])
    cfg["identify"]["max_iterations"] = 1
    cfg.update(top)
    path = lab / "configs" / file
    path.write_text(yaml.safe_dump(cfg, sort_keys=False, allow_unicode=True))
    return path


ESTIMATE = {"substeps": 1, "figures": False,
            "measurement_noise": {"theta": {"counts_per_rev": 2048}, "alpha": {"counts_per_rev": 2048}},
            "input_noise": {"V": {"std": 0.1}}}


def snapshot(root: Path) -> dict[str, bytes | None]:
    """Every entry below ``root`` (hidden ones too): files by content, directories and links as None."""
    out: dict[str, bytes | None] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            path = Path(dirpath) / name
            rel = str(path.relative_to(root))
            out[rel] = path.read_bytes() if path.is_file() and not path.is_symlink() else None
    return out


def refused(capsys, code: int, *fragments: str) -> str:
    """Exit 2 and one line on stderr naming ``fragments``, no traceback; returns the line."""
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def only_inside(before: dict, after: dict, out_rel: str) -> None:
    """Everything ``before`` is unchanged in ``after``; what is new lies inside ``out_rel``."""
    for key, value in before.items():
        assert after.get(key, "missing") == value, f"{key} changed or lost"
    for key in set(after) - set(before):
        assert key == out_rel or key.startswith(out_rel + os.sep), f"{key} written outside {out_rel}"


# --------------------------------------------- 1. a run's name stays inside --out
@given(st.text(max_size=120))
@FAST_FUZZ
def test_safe_file_name_is_one_plain_component_or_one_line_error(name):
    base = Path("/nonexistent/result")
    try:
        stem = safe_file_name(name, "cfg.yaml: runs[0].name")
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("cfg.yaml: runs[0].name: expected a plain file name")
        return
    assert stem and not stem.startswith(".") and len(stem.encode()) <= 100
    assert set(stem) <= set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-")
    assert Path(stem).name == stem and os.path.normpath(base / stem) == str(base / stem)
    assert (base / f"fit_{stem}.png").parent == base


@given(st.from_regex(r"[A-Za-z0-9][A-Za-z0-9._-]{0,60}", fullmatch=True))
@FAST_FUZZ
def test_plain_names_are_kept_as_they_are(name):
    assert safe_file_name(name, "w") == name == safe_file_name(name, "w", clean=False)


PATH_NAMES = ["../../escape_sim", "..", ".", "../x", "a/../../b", "/etc/escape", "sub/dir", "a\\..\\b",
              ".hidden", "x\ny", "tab\there", "x" * 101]


@pytest.mark.parametrize("command", ["simulate", "estimate", "identify", "diagnose"])
@pytest.mark.parametrize("name", PATH_NAMES)
def test_a_run_name_that_is_not_a_plain_file_name_is_refused(lab, capsys, command, name):
    extra = {"estimate": {"estimate": ESTIMATE},
             "diagnose": {"diagnose": {"jit": False}, "validation": True}}.get(command, {})
    cfg = config(lab, name=name, **extra)
    before = snapshot(lab.parent)
    code = main([command, str(cfg), "--out", str(lab / "results" / "r")])
    refused(capsys, code, f"{cfg}: runs[0].name: expected a plain file name")
    assert snapshot(lab.parent) == before


def test_an_absolute_run_name_does_not_overwrite_a_file_elsewhere(lab, capsys):
    victim = lab / "victim.csv"
    victim.write_text("precious\n")
    cfg = config(lab, name=str(lab / "victim"))
    before = snapshot(lab.parent)
    refused(capsys, main(["simulate", str(cfg), "--out", str(lab / "results" / "r")]), "runs[0].name")
    assert snapshot(lab.parent) == before and victim.read_text() == "precious\n"


@given(name=st.lists(st.sampled_from(["..", ".", "/", "\\", "a", "x y", ":", "é", "\n", "_", "-"]),
                     min_size=1, max_size=6).map("".join))
@SLOW_FUZZ
def test_any_run_name_writes_inside_the_result_directory_or_is_refused(lab, capsys, name):
    cfg = config(lab, name=name, file=f"{uuid.uuid4().hex}.yaml")
    out_rel = os.path.join("lab", "results", uuid.uuid4().hex)
    before = snapshot(lab.parent)
    code = main(["simulate", str(cfg), "--out", str(lab.parent / out_rel)])
    after = snapshot(lab.parent)
    if code == 0:
        only_inside(before, after, out_rel)
        written = sorted(p.name for p in (lab.parent / out_rel).iterdir())
        assert written == sorted([MARKER, "simulate.json", f"{safe_file_name(name, 'w')}.csv",
                                  f"{safe_file_name(name, 'w')}.png"])
        capsys.readouterr()
    else:
        refused(capsys, code, "runs[0].name")
        assert after == before


def test_two_names_giving_one_file_are_refused(lab, capsys):
    cfg = yaml.safe_load(config(lab).read_text())
    cfg["runs"] = [dict(cfg["runs"][0], name="my run"), dict(cfg["runs"][0], name="my_run")]
    path = lab / "configs" / "two.yaml"
    path.write_text(yaml.safe_dump(cfg))
    refused(capsys, main(["simulate", str(path), "--out", str(lab / "results" / "r")]),
            "runs[1].name: name 'my_run' gives the file name 'my_run', as 'my run' does")


def test_an_acceptable_odd_name_is_cleaned_into_the_result(lab, capsys):
    cfg = config(lab, name="run 1: pulses", estimate=ESTIMATE)
    out = lab / "results" / "e"
    before = snapshot(lab.parent)
    assert main(["estimate", str(cfg), "--out", str(out)]) == 0
    only_inside(before, snapshot(lab.parent), os.path.join("lab", "results", "e"))
    assert (out / "run_1__pulses.csv").is_file()
    assert "run 1: pulses" in json.loads((out / "estimate.json").read_text())["runs"]


RECORD_FILES = ["..", "x/..", "../.hidden.csv", "truth.yaml", "README.md", "bad\nname.csv"]


@pytest.mark.parametrize("file", RECORD_FILES)
def test_record_refuses_a_run_file_that_is_not_a_plain_name(lab, capsys, file):
    cfg = yaml.safe_load((REPO / "configs" / "record_furuta_srv02.yaml").read_text())
    cfg["runs"][0]["file"] = file
    path = lab / "configs" / "rec.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    before = snapshot(lab.parent)
    refused(capsys, main(["record", str(path), "--out", str(lab / "results" / "rec")]), "runs[0].file")
    assert snapshot(lab.parent) == before


@pytest.mark.parametrize("file", ["..", "states.png", "swingup.json", ".x.csv"])
def test_swingup_refuses_a_run_file_that_is_not_a_plain_name(lab, capsys, file):
    cfg = yaml.safe_load((REPO / "configs" / "swingup_furuta_srv02.yaml").read_text())
    cfg["runs"][0]["file"] = file
    path = lab / "configs" / "sw.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    before = snapshot(lab.parent)
    refused(capsys, main(["swingup", str(path), "--out", str(lab / "results" / "sw")]), "runs[0].file")
    assert snapshot(lab.parent) == before


# --------------------------------------------- 2. one --out, one run at a time
def test_a_second_run_into_a_claimed_out_is_refused_and_the_first_kept(lab, capsys):
    cfg = config(lab)
    out = lab / "results" / "r"
    with output_dir(out) as tmp:  # the first run, still writing
        (tmp / "first.txt").write_text("first")
        for extra in ([], ["--overwrite"]):
            code = main(["simulate", str(cfg), "--out", str(out), *extra])
            refused(capsys, code, "another pendid run is writing this output directory")
            assert not out.exists()
    assert (out / "first.txt").read_text() == "first"
    refused(capsys, main(["simulate", str(cfg), "--out", str(out)]), "output directory exists; pass --overwrite")
    assert (out / "first.txt").read_text() == "first"
    assert sorted(p.name for p in out.parent.iterdir()) == ["r"]  # no lock, no temporary directory left


def test_the_claim_holds_across_processes(lab, capsys):
    out = lab / "results" / "r"
    ready = lab / "ready"
    code = (f"from pendid.io import output_dir\nimport pathlib, time\n"
            f"with output_dir({str(out)!r}) as tmp:\n"
            f"    (tmp / 'first.txt').write_text('first')\n"
            f"    pathlib.Path({str(ready)!r}).write_text('')\n"
            f"    time.sleep(60)\n")
    first = subprocess.Popen([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        deadline = time.monotonic() + 120
        while not ready.exists():
            assert first.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        refused(capsys, main(["simulate", str(config(lab)), "--out", str(out)]), "another pendid run")
    finally:
        first.terminate()
        first.wait(60)


def test_a_directory_appearing_while_a_run_writes_is_not_replaced(tmp_path):
    out = tmp_path / "r"
    with pytest.raises(ResultExistsError, match="output directory exists"):
        with output_dir(out) as tmp:
            (tmp / "second.txt").write_text("second")
            out.mkdir()  # somebody else's, made while this run wrote
            (out / "theirs.txt").write_text("theirs")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]
    assert sorted(p.name for p in out.iterdir()) == ["theirs.txt"]


# ------------------------------------- 3. --overwrite replaces only a result
def test_overwrite_never_replaces_a_file_or_a_link(lab, capsys):
    cfg = config(lab)
    target = lab / "results" / "file"
    target.write_text("a file")
    (lab / "results" / "link").symlink_to(lab / "datasets")
    before = snapshot(lab.parent)
    for out, kind in ((target, "a file"), (lab / "results" / "link", "a link")):
        refused(capsys, main(["simulate", str(cfg), "--out", str(out), "--overwrite"]), f"exists and is {kind}")
    assert snapshot(lab.parent) == before


@pytest.mark.parametrize("where", ["datasets/furuta_srv02", "configs", "."])
def test_overwrite_never_replaces_a_folder_holding_the_inputs(lab, capsys, where):
    cfg = config(lab)
    (lab / where / MARKER).write_text("as if pendid had written it")
    before = snapshot(lab.parent)
    refused(capsys, main(["simulate", str(cfg), "--out", str(lab / where), "--overwrite"]), "an input of this run")
    assert snapshot(lab.parent) == before


def test_overwrite_never_replaces_a_folder_pendid_did_not_write(lab, capsys):
    cfg = config(lab)
    mine = lab / "results" / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    (mine / MARKER).symlink_to(lab / "configs" / "cfg.yaml")  # a link is no marker
    before = snapshot(lab.parent)
    refused(capsys, main(["simulate", str(cfg), "--out", str(mine), "--overwrite"]), f"no {MARKER} in it")
    assert snapshot(lab.parent) == before


def test_overwrite_never_replaces_the_working_directory(lab, capsys, monkeypatch):
    cfg = config(lab)
    out = lab / "results" / "r"
    assert main(["simulate", str(cfg), "--out", str(out)]) == 0
    monkeypatch.chdir(out)
    before = snapshot(lab.parent)
    capsys.readouterr()
    refused(capsys, main(["simulate", str(cfg), "--out", ".", "--overwrite"]), "holds the current directory")
    assert snapshot(lab.parent) == before


def test_overwrite_replaces_an_earlier_result_and_an_empty_directory(lab, capsys):
    out = lab / "results" / "r"
    out.mkdir()
    assert main(["simulate", str(config(lab, name="a")), "--out", str(out), "--overwrite"]) == 0
    assert (out / "a.csv").is_file() and (out / MARKER).is_file()
    assert main(["simulate", str(config(lab, name="b")), "--out", str(out), "--overwrite"]) == 0
    assert (out / "b.csv").is_file() and not (out / "a.csv").exists()
    assert sorted(p.name for p in out.parent.iterdir()) == ["r"]


# ---------------------------- 4. reports embed only figures inside the result
def _result(name: str, figures: list) -> dict:
    return {"name": name, "model": "furuta", "preset": "srv02_seed002_nominal", "solver": "gauss_newton",
            "status": "converged", "iterations": 1, "cost": 1.0, "warnings": [name],
            "parameters": {"Jp": {"value": 1e-3, "free": True, "unit": "kg m^2", "ci95": [9e-4, 1.1e-3]}},
            "runs": {name: {"role": "train"}}, "fit": {"train": {name: {"theta": 90.0}}},
            "residual_tests": {name: {"theta": {"auto_outside": 0.1, "cross_outside": 0.0, "white": False}}},
            "figures": figures}


def _embedded(html_text: str) -> list[bytes]:
    parts = html_text.split('src="data:image/png;base64,')[1:]
    return [base64.b64decode(p.split('"', 1)[0]) for p in parts]


def test_report_embeds_only_pngs_pendid_wrote_inside_the_directory(tmp_path, capsys):
    outside = tmp_path / "outside.png"
    outside.write_bytes(PNG + b"outside")
    secret = tmp_path / "secret.txt"
    secret.write_text("the secret")
    out = tmp_path / "r"
    out.mkdir()
    (out / "fit_a.png").write_bytes(PNG + b"inside")
    (out / "link.png").symlink_to(outside)
    (out / "fake.png").write_text("not a png")
    hostile = f"x\n![x]({outside})\n<script>alert(1)</script> **b** | `c`"
    # a figure entry that is no plain file name is never written by pendid: the result.json is refused
    for entry in (str(outside), "../outside.png", str(secret)):
        (out / "result.json").write_text(json.dumps(_result(hostile, [entry, "fit_a.png"])))
        before = snapshot(tmp_path)
        assert main(["report", str(out)]) == 2
        assert "figures[0]: expected the plain name of a figure" in capsys.readouterr().err
        assert snapshot(tmp_path) == before
    # plain names: only a real PNG inside the directory, not behind a link, is embedded
    figures = ["link.png", "fake.png", "fit_a.png"]
    (out / "result.json").write_text(json.dumps(_result(hostile, figures)))
    before = snapshot(tmp_path)
    assert main(["report", str(out)]) == 0
    assert _embedded((out / "report.html").read_text()) == [PNG + b"inside"]
    html_text = (out / "report.html").read_text()
    assert "<script>" not in html_text and "&lt;script&gt;alert(1)&lt;/script&gt;" in html_text
    md = (out / "report.md").read_text()
    assert [line for line in md.splitlines() if line.startswith("![")] == ["![fit_a.png](fit_a.png)"]
    only_inside(before, snapshot(tmp_path), "r")


@given(st.text(max_size=80))
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_config_text_is_text_in_both_reports(tmp_path, name):
    from pendid.diagnose.report import render_markdown as diagnosis_markdown
    from pendid.report import render_html, render_markdown

    (tmp_path / "fit_a.png").write_bytes(PNG)
    diagnosis = {"name": name, "model": "furuta", "verdict": name, "cause": [name], "effects": [name],
                 "ladder": [], "steps": [], "figures": [], "config": name, "data": {name: {"file": name}}}
    for md in (render_markdown(_result(name, [])), diagnosis_markdown(diagnosis)):
        page = render_html(md, tmp_path)
        assert "base64" not in page  # no figure is named, whatever the name says
        assert "<script" not in page.lower() and "<a " not in page and "<img" not in page
        # the headline holds the name as text: every character, HTML-escaped, nothing else
        shown = "".join(c if c.isprintable() else " " for c in (name or "furuta"))
        assert f"<h1>{_h1_prefix(md)}{__import__('html').escape(shown)}</h1>" in page


def _h1_prefix(md: str) -> str:
    return "Identification report: " if md.startswith("# Identification") else "Diagnosis: "


def test_a_hostile_name_in_a_real_identification(lab, capsys):
    png = lab / "elsewhere.png"
    png.write_bytes(PNG + b"elsewhere")
    name = f"evil\n![x]({png})\n# heading"
    out = lab / "results" / "id"
    # the name is no file name: refused; the report's title comes from the top-level name
    cfg = config(lab, name="train_pulses")
    raw = yaml.safe_load(cfg.read_text())
    raw["name"] = name
    cfg.write_text(yaml.safe_dump(raw, sort_keys=False))
    assert main(["identify", str(cfg), "--out", str(out)]) == 0
    page = (out / "report.html").read_text()
    assert PNG + b"elsewhere" not in _embedded(page) and len(_embedded(page)) >= 1
    assert "<h1>Identification report: evil ![x](" in page
    data = json.loads((out / "result.json").read_text())
    capsys.readouterr()
    assert main(["report", str(out)]) == 0  # pendid re-renders its own result, hostile name and all
    assert PNG + b"elsewhere" not in _embedded((out / "report.html").read_text())
    data["figures"] = [str(png)] + data["figures"]
    (out / "result.json").write_text(json.dumps(data))
    assert main(["report", str(out)]) == 2  # an absolute figure path is not pendid's: refused
    assert PNG + b"elsewhere" not in _embedded((out / "report.html").read_text())


# ---------------------------------- 5. a file's first line is not echoed
@given(st.from_regex(r"S3CR3T[A-Za-z0-9=+/]{8,30}", fullmatch=True))
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_a_file_that_is_not_a_numeric_csv_is_not_echoed(lab, capsys, secret):
    (lab / "secret.txt").write_text(f"{secret}\nmore {secret}\n")
    cfg = yaml.safe_load(config(lab).read_text())
    cfg["runs"][0]["file"] = "../secret.txt"
    cfg["runs"][0].pop("window")
    path = lab / "configs" / "secret.yaml"
    path.write_text(yaml.safe_dump(cfg))
    line = refused(capsys, main(["simulate", str(path), "--out", str(lab / "results" / "s")]),
                   "not in file", "its first line is not shown")
    assert "S3CR3T" not in line


def test_a_numeric_csv_lists_its_columns_cut_short(lab, capsys):
    header = [f"c{k}" for k in range(50)]
    (lab / "wide.csv").write_text(",".join(header) + "\n" + ",".join("1" for _ in header) + "\n"
                                  + ",".join("2" for _ in header) + "\n")
    cfg = yaml.safe_load(config(lab).read_text())
    cfg["runs"][0]["file"] = "../wide.csv"
    cfg["runs"][0]["time"] = "c0"
    cfg["runs"][0].pop("window")
    path = lab / "configs" / "wide.yaml"
    path.write_text(yaml.safe_dump(cfg))
    line = refused(capsys, main(["simulate", str(path), "--out", str(lab / "results" / "w")]),
                   "runs[0].inputs.V: column 'V' not in file (have: c0, c1,", "c11, ... (38 more))")
    assert "c12" not in line


# --------------------- 6. an --out that cannot be made; signals; stale runs
@pytest.mark.parametrize("out", ["file/x", "/proc/pendid-no-such-dir/x", "/proc/x"])
def test_an_out_that_cannot_be_created_is_one_line(lab, capsys, out):
    (lab / "file").write_text("a file")
    out = str(lab / out) if out.startswith("file") else out
    cfg = config(lab)
    before = snapshot(lab.parent)
    refused(capsys, main(["simulate", str(cfg), "--out", out]), "cannot create the output directory")
    assert snapshot(lab.parent) == before


@given(st.lists(st.sampled_from(["..", ".", "file", "x", "/", "proc", "results", " "]), min_size=1, max_size=5))
@SLOW_FUZZ
def test_any_out_is_written_inside_itself_or_refused(lab, capsys, parts):
    (lab / "file").write_text("a file")
    # five folders below lab/results: five ".." stay inside lab; "/" is a separator, not a root
    out = str(lab / "results" / uuid.uuid4().hex[:6] / "d1" / "d2" / "d3") + "/" + "/".join(parts)
    cfg = config(lab, file=f"{uuid.uuid4().hex}.yaml")
    before = snapshot(lab.parent)
    code = main(["simulate", str(cfg), "--out", out])
    after = snapshot(lab.parent)
    if code == 0:
        rel = os.path.relpath(os.path.abspath(out), lab.parent)
        assert not rel.startswith("..")
        # what is new: the result, and the folders above it that --out asked for
        made = {key for key in set(after) - set(before) if rel.startswith(key + os.sep)}
        assert all(after[key] is None for key in made)
        only_inside(before, {k: v for k, v in after.items() if k not in made}, rel)
        capsys.readouterr()
    else:
        refused(capsys, code)
        # a refused run may leave the empty parent folders --out asked for, nothing else
        assert all(after[key] == value for key, value in before.items())
        for key in set(after) - set(before):
            path = lab.parent / key
            assert after[key] is None and path.is_dir() and all(q.is_dir() for q in path.rglob("*")), key


def test_a_read_only_parent_is_one_line(lab, capsys, monkeypatch):
    parent = lab / "results" / "ro"
    parent.mkdir()
    if os.geteuid() != 0:
        parent.chmod(0o555)
    else:  # root writes anywhere: the file system says no the way a read-only folder would
        real_open = os.open

        def deny(path, *args, **kwargs):
            if str(path).startswith(str(parent)):
                raise PermissionError(13, "Permission denied", str(path))
            return real_open(path, *args, **kwargs)

        monkeypatch.setattr(os, "open", deny)
    try:
        refused(capsys, main(["simulate", str(config(lab)), "--out", str(parent / "r")]),
                "cannot create the output directory (Permission denied")
        assert list(parent.iterdir()) == []
    finally:
        parent.chmod(0o755)


@pytest.mark.parametrize("sig, code, word", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")])
def test_a_signal_mid_run_removes_the_temporary_directory(lab, capsys, monkeypatch, sig, code, word):
    import pendid.plotting as plotting

    real_save = plotting.save

    def save_then_signal(fig, path):
        out = real_save(fig, path)
        os.kill(os.getpid(), sig)
        return out

    monkeypatch.setattr(plotting, "save", save_then_signal)
    cfg = config(lab)
    before = snapshot(lab.parent)
    # Ctrl-C as in a terminal: a test run started in the background without job control inherits SIGINT
    # ignored (Python then installs no handler, and the run finishes with 0), so arm Python's own handler
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        got = main(["simulate", str(cfg), "--out", str(lab / "results" / "r")])
    finally:
        signal.signal(signal.SIGINT, previous)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert got == code and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"pendid simulate: {word}") and lines[0].endswith("no result written")
    assert snapshot(lab.parent) == before


def test_sigterm_of_a_real_process_cleans_up(lab):
    cfg = config(lab, window=(0.0, 8.0))
    raw = yaml.safe_load(cfg.read_text())
    raw["runs"] = [dict(raw["runs"][0], name=f"run{k}") for k in range(12)]  # long enough to be caught writing
    cfg.write_text(yaml.safe_dump(raw))
    out = lab / "results" / "r"
    for attempt in range(3):  # a run that finished before the signal arrived proves nothing: try again
        proc = subprocess.Popen([sys.executable, "-m", "pendid.cli", "simulate", str(cfg), "--out", str(out)],
                                env={**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"},
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 300
        while not any(p.name.startswith(".r.tmp-") for p in out.parent.iterdir()):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=300)
        if proc.returncode == 0 and out.is_dir():
            shutil.rmtree(out)
            continue
        assert proc.returncode == 143, err
        assert err.strip().splitlines() == ["pendid simulate: terminated (SIGTERM); no result written"]
        assert list(out.parent.iterdir()) == []
        return
    pytest.fail("every run finished before SIGTERM reached it")


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _owner(pid: int) -> str:
    return json.dumps({"pid": pid, "host": socket.gethostname()})


def test_stale_temporary_directories_of_dead_runs_are_removed(lab, capsys):
    results = lab / "results"
    dead, alive, unknown = results / ".r.tmp-dead", results / ".r.tmp-alive", results / ".r.tmp-unknown"
    for d in (dead, alive, unknown):
        d.mkdir()
        (d / "part.csv").write_text("half")
    (dead / MARKER).write_text(_owner(_dead_pid()))
    (alive / MARKER).write_text(_owner(os.getppid()))  # the process that started the tests: alive
    other = results / ".other.tmp-dead"
    other.mkdir()
    (other / MARKER).write_text(_owner(_dead_pid()))
    assert main(["simulate", str(config(lab)), "--out", str(results / "r")]) == 0
    assert sorted(p.name for p in results.iterdir()) == [".other.tmp-dead", ".r.tmp-alive", ".r.tmp-unknown", "r"]


def test_a_replacement_cut_short_is_rolled_back(lab, capsys):
    results = lab / "results"
    old = results / ".r.old-killed"
    (old / "r").mkdir(parents=True)
    (old / "r" / MARKER).write_text("pendid result")
    (old / "r" / "earlier.csv").write_text("the earlier result")
    (old / ".pendid-owner").write_text(_owner(_dead_pid()))
    refused(capsys, main(["simulate", str(config(lab)), "--out", str(results / "r")]), "output directory exists")
    assert (results / "r" / "earlier.csv").read_text() == "the earlier result"
    assert sorted(p.name for p in results.iterdir()) == ["r"]
