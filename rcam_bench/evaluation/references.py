"""Reference sources: what the simulator asks for the references a controller sees.

A reference source has

- ``names``: the reference channels, :data:`rcam_bench.controller.REFERENCES`;
- ``reset(trim)``: called once with the batch's trim point;
- ``__call__(t, outputs) -> array (9, n)``: the references for outputs
  (21, n) of table 2.6 at time t;
- optionally ``status(t, outputs, refs) -> (finished, failures)``:
  ``finished`` a bool array (n,), ``failures`` a dict reason -> bool
  array (n,) of aircraft to end as failed;
- optionally ``engine_failures(t, outputs, refs) -> bool array (2, n)``:
  engines to fail now (events by path progress);
- optionally ``use_backend(name)``: called before ``reset`` with the
  flight's backend ("numba" or "numpy"), for a source that has kernels.

:class:`StraightLine` is the simplest: a straight path through each
aircraft's trim position along its trim track and flight-path angle, with
optional steps of airspeed, altitude or lateral offset at a given time
(the standard manoeuvres of evaluation.md section 3). :class:`Stacked`
puts sources side by side, each serving its own aircraft of one batch (the
evaluation flies its path scenarios, manoeuvres and margins together).
"""

from __future__ import annotations

import numpy as np

from rcam_bench.controller import REF, REFERENCES
from rcam_bench.flightplan import BatchPlan, FlightPlan, Segment, Step
from rcam_bench.model.signals import Y
from rcam_bench.model.trim import TrimResult


class StraightLine:
    """Straight-path references from each aircraft's trim point.

    Parameters
    ----------
    VA_ref: airspeed reference, scalar or (n,); None for the trim airspeed. [m/s]
    step_time: time of the reference steps. [s]
    dVA, dh, dlateral: step sizes of airspeed [m/s], altitude [m] and the
        path's lateral position (positive to the right) [m], scalars or (n,).
    """

    names = REFERENCES

    def __init__(self, VA_ref=None, step_time: float = np.inf, dVA=0.0, dh=0.0, dlateral=0.0):
        self.VA_ref = VA_ref
        self.step_time = float(step_time)
        self.dVA, self.dh, self.dlateral = dVA, dh, dlateral

    def reset(self, trim: TrimResult) -> None:
        y = trim.outputs
        n = trim.n
        self.origin = np.stack((y[Y["x"]], y[Y["y"]], -y[Y["z"]]))  # x north, y east, h up
        self.course = y[Y["chi"]].copy()
        self.gamma = y[Y["gamma"]].copy()
        va = y[Y["VA"]] if self.VA_ref is None else self.VA_ref
        self.va = np.broadcast_to(np.asarray(va, dtype=float), (n,)).copy()
        self.steps = [np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy() for v in (self.dVA, self.dh, self.dlateral)]
        # Constants of the line, computed once (a sample computed them for every aircraft again).
        self._cos, self._sin, self._tan = np.cos(self.course), np.sin(self.course), np.tan(self.gamma)
        self._no_step = np.zeros(n)

    def __call__(self, t: float, outputs: np.ndarray) -> np.ndarray:
        n = outputs.shape[1]
        dva, dh, dlat = self.steps if t >= self.step_time else (self._no_step,) * 3
        dx = outputs[Y["x"]] - self.origin[0]
        dy = outputs[Y["y"]] - self.origin[1]
        h = -outputs[Y["z"]]
        c, s = self._cos, self._sin
        along = dx * c + dy * s
        right = -dx * s + dy * c
        h_ref = self.origin[2] + along * self._tan + dh
        refs = np.zeros((len(REFERENCES), n))
        refs[REF["VA_ref"]] = self.va + dva
        refs[REF["h_ref"]] = h_ref
        refs[REF["e_lat"]] = right - dlat
        refs[REF["e_vert"]] = h - h_ref
        refs[REF["chi_ref"]] = self.course
        refs[REF["gamma_ref"]] = self.gamma
        refs[REF["s"]] = along
        return refs

    LENGTH = 50000.0
    """Length of the straight line in the flight plan (the line goes on beyond). [m]"""

    def flight_plan(self, n: int) -> BatchPlan:
        """Each aircraft's plan: its straight line (segment "L1") and its step."""
        plans, cache = [], {}
        for i in range(n):
            step = None
            if np.isfinite(self.step_time):
                step = Step(self.step_time, *(float(v[i]) for v in self.steps))
            key = (tuple(self.origin[:, i]), self.course[i], self.gamma[i], self.va[i], step)
            if key not in cache:
                seg = Segment("L1", "straight", tuple(float(v) for v in self.origin[:, i]), float(self.course[i]),
                              self.LENGTH, gamma_start=float(self.gamma[i]), gamma_end=float(self.gamma[i]),
                              s_start=0.0, s_end=self.LENGTH)
                cache[key] = FlightPlan((seg,), float(self.va[i]), step)
            plans.append(cache[key])
        return BatchPlan(plans)


class Stacked:
    """Reference sources side by side in one batch: ``parts`` is a list of
    (slice of aircraft, source). Each source sees only its own aircraft's
    outputs and trim points, so its references are those it gives flying
    alone; ``status`` and ``engine_failures`` of a source that lacks them
    never end an aircraft nor fail an engine."""

    names = REFERENCES

    def __init__(self, parts):
        self.parts = [(sl, src) for sl, src in parts]
        self._whole = None

    def _alone(self, n: int):
        """The one source, when it covers every aircraft of the batch (asked at every sample)."""
        if len(self.parts) == 1 and range(n)[self.parts[0][0]] == range(n):
            return self.parts[0][1]
        return None

    def use_backend(self, name: str) -> None:
        """Tell each source that can use a backend which one the flight uses."""
        for _, src in self.parts:
            if hasattr(src, "use_backend"):
                src.use_backend(name)

    def reset(self, trim: TrimResult) -> None:
        for sl, src in self.parts:
            src.reset(trim.take(sl))
        self._whole = self._alone(trim.n)

    def __call__(self, t: float, outputs: np.ndarray) -> np.ndarray:
        if self._whole is not None:
            return self._whole(t, outputs)
        refs = np.zeros((len(REFERENCES), outputs.shape[1]))
        for sl, src in self.parts:
            refs[:, sl] = src(t, outputs[:, sl])
        return refs

    def flight_plan(self, n: int):
        """Every aircraft's plan from its source (None if a source has none)."""
        if not all(hasattr(src, "flight_plan") for _, src in self.parts):
            return None
        return BatchPlan([p for sl, src in self.parts for p in src.flight_plan(sl.stop - sl.start).plans])

    def status(self, t, outputs, refs):
        n = outputs.shape[1]
        if self._whole is not None and hasattr(self._whole, "status"):
            return self._whole.status(t, outputs, refs)
        finished, failures = np.zeros(n, dtype=bool), {}
        for sl, src in self.parts:
            if hasattr(src, "status"):
                done, fails = src.status(t, outputs[:, sl], refs[:, sl])
                finished[sl] = done
                for reason, mask in fails.items():
                    failures.setdefault(reason, np.zeros(n, dtype=bool))[sl] = mask
        return finished, failures

    def engine_failures(self, t, outputs, refs):
        if self._whole is not None and hasattr(self._whole, "engine_failures"):
            return np.asarray(self._whole.engine_failures(t, outputs, refs), bool)
        out = np.zeros((2, outputs.shape[1]), dtype=bool)
        for sl, src in self.parts:
            if hasattr(src, "engine_failures"):
                out[:, sl] = src.engine_failures(t, outputs[:, sl], refs[:, sl])
        return out
