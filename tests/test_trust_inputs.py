"""Bad input that used to crash: every case exits 2 with one line on stderr, no traceback (issue 13).

The CLI is driven in-process (``pendid.cli.main``) on configs written into
``tmp_path`` that point at the runs the repo ships in ``datasets/`` (absolute
paths).  Property-based cases (Hypothesis) throw random non-finite numbers,
nesting and malformed ``result.json`` documents at the readers.  The size
caps quoted are those of :mod:`pendid.limits`; the sample counts and sizes
expected are computed here from the files' time spans.
"""

from __future__ import annotations

import io
import json
import re
import textwrap
import warnings
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pendid import limits
from pendid.cli import main
from pendid.config import load_config
from pendid.errors import ConfigError
from pendid.identify.parameters import ParameterSet
from pendid.models import get_model, model_names
from pendid.models.base import ModelBuilder, Parameter

ROOT = Path(__file__).resolve().parents[1]
FURUTA = ROOT / "datasets" / "furuta_srv02"
TRAIN = FURUTA / "train_pulses.csv"

# one training run, its first 2 s (a 2 V pulse at 1 s), two free inertias: a fit takes a few seconds
BASE = f"""\
model: furuta
preset: srv02_seed002_nominal
parameters:
  Jp: {{free: true, lower: 1.0e-5, upper: 1.7e-3}}
  Jarm: {{free: true, lower: 1.0e-5, upper: 2.5e-3}}
simulation: {{integrator: rk4, substeps: 2}}
identify: {{max_iterations: 2}}
runs:
  - name: train_pulses
    file: {TRAIN}
    window: [0.0, 2.0]
    initial_state: {{theta_dot: 0.0, alpha_dot: 0.0}}
    inputs: {{V: V}}
    outputs: {{theta: theta, alpha: alpha}}
"""

SLOW = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def write(tmp_path: Path, text: str, name: str = "exp.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def cli(capsys, *args) -> tuple[int, str, str]:
    rc = main([str(a) for a in args])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


#: a plain progress line of pendid.progress: a phase that ended (with its seconds), or one still running
PROGRESS_END = re.compile(r"^pendid [a-z]+: (?!error: )([^:]+): .*\(\d+\.\d s\)$")


def phases_ended(err: str) -> list[str]:
    """The names of the phases whose end line is on stderr, in order (update lines, timed, left out)."""
    return [m.group(1) for m in map(PROGRESS_END.match, err.splitlines()) if m]


def assert_refused(rc: int, err: str, pattern: str) -> None:
    """Exit 2, exactly one line on stderr besides the progress of the phases that ended, no traceback,
    and the line matches ``pattern``."""
    assert rc == 2, err
    assert "Traceback" not in err
    lines = [line for line in err.strip().splitlines() if not PROGRESS_END.match(line)]
    assert len(lines) == 1, err
    assert re.search(pattern, lines[0]), lines[0]


def nothing_written(tmp_path: Path, out: Path) -> None:
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(f".{out.name}.")]


# ------------------------------------------------------------ NaN and inf
@pytest.mark.parametrize(
    "old, new, key",
    [
        ("lower: 1.0e-5, upper: 1.7e-3", "lower: .nan, upper: 1.7e-3", r"parameters\.Jp\.lower"),
        ("lower: 1.0e-5, upper: 1.7e-3", "lower: nan, upper: 1.7e-3", r"parameters\.Jp\.lower"),  # text
        ("lower: 1.0e-5, upper: 2.5e-3", "lower: 1.0e-5, upper: .inf", r"parameters\.Jarm\.upper"),
        ("inputs: {V: V}", "inputs: {V: {column: V, scale: .inf}}", r"runs\[0\]\.inputs\.V\.scale"),
        ("window: [0.0, 2.0]", "window: [0.0, .inf]", r"runs\[0\]\.window\[1\]"),
        ("theta_dot: 0.0", "theta_dot: -.inf", r"runs\[0\]\.initial_state\.theta_dot"),
        ("identify: {max_iterations: 2}", "identify: {max_iterations: 2}\nrecord: {seed: 1, dt: .nan}",
         r"record\.dt"),
    ],
)
def test_a_nan_or_inf_number_is_refused_naming_its_key(tmp_path, capsys, old, new, key):
    out = tmp_path / "out"
    rc, _, err = cli(capsys, "identify", write(tmp_path, BASE.replace(old, new)), "--out", out)
    assert_refused(rc, err, key + r": expected a finite number, found '?(nan|inf|-inf)'?")
    nothing_written(tmp_path, out)


