"""The identification figures: fit % in legends, lags in s, Bode magnitude with units and phase, greyed entries."""

from __future__ import annotations

import numpy as np
import pytest

from pendid import plotting
from pendid.metrics import chirp_check


def test_fit_percent_in_the_legend_and_a_runaway_simulation_is_clipped_and_said():
    t = np.linspace(0.0, 1.0, 101)
    y = np.sin(2 * np.pi * t)[:, None]
    sims = {"identified": y + 0.01, "starting": np.exp(10 * t)[:, None]}  # exp(10) = 22026: far off the axes
    fig = plotting.plot_measured_vs_simulated(t, y, sims, ["q"], ["rad"], title="t",
                                              fits={"identified": {"q": 98.6}, "starting": {"q": -250.0}})
    labels = [text.get_text() for text in fig.axes[0].get_legend().get_texts()]
    assert labels == ["measured", "identified, fit 98.6 %", "starting, fit -250.0 % (leaves the axes)"]
    low, high = fig.axes[0].get_ylim()
    assert low < -1.0 and 1.0 < high < 2.0  # the measured sine and the identified line set the axes
    plotting.plt.close(fig)


def test_residual_correlation_lags_are_drawn_in_seconds():
    lags = np.arange(-50, 51)
    fig = plotting.plot_correlations(lags, {"q": np.linspace(1, 0, 51)}, {"q x tau": np.zeros(101)}, 0.1,
                                     title="t", dt=0.002)
    auto, cross = fig.axes[0], fig.axes[1]
    assert auto.get_xlabel() == "lag [s]" and cross.get_xlabel() == "lag [s]"
    segments = cross.collections[0].get_segments()
    assert segments[0][0][0] == pytest.approx(-0.1) and segments[-1][0][0] == pytest.approx(0.1)  # 50 lags x 2 ms
    plotting.plt.close(fig)


def test_frequency_response_has_units_and_the_phase_of_a_first_order_lag():
    """A first-order lag 1/(1 + s tau) driven by a chirp: the measured phase is -atan(2 pi f tau) (theory)."""
    dt, tau = 0.002, 0.05
    t = np.arange(0.0, 40.0, dt)
    u = np.sin(2 * np.pi * (0.2 * t + 0.5 * (10.0 - 0.2) / 40.0 * t ** 2))  # 0.2 .. 10 Hz
    y = np.zeros_like(u)
    a = np.exp(-dt / tau)
    for k in range(1, u.size):  # zero-order hold discretisation of dy/dt = (u - y) / tau
        y[k] = a * y[k - 1] + (1 - a) * u[k - 1]
    check = chirp_check(u, y[:, None], y[:, None], dt)
    band = check.band & (check.frequency > 0.5) & (check.frequency < 8.0)
    f = check.frequency[band]
    fig = plotting.plot_frequency_response(
        f, {"theta": check.response_measured[band, 0]}, {"theta": check.response_simulated[band, 0]},
        title="t", units={"theta": "rad"}, input_name="V", input_unit="V")
    magnitude, phase = fig.axes[0], fig.axes[1]
    assert magnitude.get_ylabel() == "|theta/V| [rad/V]" and phase.get_ylabel() == "phase theta/V [deg]"
    drawn = phase.get_lines()[0].get_ydata()
    # the zero-order hold adds half a sample of delay: -360 f dt / 2 degrees
    theory = -np.degrees(np.arctan(2 * np.pi * f * tau)) - 180.0 * f * dt
    assert np.max(np.abs(drawn - theory)) < 2.0
    np.testing.assert_allclose(phase.get_lines()[1].get_ydata(), drawn)  # the same response: the same phase
    plotting.plt.close(fig)


def test_simulated_phase_is_drawn_on_the_branch_nearest_the_measured():
    f = np.linspace(0.1, 10.0, 50)
    measured = np.exp(-1j * np.linspace(0.0, 3 * np.pi, 50))  # unwraps to 0 .. -540 deg
    simulated = measured * np.exp(-1j * np.radians(10.0))  # 10 deg behind everywhere
    fig = plotting.plot_frequency_response(f, {"q": measured}, {"q": simulated}, title="t")
    lines = fig.axes[1].get_lines()
    np.testing.assert_allclose(lines[0].get_ydata() - lines[1].get_ydata(), 10.0, atol=1e-9)
    plotting.plt.close(fig)


def test_non_identifiable_entries_are_grey_and_labelled_not_zero():
    corr = np.array([[1.0, 0.3, 0.0], [0.3, 1.0, 0.0], [0.0, 0.0, 1.0]])  # Br's zeros: undefined, not uncorrelated
    fig = plotting.plot_correlation_matrix(corr, ["Jp", "Bp", "Br"], undetermined=[False, False, True],
                                           notes=["", "at bound", "not identifiable"])
    ax = fig.axes[0]
    mask = np.ma.getmaskarray(ax.images[0].get_array())
    np.testing.assert_array_equal(mask, [[False, False, True], [False, False, True], [True, True, True]])
    cells = [text.get_text() for text in ax.texts]
    assert cells == ["1.00", "0.30", "–", "0.30", "1.00", "–", "–", "–", "–"]
    assert [label.get_text() for label in ax.get_yticklabels()] == ["Jp", "Bp (at bound)", "Br (not identifiable)"]
    assert "grey: not identifiable" in ax.get_title()
    plotting.plt.close(fig)
