"""pendid.progress: named phases, silent without a listener, plain lines without a terminal, bars with one (issue 17)."""

from __future__ import annotations

import io
import re

import numpy as np
import pytest

from pendid import progress

END = re.compile(r"^pendid test: (.*) \((\d+\.\d) s\)$")


def _work() -> None:
    """Two phases, the second with an inner one and a note."""
    with progress.phase("building") as ph:
        ph.summary = "3 functions"
    with progress.phase("refitting", total=2, unit="candidates") as ph:
        for name in ("friction", "offset"):
            progress.update(0, f"refitting {name}")
            with progress.phase("fitting", unit="iterations") as inner:
                inner.update(info="cost 1.5")
                progress.note("trial 1: cost 1.5")
            ph.update(info=f"{name}: kept")


def _plain(verbose: bool = False, interval: float = float("inf")) -> tuple[str, list[str]]:
    stream = io.StringIO()
    with progress.reporting(progress.Terminal("test", verbose=verbose, stream=stream, interval=interval, bars=False)):
        _work()
    return stream.getvalue(), stream.getvalue().splitlines()


def test_plain_lines_one_per_phase_in_order_without_carriage_returns():
    text, lines = _plain()
    assert "\r" not in text
    ended = [END.match(line).group(1) for line in lines]
    # the inner fits are the outer phase's detail, not lines of their own
    assert ended == ["building: 3 functions", "refitting: 2/2 candidates"], lines


def test_verbose_shows_every_start_update_and_note():
    _, lines = _plain(verbose=True)
    assert lines[0] == "pendid test: building ..."
    assert "pendid test: refitting: 0/2 candidates, refitting friction" in lines
    assert "pendid test: refitting: fitting: trial 1: cost 1.5" in lines
    assert "pendid test: refitting: fitting: 1 iterations, cost 1.5" in lines
    assert sum(bool(END.match(line)) for line in lines) == 4  # two outer and two inner phases ended


def test_a_long_phase_prints_a_line_per_interval_not_per_update():
    _, every = _plain(interval=0.0)  # every update is past the interval
    assert "pendid test: refitting: 1/2 candidates, friction: kept" in every
    _, none = _plain(interval=float("inf"))
    assert not any("kept" in line for line in none)


def test_a_failed_phase_ends_without_a_line_and_the_listener_is_removed():
    stream = io.StringIO()
    with pytest.raises(ValueError):
        with progress.reporting(progress.Terminal("test", stream=stream, bars=False)):
            with progress.phase("fitting"):
                raise ValueError("bad")
    assert stream.getvalue() == ""
    assert not progress.active()


def test_an_update_for_another_unit_leaves_the_phase_alone():
    with progress.phase("filtering", total=1, unit="runs") as ph:
        progress.update(info="fit.png", unit="figures")  # a figure saved while runs are counted
        assert ph.done == 0
        progress.update(unit="runs")
    assert ph.done == 1


def test_without_a_listener_nothing_is_written(capsys):
    with progress.phase("fitting", total=3) as ph:
        ph.update()
        progress.update(info="x")
        progress.note("trial")
    assert ph.done == 2 and ph.info == "x"
    assert capsys.readouterr() == ("", "")
    progress.update()  # outside any phase: nothing to advance


def test_bars_on_a_terminal_keep_one_line_per_phase():
    pytest.importorskip("tqdm")
    stream = io.StringIO()
    with progress.reporting(progress.Terminal("test", stream=stream, bars=True)):
        _work()
    finals = [chunk.split("\r")[-1] for chunk in stream.getvalue().split("\n") if chunk.strip()]
    assert [f.split(": ")[1] for f in finals] == ["building", "refitting"], finals
    assert "2/2" in finals[1] and "3 functions" in finals[0]


def test_events_of_a_fit_count_its_iterations():
    """The fitting phase of each solver has one update per iteration; its end says the solver's count."""
    import pendid

    model = pendid.get_model("simple_pendulum")
    t = np.arange(0, 4, 0.01)
    u = 0.3 * np.sin(2 * t)
    y = pendid.simulate(model, model.nominal, [0.2, 0.0], u, 0.01).y
    run = pendid.Run.from_arrays(t, u=u, y=y, model=model, name="a")
    name = model.parameter_names[1]
    for solver, phase in (("gauss_newton", "fitting"), ("sqp", "fitting (sqp)")):
        events = progress.Collect()
        with progress.reporting(events):
            res = pendid.identify(model, [run], free=[name], solver=solver,
                                  parameters={name: {"value": 1.5 * model.nominal[1]}})
        end = next(e for e in events if e.kind == "end" and e.phase == phase)
        assert res.iterations > 0 and end.done == res.iterations and end.ok
        assert end.info.startswith(f"{res.status} after {res.iterations} iteration")
        assert [e.phase for e in events if e.kind == "end"] == ["building and compiling", phase,
                                                               "intervals and validation"]