NUMERIC_KEYS = [  # (YAML text of the key's value in BASE, key path in messages)
    ("lower: 1.0e-5, upper: 1.7e-3", "lower: {v}, upper: 1.7e-3", "parameters.Jp.lower"),
    ("lower: 1.0e-5, upper: 1.7e-3", "lower: 1.0e-5, upper: {v}", "parameters.Jp.upper"),
    ("window: [0.0, 2.0]", "window: [{v}, 2.0]", "runs[0].window[0]"),
    ("alpha_dot: 0.0", "alpha_dot: {v}", "runs[0].initial_state.alpha_dot"),
    ("inputs: {V: V}", "inputs: {V: {column: V, offset: {v}}}", "runs[0].inputs.V.offset"),
]


@SLOW
@given(where=st.sampled_from(NUMERIC_KEYS), value=st.sampled_from([".nan", ".NaN", ".inf", "-.inf", "+.inf",
                                                                   "nan", "inf", "-Infinity", "1.0e+999"]))
def test_property_any_non_finite_number_in_a_config_is_one_line(tmp_path, capsys, where, value):
    old, new, key = where
    path = write(tmp_path, BASE.replace(old, new.replace("{v}", value)))
    rc, _, err = cli(capsys, "simulate", path, "--out", tmp_path / "never")
    assert_refused(rc, err, re.escape(key) + ": expected a finite number")


def test_a_simulation_diverging_at_the_initial_values_is_refused_without_a_result(tmp_path, capsys):
    # an input scale of 1e6 V per volt drives the plant to overflow in the first pulse (at 1 s)
    path = write(tmp_path, BASE.replace("inputs: {V: V}", "inputs: {V: {column: V, scale: 1.0e6}}"))
    out = tmp_path / "out"
    rc, printed, err = cli(capsys, "identify", path, "--out", out)
    assert_refused(rc, err, r"exp\.yaml: simulation diverged: .*nothing was fitted")
    nothing_written(tmp_path, out)


# ------------------------------------------------------------------ sizes
def test_a_resampling_step_too_fine_is_refused_with_its_estimate(tmp_path, capsys):
    # 2 s at 1 ns: 2e9 + 1 samples, 8 bytes each per signal (14.9 GiB, the allocation issue 13 saw fail)
    path = write(tmp_path, BASE.replace("window: [0.0, 2.0]", "window: [0.0, 2.0]\n    dt: 1.0e-9"))
    rc, _, err = cli(capsys, "identify", path, "--out", tmp_path / "out")
    size = f"{8 * (2.0 / 1e-9 + 1) / 2**30:.3g} GiB"
    assert_refused(rc, err, r"runs\[0\]\.dt: 2 s at dt = 1e-09 s gives 2 000 000 001 samples \(" + re.escape(size)
                   + r" per signal\), above pendid's fixed cap of 2 000 000 samples per run")


def test_a_billion_substeps_is_refused_before_anything_is_built(tmp_path, capsys):
    path = write(tmp_path, BASE.replace("substeps: 2", "substeps: 1000000000"))
    rc, _, err = cli(capsys, "simulate", path, "--out", tmp_path / "out")
    assert_refused(rc, err, r"simulation\.substeps: expected at most 1 000 integrator steps per sample")


def test_too_many_integrator_steps_over_all_runs_are_refused(tmp_path, capsys):
    # the whole 8 s training run resampled at 10 us, 1000 substeps each: above the cap of 1e8 steps
    text = BASE.replace("window: [0.0, 2.0]", "dt: 1.0e-5").replace("substeps: 2", "substeps: 1000")
    t = np.loadtxt(TRAIN, delimiter=",", skiprows=1, usecols=0)
    samples = int(np.floor((t[-1] - t[0]) / 1e-5 + 1e-9)) + 1
    assert samples * 1000 > limits.MAX_INTEGRATOR_STEPS
    rc, _, err = cli(capsys, "simulate", write(tmp_path, text), "--out", tmp_path / "out")
    assert_refused(rc, err, rf"simulation\.substeps: 1 run\(s\), {samples} samples x 1000 substeps gives .* "
                   r"integrator steps per simulation pass, above pendid's fixed cap of 100 000 000")


