"""The closed-loop simulator: a batch of aircraft, a controller, an environment.

Per plant step (RK4, 100 Hz by default) the simulator

1. samples the environment (held over the step);
2. at the controller's sample times (a multiple of the plant step),
   evaluates the outputs of table 2.6 (from the RK4 first stage, so they
   cost nothing extra), asks the reference source for the references,
   calls the controller and holds its increments (zero-order hold);
3. passes the increments through each aircraft's input delay (a whole
   number of plant steps, trim before t = 0) to the actuators;
4. records everything, then integrates.

Each aircraft ends on its own: when it diverges (non-finite state, |phi| >
90 deg, h < 0, or a failure the reference source reports), when the
reference source says it has finished, when its controller output is not
finite, or at its time limit. An ended aircraft is frozen and its
controller sees its last measurements; the others fly on. A controller
that raises, hangs or returns a malformed value ends every aircraft still
flying, and the simulator returns what was flown up to then together with
the error.

Open-loop flights (:func:`simulate`) are flights of a controller that
replays given increments.
"""

from __future__ import annotations

import contextlib
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from rcam_bench import interrupts
from rcam_bench.controller import (
    EVALUATION_VERSION,
    INCREMENTS,
    MEASUREMENTS,
    REFERENCES,
    ControllerInfo,
    claimed_sample_time,
)
from rcam_bench.errors import ControllerError, StateError, real, whole
from rcam_bench.evaluation.advance import END_TEXT, STOPPED, PlantBatch, record_array
from rcam_bench.model import parameters as P
from rcam_bench.model.backend import resolve
from rcam_bench.model.equations import check_finite
from rcam_bench.model.plant import PLANT_DT, PLANT_STATES, batch_outputs, initial_plant_state
from rcam_bench.model.signals import CONTROLS, OUTPUTS, WINDS
from rcam_bench.model.trim import TrimResult
from rcam_bench.plugins.runner import InProcessRunner

_MEAS_ROWS = slice(0, len(MEASUREMENTS))
"""The measurements are the outputs' first rows: a slice, a view, where an index would copy them every sample."""
assert OUTPUTS[_MEAS_ROWS] == MEASUREMENTS


@dataclass
class Event:
    """Something that happened to one aircraft during a flight."""

    t: float
    aircraft: int
    kind: str
    detail: str = ""

    def to_dict(self) -> dict:
        return {"t": self.t, "aircraft": self.aircraft, "kind": self.kind, "detail": self.detail}


