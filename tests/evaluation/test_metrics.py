"""Every metric on synthetic signals with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from rcam_bench.evaluation.metrics import METRICS, Samples


def second_order(zeta, wn, t):
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2)."""
    wd = wn * np.sqrt(1 - zeta**2)
    phi = np.arccos(zeta)
    return 1 - np.exp(-zeta * wn * t) * np.sin(wd * t + phi) / np.sqrt(1 - zeta**2)


def step_samples(y, t, target, t_step):
    return Samples(t=t, signals={"r": y}, completed=True, extra={"target": target, "step_time": t_step})


def test_overshoot_of_a_second_order_response():
    t = np.arange(0, 60, 0.001)
    zeta, wn = 0.5, 0.8
    y = np.where(t >= 10, 30 * second_order(zeta, wn, np.maximum(t - 10, 0)), 0.0)
    s = step_samples(y, t, 30.0, 10.0)
    expected = np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2))  # 16.3 %
    assert METRICS["overshoot"](s, "r") == pytest.approx(expected, rel=1e-4)


def test_rise_and_settling_of_a_first_order_response():
    tau = 3.0
    t = np.arange(0, 120, 0.001)
    y = np.where(t >= 10, 13 * (1 - np.exp(-(t - 10) / tau)), 0.0)
    s = step_samples(y, t, 13.0, 10.0)
    assert METRICS["rise_time"](s, "r") == pytest.approx(tau * np.log(9.0), rel=1e-4)   # 10-90 %
    assert METRICS["settling_time"](s, "r") == pytest.approx(tau * np.log(20.0), rel=1e-3)  # 5 % band
    assert METRICS["overshoot"](s, "r") == 0.0


def test_settling_of_an_underdamped_response():
    zeta, wn = 0.3, 0.5
    t = np.arange(0, 200, 0.002)
    y = second_order(zeta, wn, t)
    s = step_samples(y, t, 1.0, 0.0)
    settle = METRICS["settling_time"](s, "r")
    # Last time outside the 5 % band, found independently on a fine grid.
    outside = np.flatnonzero(np.abs(y - 1) > 0.05)
    assert settle == pytest.approx(t[outside[-1] + 1], abs=0.003)
    # The classic estimate 3/(zeta wn) = 20 s is close.
    assert settle == pytest.approx(3.0 / (zeta * wn), rel=0.15)


def test_unsettled_and_unmoved_responses_have_no_value():
    t = np.arange(0, 20, 0.01)
    growing = step_samples(np.where(t > 5, np.sin(t) * t, 0.0), t, 1.0, 5.0)
    assert METRICS["settling_time"](growing, "r") is None
    still = step_samples(np.zeros_like(t), t, 30.0, 5.0)
    assert METRICS["rise_time"](still, "r") is None


def test_max_min_rms_gate_fraction():
    t = np.linspace(0, 10, 1001)
    x = 2.0 * np.sin(2 * np.pi * t)  # RMS of a sine: amplitude / sqrt(2)
    s = Samples(t=t, signals={"x": x, "flag": t < 2.5}, completed=True, at_gate={"x": -1.5})
    assert METRICS["rms"](s, "x") == pytest.approx(2.0 / np.sqrt(2), rel=1e-3)
    assert METRICS["max_abs"](s, "x") == pytest.approx(2.0, rel=1e-4)
    assert METRICS["max"](s, "x") == pytest.approx(2.0, rel=1e-4)
    assert METRICS["min"](s, "x") == pytest.approx(-2.0, rel=1e-4)
    assert METRICS["gate_abs"](s, "x") == 1.5
    assert METRICS["fraction"](s, "flag") == pytest.approx(0.25, abs=0.001)
    assert METRICS["completed"](s) == 1.0
    assert METRICS["gate_abs"](Samples(t=t, signals={"x": x}, completed=False), "x") is None
    assert METRICS["max_abs"](Samples(t=t[:0], signals={"x": x[:0]}, completed=True), "x") is None