def record_config(tmp_path: Path, old: str = "", new: str = "") -> Path:
    text = (ROOT / "configs" / "record_furuta_srv02.yaml").read_text().replace("../datasets/", f"{ROOT}/datasets/")
    assert old in text
    return write(tmp_path, text.replace(old, new, 1), "record.yaml")


def test_record_duration_too_long_is_refused_with_its_size(tmp_path, capsys):
    path = record_config(tmp_path, "duration: 10.0", "duration: 1.0e9")
    out = tmp_path / "out"
    rc, _, err = cli(capsys, "record", path, "--out", out)
    size = f"{8 * (1e9 / 0.002 + 1) / 2**40:.3g} TiB"  # 3.64 TiB per signal at dt = 2 ms
    assert_refused(rc, err, r"record\.runs\.train_pulses\.duration: 1e\+09 s at dt = 0\.002 s gives "
                   r"500 000 000 001 samples \(" + re.escape(size) + r" per signal\)")
    nothing_written(tmp_path, out)


@pytest.mark.parametrize("duration, substeps, pattern", [
    (10.0, 1000000000, r"record\.integration\.substeps: expected at most 1 000 integrator steps per sample"),
    # 200 s + 6 s + 21 s at 2 ms (100 001 + 3 001 + 10 501 samples), 1000 steps each: above 1e8
    (200.0, 1000, r"record\.integration\.substeps: 3 run\(s\), 113503 samples x 1000 substeps gives "
                  r"113 503 000 integrator steps per simulation pass, above pendid's fixed cap of 100 000 000"),
])
def test_record_integration_work_is_capped(tmp_path, capsys, duration, substeps, pattern):
    path = record_config(tmp_path, "duration: 10.0", f"duration: {duration}")
    path.write_text(path.read_text().replace("substeps: 20}", f"substeps: {substeps}}}"))
    rc, _, err = cli(capsys, "record", path, "--out", tmp_path / "out")
    assert_refused(rc, err, pattern)


@pytest.mark.parametrize("depth", [limits.MAX_CONFIG_DEPTH + 1, 20_000])
def test_deeply_nested_yaml_is_one_line(tmp_path, capsys, depth):
    path = write(tmp_path, BASE + "extensions: " + "[" * depth + "]" * depth + "\n")
    rc, _, err = cli(capsys, "identify", path, "--out", tmp_path / "out")
    assert_refused(rc, err, r"exp\.yaml: .*nested deeper than 64 levels")


def test_nesting_built_through_yaml_aliases_is_refused_too(tmp_path, capsys):
    # 60 levels under an anchor, used 10 levels down: 70 levels, though no line of the text nests deeper than 60
    text = BASE + "description: &deep " + "[" * 60 + "]" * 60 + "\nname: " + "[" * 10 + "*deep" + "]" * 10 + "\n"
    rc, _, err = cli(capsys, "simulate", write(tmp_path, text), "--out", tmp_path / "out")
    assert_refused(rc, err, r"exp\.yaml: name\[0\]\[0\]\.\.\.: nested deeper than 64 levels")


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(depth=st.integers(limits.MAX_CONFIG_DEPTH + 1, 2_000), kind=st.sampled_from(["[", "{a: "]))
def test_property_any_deep_nesting_is_one_line(tmp_path, capsys, depth, kind):
    close = "]" if kind == "[" else "}"
    path = write(tmp_path, BASE + "extensions: " + kind * depth + "1" * (kind != "[") + close * depth + "\n")
    rc, _, err = cli(capsys, "simulate", path, "--out", tmp_path / "out")
    assert_refused(rc, err, r"nested deeper than 64 levels")