@dataclass
class FlightRecord:
    """Time histories of a batch flight, every channel named.

    Attributes
    ----------
    t: record times, shape (k,). [s]
    states: plant states, shape (k, 17, n) (``plant.PLANT_STATES``).
    increments: controller increments as held (before the delay), (k, 5, n). [rad]
    commands: commanded positions reaching the actuators (trim + delayed
        increments), (k, 5, n). [rad]
    references: (k, 10, n) (``controller.REFERENCES``).
    winds: wind inputs, (k, 6, n). [m/s]
    failed: engine-failure flags, (k, 2, n).
    aircraft: the batch's parameters.
    trim: the trim point the flight started from.
    end_index: last valid record index per aircraft, shape (n,).
    end_reason: why each aircraft ended ("finished", "time limit",
        "diverged: ...", "controller: ..."), list of n strings.
    events: engine failures, ends and other events, in time order.
    error: the controller error that stopped the run, or None.
    dt: plant step; record_every: recording interval in plant steps.
    wall_time, controller_time: the flight's wall time and the controller's share. [s]
    interrupted_at: time at which a SIGINT/SIGTERM stopped the flight, or None. [s]
    outputs: the 21 outputs of table 2.6, (k, 21, n), of each record's state in
        its wind: written as the compiled backend flies, else computed on first use.
    backend: the backend that flew it (and computes the outputs).
    """

    t: np.ndarray
    states: np.ndarray
    increments: np.ndarray
    commands: np.ndarray
    references: np.ndarray
    winds: np.ndarray
    failed: np.ndarray
    aircraft: P.Aircraft
    trim: TrimResult | None
    end_index: np.ndarray
    end_reason: list
    events: list = field(default_factory=list)
    error: ControllerError | None = None
    dt: float = PLANT_DT
    record_every: int = 1
    wall_time: float = 0.0
    controller_time: float | None = None
    interrupted_at: float | None = None
    backend: str = "numpy"
    _outputs: np.ndarray | None = field(default=None, repr=False)

    @property
    def n(self) -> int:
        return self.states.shape[2]

    @property
    def outputs(self) -> np.ndarray:
        if self._outputs is None:
            with np.errstate(all="ignore"):
                self._outputs = batch_outputs(self.states, self.winds, self.aircraft, self.backend)
        return self._outputs

    @property
    def completed(self) -> np.ndarray:
        """Aircraft that finished or reached their time limit, shape (n,)."""
        return np.array([r in ("finished", "time limit") for r in self.end_reason])

    def __getitem__(self, name: str) -> np.ndarray:
        """A channel by name, shape (k, n): an output, a plant state, a
        reference, a wind, ``<control>_cmd`` (commanded position) or
        ``<control>_inc`` (controller increment)."""
        if name in OUTPUTS:
            return self.outputs[:, OUTPUTS.index(name)]
        if name in PLANT_STATES:
            return self.states[:, PLANT_STATES.index(name)]
        if name in REFERENCES:
            return self.references[:, REFERENCES.index(name)]
        if name in WINDS:
            return self.winds[:, WINDS.index(name)]
        base, _, suffix = name.rpartition("_")
        if base in CONTROLS and suffix in ("cmd", "inc"):
            arr = self.commands if suffix == "cmd" else self.increments
            return arr[:, CONTROLS.index(base)]
        raise KeyError(
            f"unknown channel {name!r}; channels are the outputs {OUTPUTS}, the states {PLANT_STATES}, "
            f"the references {REFERENCES}, the winds {WINDS} and <control>_cmd / <control>_inc"
        )

    def columns(self, cols: slice) -> FlightRecord:
        """The aircraft of ``cols`` (a slice) as a record of their own: views
        of this one's arrays up to the last of their ends, their events
        renumbered from 0; the wall and controller times are the batch's."""
        idx = range(self.n)[cols]
        if idx.step != 1:
            raise ValueError("columns: expected a slice with step 1")
        k = int(self.end_index[cols].max()) + 1 if len(idx) else 1
        events = [Event(e.t, e.aircraft - idx.start, e.kind, e.detail) for e in self.events if e.aircraft in idx]
        return FlightRecord(
            t=self.t[:k], states=self.states[:k, :, cols], increments=self.increments[:k, :, cols],
            commands=self.commands[:k, :, cols], references=self.references[:k, :, cols],
            winds=self.winds[:k, :, cols], failed=self.failed[:k, :, cols], aircraft=self.aircraft.take(cols),
            trim=None if self.trim is None else self.trim.take(cols), end_index=self.end_index[cols],
            end_reason=self.end_reason[cols], events=events, error=self.error, dt=self.dt,
            record_every=self.record_every, wall_time=self.wall_time, controller_time=self.controller_time,
            interrupted_at=self.interrupted_at, backend=self.backend,
            _outputs=None if self._outputs is None else self._outputs[:k, :, cols])

    def channel(self, name: str, i: int) -> np.ndarray:
        """Aircraft i's channel up to its end, shape (k_i,)."""
        return self[name][: self.end_index[i] + 1, i]

    def time(self, i: int) -> np.ndarray:
        """Aircraft i's record times up to its end, shape (k_i,)."""
        return self.t[: self.end_index[i] + 1]


def _per_aircraft(name: str, value, shape: tuple, what: str) -> np.ndarray:
    """``value`` as floats broadcast to ``shape`` (the batch's), or StateError naming the shape it needs
    (numpy's broadcasting error had surfaced as it was)."""
    a = P.real_array(name, value, None, StateError)
    try:
        if len(shape) == 2 and a.ndim == 1:
            # One value per row, the same for every aircraft. numpy would broadcast a row of n values over the
            # rows instead: a (3,) wind at n = 3 had been every component of the wind per aircraft, unsaid.
            if a.shape != shape[:1]:
                raise ValueError
            a = a[:, None]
        return np.broadcast_to(a, shape)
    except (ValueError, TypeError):
        got = getattr(np.asarray(value, dtype=object), "shape", None)
        every = f" (or ({shape[0]},) for every aircraft)" if len(shape) == 2 else ""
        raise StateError(f"{name}: expected {what}, an array of shape {shape}{every}, received shape {got}") from None


