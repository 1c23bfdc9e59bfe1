"""The metrics criteria are computed with: code, where the criteria are data.

Every metric takes a :class:`Samples` (one aircraft's signals over the
samples a criterion selects) and returns a float in SI units (or None when
it cannot be computed, which fails the criterion). Step-response metrics
take the response, its target and the step time.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass
class Samples:
    """One aircraft's signals over the selected samples.

    Attributes
    ----------
    t: times, shape (k,). [s]
    signals: name -> array (k,), SI units.
    completed: the flight reached its end (gate or duration) without failing.
    at_gate: name -> value at the gate (None if never reached).
    extra: metric-specific inputs (step target and time, margins).
    """

    t: np.ndarray
    signals: dict
    completed: bool
    at_gate: dict | None = None
    extra: dict | None = None


def _sig(s: Samples, name):
    x = s.signals[name]
    return x[np.isfinite(x)]


def max_abs(s: Samples, signal):
    x = _sig(s, signal)
    return float(np.max(np.abs(x))) if x.size else None


def maximum(s: Samples, signal):
    x = _sig(s, signal)
    return float(np.max(x)) if x.size else None


def minimum(s: Samples, signal):
    x = _sig(s, signal)
    return float(np.min(x)) if x.size else None


def rms(s: Samples, signal):
    x = _sig(s, signal)
    return float(np.sqrt(np.mean(x * x))) if x.size else None


def gate_abs(s: Samples, signal):
    if s.at_gate is None or signal not in s.at_gate:
        return None
    return float(abs(s.at_gate[signal]))


def completed(s: Samples, signal=None):
    return 1.0 if s.completed else 0.0


def fraction(s: Samples, signal):
    """Fraction of the samples where a boolean signal is true. [-]"""
    x = s.signals[signal]
    return float(np.mean(x)) if x.size else None


def rise_time(s: Samples, signal):
    """Time from 10 % to 90 % of the step (first crossings). [s]"""
    t, y = normalised_step(s, signal)
    if t is None:
        return None
    t10, t90 = crossing(t, y, 0.1), crossing(t, y, 0.9)
    return None if t10 is None or t90 is None else t90 - t10


def settling_time(s: Samples, signal, band=0.05):
    """Time from the step until the response stays within +-band of the target. [s]"""
    t, y = normalised_step(s, signal)
    if t is None:
        return None
    outside = np.flatnonzero(np.abs(y - 1.0) > band)
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    if last == y.size - 1:
        return None  # never settled within the record
    return float(t[last + 1] - t[0])


def overshoot(s: Samples, signal):
    """Peak beyond the target as a fraction of the step. [-]"""
    t, y = normalised_step(s, signal)
    if t is None:
        return None
    return float(max(0.0, np.max(y) - 1.0))


def normalised_step(s: Samples, signal):
    """(t, response / target) from the step time on, or (None, None) without a step."""
    target, t_step = s.extra["target"], s.extra["step_time"]
    after = s.t >= t_step
    if not after.any() or target == 0:
        return None, None
    return s.t[after], s.signals[signal][after] / target


def crossing(t, y, level):
    """The time y first reaches ``level``, interpolated between samples, or None."""
    idx = np.flatnonzero(y >= level)
    if idx.size == 0:
        return None
    i = idx[0]
    if i == 0:
        return float(t[0])
    # Linear interpolation between the samples around the crossing.
    return float(t[i - 1] + (level - y[i - 1]) * (t[i] - t[i - 1]) / (y[i] - y[i - 1]))


METRICS: dict[str, Callable] = {
    "max_abs": max_abs,
    "max": maximum,
    "min": minimum,
    "rms": rms,
    "gate_abs": gate_abs,
    "completed": completed,
    "fraction": fraction,
    "rise_time": rise_time,
    "settling_time": settling_time,
    "overshoot": overshoot,
}
"""Metric name -> function(samples, signal) -> value in SI (or None)."""

STEP_METRICS = frozenset({"rise_time", "settling_time", "overshoot"})

NO_VALUE = {
    "rise_time": "the response never went from 10 % to 90 % of the step",
    "settling_time": "the response had not stayed within 5 % of the step when its record ended",
    "overshoot": "no response after the step was recorded",
    "gate_abs": "the gate was not reached",
}
"""Why a metric has no value on a flight flown to its end (else: no samples in the window)."""


# --- where a value was reached ---------------------------------------------------

def _nan_arg(x, pick):
    return None if x.size == 0 or not np.isfinite(x).any() else int(pick(x))


def _peak_abs(s: Samples, signal):
    return _nan_arg(np.abs(np.asarray(s.signals[signal], dtype=float)), np.nanargmax)


def _first_true(s: Samples, signal):
    hit = np.flatnonzero(s.signals[signal])
    return int(hit[0]) if hit.size else None


def _last(s: Samples, signal=None):
    return s.t.size - 1 if s.t.size else None


def _step_peak(s: Samples, signal):
    after = np.flatnonzero(s.t >= s.extra["step_time"])
    if after.size == 0:
        return None
    k = _nan_arg(np.asarray(s.signals[signal], dtype=float)[after] / (s.extra["target"] or 1.0), np.nanargmax)
    return None if k is None else int(after[k])


PEAKS: dict[str, Callable] = {
    "max_abs": _peak_abs,
    "max": lambda s, sig: _nan_arg(np.asarray(s.signals[sig], dtype=float), np.nanargmax),
    "min": lambda s, sig: _nan_arg(np.asarray(s.signals[sig], dtype=float), np.nanargmin),
    "rms": _peak_abs,
    "fraction": _first_true,
    "gate_abs": _last,
    "completed": _last,
    "overshoot": _step_peak,
}
"""Metric name -> function(samples, signal) -> the index into ``samples.t``
of the sample that makes the value: the peak of a max, the largest |x| of
an rms, the first sample of a fraction, the gate, the end of a flight, the
peak of a step response. Metrics of a whole window (rise and settling
times, margins) have none."""