def test_a_config_that_is_not_utf8_is_one_line(tmp_path, capsys):
    path = tmp_path / "exp.yaml"
    path.write_bytes(("# caf\u00e9\n" + BASE).encode("latin-1"))
    rc, _, err = cli(capsys, "identify", path, "--out", tmp_path / "out")
    assert_refused(rc, err, r"exp\.yaml: expected a UTF-8 text YAML file, found byte 0xe9 at line 1")


# ------------------------------------------------------------------ CSV
def test_a_duplicate_column_name_is_refused_naming_file_and_column(tmp_path, capsys):
    lines = TRAIN.read_text().splitlines()
    assert lines[0] == "t, V, theta, alpha"
    (tmp_path / "dup.csv").write_text("\n".join(["t, V, theta, V"] + lines[1:]) + "\n")
    path = write(tmp_path, BASE.replace(str(TRAIN), str(tmp_path / "dup.csv")))
    rc, _, err = cli(capsys, "identify", path, "--out", tmp_path / "out")
    assert_refused(rc, err, r"dup\.csv: column 'V' appears twice in the header \(columns 2 and 4\)")


def test_an_error_after_the_fit_started_is_the_only_line_on_stderr(tmp_path, capsys, monkeypatch):
    import pendid.commands.identify as command
    from pendid.errors import IdentificationError

    def fail(*args, **kwargs):
        raise IdentificationError("writing failed after the fit")

    monkeypatch.setattr(command, "write_identification", fail)
    rc, printed, err = cli(capsys, "identify", write(tmp_path, BASE), "--out", tmp_path / "out")
    # the progress (pendid.progress) is on stderr, one plain line per finished phase; the error is the last line
    assert_refused(rc, err, r"^pendid identify: error: writing failed after the fit$")
    assert err.strip().splitlines()[-1].startswith("pendid identify: error:")
    assert phases_ended(err) == ["building and compiling", "fitting", "intervals and validation"], err
    assert printed.splitlines() == [f"pendid identify: {tmp_path / 'exp.yaml'} -> {tmp_path / 'out'}"]  # only the start


# ------------------------------------------------------- physical bounds
def test_a_config_cannot_widen_an_inertia_below_zero(tmp_path, capsys):
    path = write(tmp_path, BASE.replace("lower: 1.0e-5, upper: 2.5e-3", "lower: -1.0, upper: 2.5e-3"))
    rc, _, err = cli(capsys, "identify", path, "--out", tmp_path / "out")
    assert_refused(rc, err, r"parameters\.Jarm\.lower: expected > 0 \(Jarm \(kg m\^2\) is a positive quantity\), "
                   r"found -1")


def test_an_efficiency_above_one_is_refused(tmp_path, capsys):
    path = write(tmp_path, BASE.replace("parameters:\n", "parameters:\n  eta_g: {value: 0.9, upper: 1.2}\n"))
    rc, _, err = cli(capsys, "simulate", path, "--out", tmp_path / "out")
    assert_refused(rc, err, r"parameters\.eta_g\.upper: expected in \(0, 1\] .*found 1\.2")


def test_record_refuses_a_true_plant_with_negative_inertia(tmp_path, capsys):
    path = record_config(tmp_path, "parameters: {Rm: 2.3834,", "parameters: {Jarm: -1, Rm: 2.3834,")
    out = tmp_path / "out"
    rc, _, err = cli(capsys, "record", path, "--out", out)
    assert_refused(rc, err, r"record\.truth\.parameters\.Jarm: expected > 0 .*found -1")
    nothing_written(tmp_path, out)


@given(lower=st.floats(max_value=0.0, allow_nan=False, allow_infinity=False))
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_property_no_bound_at_or_below_zero_for_an_inertia(tmp_path, lower):
    path = write(tmp_path, BASE.replace("lower: 1.0e-5, upper: 2.5e-3", f"lower: {lower!r}, upper: 2.5e-3"))
    with pytest.raises(ConfigError, match=r"parameters\.Jarm\.lower: expected > 0"):
        load_config(path)


def every_limited_parameter():
    for name in model_names():
        model = get_model(name)
        for q in model.parameters:
            if q.kind != "real":
                yield pytest.param(name, q.name, id=f"{name}.{q.name}")