class ScheduleController:
    """Replays given increments: None (hold trim), an array (5, n), an array
    (steps, 5, n) with one per plant step, or a callable ``f(t) -> (5, n)``.
    Its :meth:`block` hands the simulator many plant steps' increments at once."""

    name = "open loop"
    version = "0"
    uses_measurements = False

    def __init__(self, increments, dt: float, steps: int, n: int):
        self.sample_time = dt
        self._dt = dt
        self._n = n
        if increments is None:
            increments = np.zeros((len(CONTROLS), n))
        inc = increments if callable(increments) else P.real_array("increments", increments, None, StateError)
        if not callable(inc) and inc.shape not in ((5, n), (steps + 1, 5, n), (steps, 5, n)):
            raise StateError(
                f"increments: expected shape (5, {n}) or ({steps}, 5, {n}) (one per step) or a callable, "
                f"received {inc.shape}"
            )
        if not callable(inc) and not np.all(np.isfinite(inc)):
            raise StateError("increments: every value must be finite")
        self._inc = inc

    def reset(self, n, info):
        pass

    def _at(self, t):
        if callable(self._inc):
            out = P.real_array(f"increments({t:g})", self._inc(t), None, StateError)
            if out.shape != (5, self._n):
                raise StateError(f"increments({t:g}): expected shape (5, {self._n}), received {out.shape}")
            if not np.all(np.isfinite(out)):
                raise StateError(f"increments({t:g}): every value must be finite")
            return out
        if self._inc.ndim == 2:
            return self._inc
        i = min(int(round(t / self._dt)), self._inc.shape[0] - 1)
        return self._inc[i]

    def step(self, t, measurements, references):
        return self._at(t)

    def block(self, i0: int, m: int) -> np.ndarray:
        """Increments of plant steps i0 .. i0 + m - 1: (1, 5, n) when held, else (m, 5, n)."""
        if not callable(self._inc) and self._inc.ndim == 2:
            return self._inc[None]
        if not callable(self._inc):
            idx = np.minimum(np.arange(i0, i0 + m), self._inc.shape[0] - 1)
            return self._inc[idx]
        return np.stack([self._at((i0 + k) * self._dt) for k in range(m)])


class _NoReferences:
    names = REFERENCES

    def reset(self, trim):
        pass

    def __call__(self, t, outputs):
        return np.zeros((len(REFERENCES), outputs.shape[1]))


def _as_runner(controller):
    """A runner for a controller object (runners pass through)."""
    if hasattr(controller, "identity") and hasattr(controller, "close"):
        return controller
    return InProcessRunner.for_object(controller, step_timeout=None, run_timeout=None)


class _Ends:
    """Why and when each aircraft ended, and the events of a flight."""

    def __init__(self, n: int):
        self.reason = [""] * n
        self.events: list[Event] = []

    def end(self, plant, mask, reason: str, t: float):
        """End the aircraft of ``mask`` still flying, now (before this step's record)."""
        hit = mask & plant.active
        if not np.count_nonzero(hit):
            return
        for a in np.flatnonzero(hit):
            self.reason[a] = reason
            self.events.append(Event(t, int(a), "end", reason))
        plant.active &= ~mask

    def collect(self, plant, before, finishing, engine_seen):
        """Name the ends and engine failures the plant met in its last advance."""
        ended = before > plant.active  # flying before, not now
        for a in np.flatnonzero(ended) if np.count_nonzero(ended) else ():
            code, t = int(plant.end_code[a]), float(plant.end_step[a] * plant.dt)
            if code == STOPPED:
                reason = "finished" if finishing[a] else "time limit"
            else:
                reason = f"{END_TEXT[code]} at t = {t:.2f} s"
            self.reason[a] = reason
            self.events.append(Event(t, int(a), "end", reason))
        failed = (plant.fail_step >= 0) > engine_seen  # failed, not yet named
        for e, a in zip(*np.nonzero(failed)) if np.count_nonzero(failed) else ():
            t = float(plant.fail_step[e, a] * plant.dt)
            self.events.append(Event(t, int(a), "engine failure", f"engine {e + 1}"))
            engine_seen[e, a] = True