@pytest.mark.parametrize("model_name, pname", list(every_limited_parameter()))
def test_every_rig_declares_hard_limits_no_value_or_bound_crosses(model_name, pname):
    model = get_model(model_name)
    q = model.parameter(pname)
    low, high, low_open, _ = q.limits
    outside = low - 1.0 if not low_open else low  # the open limit itself is outside too
    for key in ("value", "lower"):
        with pytest.raises(ConfigError, match=rf"parameters\.{pname}\.{key}: expected "):
            ParameterSet.build(model, parameters={pname: {key: outside}})
    with pytest.raises(ConfigError, match=rf"parameters\.{pname}: expected "):
        model.parameter_vector(overrides={pname: outside})
    if np.isfinite(high):
        with pytest.raises(ConfigError, match=rf"parameters\.{pname}\.upper: expected "):
            ParameterSet.build(model, parameters={pname: {"upper": high + 1.0}})
    # inside the limits, a widened bound is accepted (a config may widen the model's box)
    ParameterSet.build(model, parameters={pname: {"upper": q.upper * 1.5 if not np.isfinite(high) else high}})


def test_masses_inertias_lengths_and_resistances_are_positive_in_every_rig():
    for name in model_names():
        for q in get_model(name).parameters:
            if q.unit in ("kg", "kg m^2", "m", "ohm", "H"):
                assert q.kind == "positive", f"{name}.{q.name} ({q.unit}) is {q.kind}"


def test_a_rig_cannot_declare_values_outside_its_own_hard_limits():
    with pytest.raises(ConfigError, match=r"parameter m: lower expected > 0 .*found -1"):
        Parameter("m", 1.0, -1.0, 2.0, "kg", "test", kind="positive")
    b = ModelBuilder("toy", "a toy")
    q = b.state("q", "rad")
    b.parameter("m", 1.0, 0.5, 2.0, "kg", "test", kind="positive")
    b.ode(q=q)
    b.output("q", q, "rad")
    b.preset("bad", {"m": 0.0}, "test")
    with pytest.raises(ConfigError, match=r"preset bad: m: expected > 0"):
        b.build()


# --------------------------------------------- result.json for `pendid report`
@pytest.fixture(scope="module")
def identified(tmp_path_factory) -> dict:
    """One real (short) identification: its directory, what it printed, and the warnings it raised."""
    root = tmp_path_factory.mktemp("identified")
    out, cfg = root / "out", root / "exp.yaml"
    cfg.write_text(BASE)
    stdout, stderr = io.StringIO(), io.StringIO()
    # record every warning (pytest would otherwise collect RuntimeWarnings before they reach stderr)
    with warnings.catch_warnings(record=True) as caught, redirect_stdout(stdout), redirect_stderr(stderr):
        warnings.simplefilter("always")
        rc = main(["identify", str(cfg), "--out", str(out)])
    return {"dir": out, "rc": rc, "out": stdout.getvalue(), "err": stderr.getvalue(),
            "warnings": [f"{w.category.__name__}: {w.message} ({w.filename}:{w.lineno})" for w in caught]}


def test_a_successful_identification_and_report_print_nothing_on_stderr(identified, capsys):
    assert identified["rc"] == 0
    assert identified["warnings"] == []  # no RuntimeWarning from numpy
    # on stderr only the progress: one plain line per phase (not a terminal), no error, no warning
    assert phases_ended(identified["err"]) == ["building and compiling", "fitting", "intervals and validation",
                                               "figures"], identified["err"]
    assert all(line.startswith("pendid identify: ") and ": error" not in line and "arning" not in line
               for line in identified["err"].splitlines()), identified["err"]
    assert f"wrote {identified['dir']}" in identified["out"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rc, printed, err = cli(capsys, "report", identified["dir"])
    assert rc == 0 and err == "" and not caught, err


def report_of(tmp_path: Path, capsys, raw: bytes) -> tuple[int, str]:
    directory = tmp_path / "res"
    directory.mkdir(exist_ok=True)
    (directory / "result.json").write_bytes(raw)
    rc, _, err = cli(capsys, "report", directory)
    return rc, err


@pytest.mark.parametrize("raw, pattern", [
    (b"[]", r"result\.json: expected a JSON object of keys at the top, found list"),
    (b'{"parameters": 5}', r"result\.json: parameters: Input should be a valid dictionary \(found 5\)"),
    (b'{"parameters": {"Jp": {"value": "0.001", "free": true}}}',
     r"result\.json: parameters\.Jp\.value: Input should be a valid number \(found '0\.001'\)"),
    (b'{"cost": "low"}', r"result\.json: cost: Input should be a valid number"),
    (b'{"fit": {"train": {"r": {"theta": []}}}}', r"result\.json: fit\.train\.r\.theta: "),
    (b'{"parameters": {"Jp": {"ci95": [1]}}}', r"result\.json: parameters\.Jp\.ci95: "),
    (b'{"figures": ["../../etc/passwd"]}', r"result\.json: figures\[0\]: expected the plain name of a figure"),
    (b'{"cost": NaN}', r"result\.json: cost: expected a finite number, found nan"),
    (b'{"name": "\xff\xfe"}', r"result\.json: expected a UTF-8 text JSON file, found byte 0xff at line 1"),
    (b'{"name": ', r"result\.json: not valid JSON: "),
    (b"[" * 50_000 + b"]" * 50_000, r"result\.json: not valid JSON: nested too deeply|nested deeper"),
])
def test_report_on_a_malformed_result_json_is_one_line(tmp_path, capsys, raw, pattern):
    rc, err = report_of(tmp_path, capsys, raw)
    assert_refused(rc, err, pattern)
    assert not (tmp_path / "res" / "report.md").exists()


JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=8),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4),
    max_leaves=20,
)
KEYS = ["name", "model", "parameters", "runs", "fit", "residual_tests", "figures", "warnings", "cost", "effects",
        "iterations", "status", "closed_loop", "initial_cost"]


def report_outcome_is_clean(rc: int, err: str, directory: Path) -> None:
    assert "Traceback" not in err
    if rc == 0:
        assert err == "" and (directory / "report.md").is_file() and (directory / "report.html").is_file()
    else:
        assert rc == 2 and len(err.strip().splitlines()) == 1, err


@SLOW
@given(doc=JSON)
def test_property_any_json_document_as_result_renders_or_is_one_line(tmp_path, capsys, doc):
    rc, err = report_of(tmp_path, capsys, json.dumps(doc).encode())
    report_outcome_is_clean(rc, err, tmp_path / "res")


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_property_a_real_result_with_one_value_replaced_renders_or_is_one_line(tmp_path, capsys, identified, data):
    doc = json.loads((identified["dir"] / "result.json").read_text())
    # walk down a random path of the real document and replace what is there by a random JSON value
    node, key = doc, data.draw(st.sampled_from(KEYS))
    while key in node if isinstance(node, dict) else True:
        child = node[key]
        if not isinstance(child, (dict, list)) or not child or data.draw(st.booleans()):
            break
        node, key = child, data.draw(st.sampled_from(list(child) if isinstance(child, dict) else range(len(child))))
    node[key] = data.draw(JSON)
    rc, err = report_of(tmp_path, capsys, json.dumps(doc).encode())
    report_outcome_is_clean(rc, err, tmp_path / "res")


@pytest.mark.parametrize("section", ["estimate", "nmpc_ekf", "nmpc"])
def test_every_substeps_key_has_the_one_cap(section):
    """``substeps`` is one type (pendid.limits.Substeps) in every config section: 10^9 is refused, 4 is kept."""
    import pydantic

    from pendid.estimate.config import EstimateConfig
    from pendid.limits import MAX_SUBSTEPS
    from pendid.nmpc.config import EKFConfig, NMPCConfig

    schema = {"estimate": EstimateConfig, "nmpc_ekf": EKFConfig, "nmpc": NMPCConfig}[section]
    with pytest.raises(pydantic.ValidationError, match="integrator steps per sample"):
        schema.model_validate({"substeps": 10**9})
    with pytest.raises(pydantic.ValidationError):
        schema.model_validate({"substeps": 0})
    try:  # the cap itself is accepted (other required keys of the section may be missing)
        schema.model_validate({"substeps": MAX_SUBSTEPS})
    except pydantic.ValidationError as err:
        assert all(e["loc"][:1] != ("substeps",) for e in err.errors()), err