def sample_time_problem(ts, dt: float = PLANT_DT) -> str | None:
    """Why ``ts`` cannot be a controller's sample time (a finite multiple of
    the plant step, at least one step), or None."""
    value = claimed_sample_time(ts)
    fix = f"a positive multiple of the plant step {dt:g} s (0.02 s, 50 Hz, is the default)"
    if not isinstance(value, float):
        return f"controller sample_time {value!r} is not a number of seconds; give {fix}"
    if np.isfinite(value) and value > 0:
        ratio = value / dt  # inf for a value near the largest float
        if ratio >= 2.0**53:
            return f"controller sample_time {value!r} s is more plant steps than a flight can count; give {fix}"
        if round(ratio) >= 1 and abs(ratio - round(ratio)) < 1e-9:
            return None
    return f"controller sample_time {value!r} s is not {fix}"


def _stop_steps(t_limit, dt):
    """Per aircraft, the first plant step i with i dt >= t_limit - 1e-9 (its last record)."""
    k = np.ceil((t_limit - 1e-9) / dt).astype(np.int64)
    k = np.where((k - 1) * dt >= t_limit - 1e-9, k - 1, k)
    return np.where(k * dt < t_limit - 1e-9, k + 1, k)


class ClosedLoop:
    """One batch flight, advanced one controller sample at a time.

    The pieces of a flight, in the order :func:`fly` calls them (the
    Gymnasium environment calls the same ones, with an agent in place of a
    controller)::

        loop = ClosedLoop(trim, sample_time, t_final, ...)
        info = loop.start()                 # the reference source reset; the controller's info
        while (sample := loop.sample()) is not None:
            t, measurements, references = sample
            loop.hold(t, increments)        # (5, n): held over the next sample
        record = loop.record()

    :meth:`sample` checks the interrupt, asks the reference source and
    returns None once every aircraft has ended; :meth:`hold` ends the aircraft
    given non-finite increments, applies the reference source's verdicts
    (finished, failed, engine failures) and advances the plant to the next
    sample in one call (:class:`~rcam_bench.evaluation.advance.PlantBatch`);
    :meth:`fail` ends every aircraft for a controller error. Parameters are
    those of :func:`fly`.

    A flight of one aircraft is numpy's fixed cost per call, tens of calls a
    sample: the tests asked at every sample are ``np.count_nonzero`` (0.4 us
    on a few aircraft, ``.any()`` 1.5 us).
    """

    def __init__(self, trim: TrimResult, sample_time, t_final, *, state=None, dt: float = PLANT_DT, references=None,
                 wind=None, delays=None, engine_failure_time=None, gains=None, record_every: int = 1,
                 progress: bool = False, label: str = "flying", backend: str | None = None):
        if not isinstance(trim, TrimResult):  # None had ended in "'NoneType' object has no attribute 'n'"
            raise StateError(f"trim: expected a trim point (rcam_bench.trim(...)), received {type(trim).__name__}")
        n = self.n = trim.n
        self.trim, self.dt = trim, dt
        self.refsrc = references if references is not None else _NoReferences()
        X0 = initial_plant_state(trim.state if state is None else state, trim.controls)
        self.trim_controls = trim.controls.copy()
        t_limit = np.broadcast_to(np.asarray(t_final, dtype=float), (n,)).copy()
        if not np.all(t_limit > 0):
            raise StateError(f"t_final must be positive, received {t_final}")
        if not np.all(t_limit / dt < 2.0**53):  # inf, or more steps than an index holds
            raise StateError(f"t_final must be a finite time in seconds, received {t_final}")
        problem = sample_time_problem(sample_time, dt)
        if problem:
            raise StateError(problem)
        ts = claimed_sample_time(sample_time)
        self.sample_time, self.ratio = ts, round(ts / dt)
        if whole(record_every) is None or record_every < 1:  # 0 had been a ZeroDivisionError, 2.5 a TypeError
            raise StateError(f"record_every: give a whole number of plant steps >= 1, received {record_every!r}")
        record_every = whole(record_every)
        delay_steps = np.zeros(n, dtype=int)
        if delays is not None:
            d = _per_aircraft("delays", delays, (n,), "one input delay per aircraft [s]")
            k = np.round(d / dt)
            if np.any(d < 0) or np.any(d > 0.5 + 1e-12) or np.any(np.abs(k * dt - d) > 1e-9):
                raise StateError(f"delays must lie in 0 to 0.5 s and be multiples of the plant step {dt:g} s, "
                                 f"received {d}")
            delay_steps = k.astype(int)
        environment = wind if hasattr(wind, "advance") else None
        self.held_wind = None
        if environment is None:
            self.held_wind = np.zeros((len(WINDS), n)) if wind is None else \
                _per_aircraft("wind", wind, (6, n), "the wind and gust inputs, or an environment")
            check_finite("wind", self.held_wind, WINDS)
        self.gain = None if gains is None else _per_aircraft("gains", gains, (len(INCREMENTS), n),
                                                             "a factor on each increment")
        fail_t = np.full((2, n), np.inf) if engine_failure_time is None else \
            _per_aircraft("engine_failure_time", engine_failure_time, (2, n), "when engines 1 and 2 fail [s]").copy()
        if np.isnan(fail_t).any():  # a NaN had meant "never" unsaid
            raise StateError("engine_failure_time: give times in seconds, or inf for an engine that never fails; "
                             "received NaN")
        self.steps = steps = int(np.ceil(t_limit.max() / dt - 1e-9))
        self.plant = PlantBatch(
            X0, self.trim_controls, trim.aircraft, dt, steps, _stop_steps(t_limit, dt), delay_steps, fail_t,
            environment, self.held_wind, record_every, resolve(backend),
            record_fail=engine_failure_time is not None or hasattr(self.refsrc, "engine_failures"),
            # A record per controller sample: its outputs are the measurements the controller was given, copied.
            record_outputs=record_every == self.ratio)
        self.record_every = record_every
        self.const_refs = references is None
        k_max = self.plant.k_max
        self.rec_ref = np.broadcast_to(np.zeros((len(REFERENCES), n)), (k_max, len(REFERENCES), n)) \
            if self.const_refs else record_array(k_max, len(REFERENCES), n)
        self.ends = _Ends(n)
        self.error: ControllerError | None = None
        self.interrupted_at: float | None = None
        self.finishing = np.zeros(n, dtype=bool)
        self.engine_seen = np.zeros((2, n), dtype=bool)
        self.refs = np.zeros((len(REFERENCES), n))
        self.last_meas = np.zeros((len(MEASUREMENTS), n))
        self.i = 0
        self.y = None
        self.bar = _Progress(progress, steps * dt, label)
        self.wall0 = time.perf_counter()

    @property
    def t(self) -> float:
        """Time of the next sample. [s]"""
        return self.i * self.dt

    @property
    def active(self) -> np.ndarray:
        """Aircraft still flying, shape (n,)."""
        return self.plant.active

    def start(self) -> ControllerInfo:
        """Reset the reference source, take the first measurement (and its
        checks); returns what the controller is told at reset."""
        if hasattr(self.refsrc, "use_backend"):
            self.refsrc.use_backend(self.plant.backend)
        self.refsrc.reset(self.trim)
        plan = self.refsrc.flight_plan(self.n) if hasattr(self.refsrc, "flight_plan") else None
        # The controller's own copies, as an isolated controller's are: what it writes into them cannot
        # change the flight or the references it is scored on.
        if plan is not None:
            plan = plan.replica()
            plan.use_backend(self.plant.backend)
        info = ControllerInfo(n=self.n, sample_time=self.sample_time, trim_controls=self.trim_controls.copy(),
                              evaluation_version=EVALUATION_VERSION, flight_plan=plan)
        self.wall0 = time.perf_counter()
        self._advance(np.zeros((1, len(INCREMENTS), self.n)), 0)
        return info

    def sample(self):
        """(t, measurements (15, n), references (10, n)) at the next sample, or
        None when the flight is over. Ended aircraft show their last
        measurements. An interrupt (SIGINT/SIGTERM) ends every aircraft."""
        if self.i > self.steps or not np.count_nonzero(self.plant.active) or self._interrupted():
            return None
        t = self.t
        self.refs = self.refsrc(t, self.y)
        meas = self.y[_MEAS_ROWS]
        fresh = self.plant.active & np.isfinite(meas).all(axis=0)
        np.copyto(self.last_meas, meas, where=fresh[None, :])
        return t, self.last_meas, self.refs

    def measurements(self) -> np.ndarray:
        """Every aircraft's measurements now, (15, n): an ended aircraft shows
        its outputs where it ended (its last finite ones where those are not)."""
        meas = self.y[_MEAS_ROWS]
        return np.where(np.isfinite(meas).all(axis=0), meas, self.last_meas)

    def observe(self):
        """(t, measurements, references) of every aircraft now, whatever has
        ended: an agent's final observation (:meth:`sample` is what a flight
        asks)."""
        t = self.t
        self.refs = self.refsrc(t, self.y)
        return t, self.measurements(), self.refs

    def hold(self, t: float, increments: np.ndarray) -> None:
        """Hold the controller's increments (5, n) over the next sample:
        aircraft given non-finite ones end; the reference source's verdicts
        apply; the plant advances."""
        plant, ends = self.plant, self.ends
        finite = np.isfinite(increments)
        bad = () if finite.all() else np.flatnonzero(~finite.all(axis=0) & plant.active)
        for a in bad:
            rows = [INCREMENTS[r] for r in np.flatnonzero(~np.isfinite(increments[:, a]))]
            ends.end(plant, np.eye(1, plant.n, a, dtype=bool)[0],
                     f"controller: step returned non-finite increments ({', '.join(rows)}) at t = {t:.2f} s", t)
        held = np.where(plant.active, increments if self.gain is None else increments * self.gain, 0.0)[None]
        self._verdicts(t)
        self._advance(held, min(self.ratio, self.steps + 1 - self.i))

    def _verdicts(self, t: float) -> None:
        """The reference source's verdicts at a sample: failures, finishing, engine failures."""
        plant, refsrc, y = self.plant, self.refsrc, self.y
        if hasattr(refsrc, "status"):
            finished, failures = refsrc.status(t, y, self.refs)
            for reason, mask in failures.items():
                mask = np.asarray(mask, bool)
                if np.count_nonzero(mask):  # the reason's text only for an aircraft it ends
                    self.ends.end(plant, mask, f"diverged: {reason} at t = {t:.2f} s", t)
            done = np.asarray(finished, bool) & plant.active
            if np.count_nonzero(done):
                self.finishing |= done
                plant.stop_step[done] = np.minimum(plant.stop_step[done], self.i)
        if hasattr(refsrc, "engine_failures"):
            trigger = np.asarray(refsrc.engine_failures(t, y, self.refs), bool)
            if np.count_nonzero(trigger):
                trigger &= np.isinf(plant.fail_t) & plant.active
                plant.fail_t[trigger] = t

    def _advance(self, held: np.ndarray, m: int) -> None:
        """The plant over m plant steps with ``held`` (1 or m, 5, n); the ends it met named."""
        before = self.plant.active.copy()
        j0 = self.plant.records
        self.y, _ = self.plant.advance(held, m)
        self.i += m
        if not self.const_refs:
            self.rec_ref[j0:self.plant.records] = self.refs
        self.ends.collect(self.plant, before, self.finishing, self.engine_seen)
        if m:
            self.bar.update(self.i * self.dt)

    def replay(self, schedule: ScheduleController) -> None:
        """Fly an open-loop schedule to the end, in blocks of plant steps
        (about a second of work per call). Its records' outputs are computed from them afterwards, if asked:
        within a block there is no measurement to copy them from."""
        self.plant.records_outputs = False
        while self.i <= self.steps and self.plant.active.any() and not self._interrupted():
            t = self.t
            m = min(max(self.ratio, 2_000_000 // self.n), self.steps + 1 - self.i)
            try:
                held = schedule.block(self.i, m)
            except StateError as exc:
                self.fail(ControllerError(str(exc), phase="step", t=t))
                return
            self._advance(held if self.gain is None else held * self.gain, m)

    def _interrupted(self) -> bool:
        """Whether a SIGINT/SIGTERM asks to stop: it ends every aircraft now."""
        if not interrupts.requested():
            return False
        t = self.t
        reason = f"interrupted ({interrupts.signal_name()}) at t = {t:.2f} s"
        self.ends.end(self.plant, self.plant.active.copy(), reason, t)
        self.interrupted_at = t
        return True

    def fail(self, error: ControllerError) -> None:
        """A controller error: every aircraft still flying ends now."""
        self.error = error
        self.ends.end(self.plant, self.plant.active.copy(), f"controller: {error}", self.t)

    def record(self, controller_time: float | None = None) -> FlightRecord:
        """The flight's record; aircraft still flying end at their time limit."""
        plant, n = self.plant, self.n
        self.bar.close()
        self.ends.end(plant, plant.active.copy(), "time limit", self.steps * self.dt)
        if plant.records == 0:
            # Nothing flown (the controller failed at its reset, or a signal came first): the one record
            # is the initial state, the trim controls held and the references there, not the zeros of an
            # unwritten record, which had scored an airspeed of 0 m/s and every actuator on a limit.
            plant.rec_X[0] = plant.X
            plant.rec_cmd[0] = plant.trim
            if plant.record_wind:
                plant.rec_w[0] = plant.wind
            if not self.const_refs:
                self.rec_ref[0] = self.refsrc(self.t, self.y)
        k = max(int(plant.end_index.max()) + 1, 1)
        k = min(k, max(plant.records, 1))
        record = FlightRecord(
            t=plant.rec_t[:k], states=plant.rec_X[:k], increments=plant.rec_inc[:k], commands=plant.rec_cmd[:k],
            references=self.rec_ref[:k],
            winds=plant.rec_w[:k] if plant.record_wind else np.broadcast_to(self.held_wind, (k, len(WINDS), n)),
            failed=plant.rec_fail[:k] if plant.record_fail else np.broadcast_to(False, (k, 2, n)),
            aircraft=self.trim.aircraft, trim=self.trim, end_index=np.minimum(plant.end_index, k - 1),
            end_reason=self.ends.reason, events=sorted(self.ends.events, key=lambda e: (e.t, e.aircraft)),
            error=self.error, dt=self.dt, record_every=self.record_every, backend=plant.backend,
            # The compiled loop's outputs of each record it wrote (a never-flown record is written here, above).
            _outputs=plant.rec_y[:k] if plant.records_outputs and plant.records else None,
        )
        record.wall_time = time.perf_counter() - self.wall0
        record.controller_time = controller_time
        record.interrupted_at = self.interrupted_at
        return record


def fly(
    trim: TrimResult,
    controller,
    t_final,
    *,
    state=None,
    dt: float = PLANT_DT,
    references=None,
    wind=None,
    delays=None,
    engine_failure_time=None,
    gains=None,
    record_every: int = 1,
    progress: bool = False,
    label: str = "flying",
    backend: str | None = None,
) -> FlightRecord:
    """Fly a batch closed loop.

    Parameters
    ----------
    trim: the batch's trim point (states, controls, aircraft); the trim
        controls are what the increments are added to.
    controller: a controller object, or a runner from
        :mod:`rcam_bench.plugins.runner` (in process or isolated).
    t_final: time limit, scalar or per aircraft (n,). [s]
    state: initial aircraft states (12, n); default the trim states.
    dt: plant step. [s]
    references: a reference source (see :mod:`rcam_bench.evaluation.references`);
        default all zeros.
    wind: None (calm), an array (6, n) held throughout, or an environment.
    delays: input delay per aircraft, 0 to 0.5 s, multiples of dt. [s]
    engine_failure_time: (2, n) times at which engines 1 and 2 fail (inf never). [s]
    gains: factors on the controller's increments, (5, n) (robustness margins).
    record_every: record every this many plant steps.
    progress: show a progress bar on a terminal for runs over 2 s.
    backend: "numba", "numpy" or None for the default (see :mod:`rcam_bench.model.backend`);
        the record's outputs are computed on the same backend.

    Returns
    -------
    :class:`FlightRecord`; ``record.error`` holds a controller error that
    stopped the run (everything flown until then is kept).

    Per controller sample: the sample (divergence, references, measurements),
    the controller, then the increments held while the plant advances to the
    next sample (:class:`ClosedLoop`).
    """
    runner = _as_runner(controller)
    loop = ClosedLoop(trim, runner.sample_time, t_final, state=state, dt=dt, references=references, wind=wind,
                      delays=delays, engine_failure_time=engine_failure_time, gains=gains,
                      record_every=record_every, progress=progress, label=label, backend=backend)
    timing = getattr(runner, "timing", contextlib.nullcontext)  # a runner's time limits, held over the flight
    with np.errstate(all="ignore"), timing():
        info = loop.start()
        try:
            runner.reset(loop.n, info)
        except ControllerError as exc:
            loop.fail(exc)
        schedule = getattr(runner, "controller", None)
        if references is None and isinstance(schedule, ScheduleController) and loop.error is None:
            loop.replay(schedule)  # an open-loop schedule with no reference source
        while (sample := loop.sample()) is not None:
            try:
                increments = runner.step(*sample)
            except ControllerError as exc:
                loop.fail(exc)
                break
            loop.hold(sample[0], increments)
    runner_elapsed = getattr(runner, "elapsed", None)
    if controller is not runner:
        runner.close()
    return loop.record(runner_elapsed)


def simulate(state, controls, aircraft, t_final, dt=PLANT_DT, increments=None, wind=None,
             engine_failure_time=None, record_every=1, backend: str | None = None) -> FlightRecord:
    """Fly a batch open loop with given command histories.

    Parameters
    ----------
    state: initial aircraft states, shape (12, n).
    controls: trim controls, shape (5, n); the actuators start here. [rad]
    aircraft: parameters of the n aircraft.
    t_final: duration. [s]
    dt: RK4 step. [s]
    increments: None (hold trim), an array (5, n) held throughout, an array
        (steps, 5, n) with one per step, or a callable ``f(t) -> (5, n)``. [rad]
    wind: None (calm), an array (6, n) held throughout ((6,): the same for
        every aircraft), or an environment
        (:class:`rcam_bench.environment.Environment`), sampled once per step.
    engine_failure_time: None or (2, n) ((2,): the same for every
        aircraft): when engines 1 and 2 fail, inf for never. [s]
    record_every: record every this many steps.
    backend: "numba", "numpy" or None for the default.
    """
    step = real(dt)
    if step is None or not (step > 0 and np.isfinite(step)):  # a text dt had ended in a TypeError
        raise StateError(f"dt must be a positive step in seconds, received {dt!r}")
    if not isinstance(aircraft, P.Aircraft):  # None had ended in "'NoneType' object has no attribute 'n'"
        raise StateError(f"aircraft: expected an rcam_bench Aircraft (a trim point's .aircraft, or "
                         f"Aircraft.from_chord(...)), received {type(aircraft).__name__}")
    seconds = real(t_final)
    if seconds is None or not (seconds > 0 and np.isfinite(seconds)):  # nan had ended in round()'s ValueError
        raise StateError(f"t_final must be a positive, finite time in seconds, received {t_final!r}")
    X = initial_plant_state(state, controls)
    n = X.shape[1]
    if aircraft.n not in (1, n):
        raise StateError(f"aircraft: expected parameters for {n} aircraft, received {aircraft.n}")
    if t_final / dt >= 2.0**53:
        raise StateError(f"t_final {t_final:g} s is {t_final / dt:.3g} steps of dt = {dt:g} s, more than a flight "
                         "counts; give a longer dt or a shorter t_final")
    steps = round(t_final / dt)
    if steps < 1:  # had been "t_final must be positive, received 0.0"
        raise StateError(f"t_final {t_final:g} s is shorter than half a plant step (dt = {dt:g} s): nothing to fly")
    point = _bare_trim(np.asarray(state, float), np.asarray(controls, float), aircraft)
    schedule = ScheduleController(increments, dt, steps, n)
    return fly(point, schedule, steps * dt, dt=dt, wind=wind, engine_failure_time=engine_failure_time,
               record_every=record_every, backend=backend)


def _bare_trim(state, controls, aircraft) -> TrimResult:
    """A TrimResult holding only a start state and controls (for open-loop flights)."""
    n = state.shape[1]
    if aircraft.n == 1 and n > 1:
        aircraft = aircraft.take(np.zeros(n, dtype=int))
    zeros = np.zeros(n)
    return TrimResult(state=state, controls=controls, wind=np.zeros((6, n)), outputs=np.full((len(OUTPUTS), n), np.nan),
                      aircraft=aircraft, ground_speed=zeros, crab_angle=zeros, gamma_air=zeros, track_air=zeros,
                      turn_rate=zeros, failed_engine=zeros.astype(int), residual=zeros)


class _Progress:
    """A rich progress bar on a terminal for runs longer than about 2 s."""

    def __init__(self, enabled: bool, total: float, label: str):
        self.bar = None
        self.total = total
        self.enabled = enabled and sys.stderr.isatty()
        self.start = time.perf_counter()
        self.label = label
        self._next = 0.0

    def update(self, t: float):
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.bar is None:
            if now - self.start < 2.0:
                return
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(TextColumn("{task.description}"), BarColumn(),
                                TextColumn("{task.completed:.0f}/{task.total:.0f} s"), TimeRemainingColumn(),
                                transient=True)
            self.bar.start()
            self.task = self.bar.add_task(self.label, total=self.total)
        if now >= self._next:
            self.bar.update(self.task, completed=t)
            self._next = now + 0.1

    def close(self):
        if self.bar is not None:
            self.bar.stop()


__all__ = ["ClosedLoop", "Event", "FlightRecord", "ScheduleController", "fly", "simulate"]
