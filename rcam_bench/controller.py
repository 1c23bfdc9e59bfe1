"""The controller contract: what a controller sees and what it commands.

A controller is any object with two methods (subclassing
:class:`BaseController` is optional)::

    class MyController:
        name = "my-controller"      # optional
        version = "1.0"             # optional
        sample_time = 0.02          # optional, seconds (default 0.02, 50 Hz)

        def reset(self, n, info):
            ...                     # n aircraft; info: ControllerInfo

        def step(self, t, measurements, references):
            return increments       # numpy array of shape (5, n)

Contract (docs/evaluation.md, "What a controller sees and commands"):

1. ``reset(n, info)`` is called once before the flight. ``info`` is a
   :class:`ControllerInfo`: the batch size, the sample time, the trim
   controls of every aircraft, the channel names, the evaluation version
   and the flight plan of every aircraft (``info.flight_plan``, a
   :class:`rcam_bench.flightplan.BatchPlan`).
2. ``step(t, measurements, references)`` is called every ``sample_time``
   seconds from t = 0, for the whole batch at once. ``measurements`` and
   ``references`` are :class:`Channels`: ``measurements["VA"]`` is an array
   of shape (n,); ``measurements.array`` is the (channels, n) array in the
   order of :data:`MEASUREMENTS` (and :data:`REFERENCES`). Both are
   read-only and valid only during the call: copy what you keep.
3. It returns the increments of [dA, dT, dR, TH1, TH2] over each
   aircraft's trim controls, in radians, as a float array of shape (5, n).
   They are held until the next call (zero-order hold), pass any input
   delay of the scenario, and go through the actuator and engine models
   (lags, rate and position limits, :data:`ACTUATOR_LIMITS`).
4. Aircraft are independent: what the controller does for aircraft i must
   depend only on aircraft i's inputs. The batch is an implementation
   convenience, never a channel between aircraft.
5. A non-finite increment ends that aircraft's flight (a failure); any
   other malformed return value ends the run.

Frames: FE is earth-fixed, x north, y east, z down (altitude h = -z); FB
is the body frame, x nose, y right wing, z down; FV is FE's orientation
carried with the aircraft (north, east, down velocities). Angles in rad,
SI units; sensors are perfect (no noise, no lag).

The path ahead: ``info.flight_plan.at(r["s"] + d)`` is every aircraft's
path ``d`` metres ahead (its course, flight-path angle, altitude, position
and curvatures; ``info.flight_plan.curvature(s)`` gives the curvatures
alone, in less than half the time); a controller may anticipate the turn
and the pitch-over with it. Nothing else of the scenario (winds, failure
time, mass, cg, delay) is told.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Protocol, runtime_checkable

import numpy as np

from rcam_bench.errors import real
from rcam_bench.model.signals import CONTROLS, MEASURED_OUTPUTS, index

EVALUATION_VERSION = "rcam-bench-v2"
"""Version of the evaluation definition that every result records."""

MEASUREMENTS = MEASURED_OUTPUTS
"""Measured outputs a controller sees, in order (table 2.6); see
:data:`MEASUREMENT_DOCS` for each one's meaning, unit, frame and sign."""

MEASUREMENT_DOCS = {
    "q": "pitch rate about the body y axis, positive nose up [rad/s] (FB)",
    "nx": "specific force along body x over g, (FxA + FxT)/(m g): positive when thrust exceeds drag [-] (FB)",
    "nz": "specific force along body -z over g, -FzA/(m g): about +1 in level flight [-] (FB)",
    "wV": "inertial velocity down, positive descending [m/s] (FV)",
    "z": "position down: z = -h, so -1000 at 1000 m altitude [m] (FE)",
    "VA": "airspeed, the magnitude of the velocity relative to the air [m/s]",
    "V": "inertial (ground-referenced) speed, |[uV, vV, wV]| [m/s]",
    "beta": "sideslip, positive with the air coming from the right, asin(v_a / VA) [rad]",
    "p": "roll rate about the body x axis, positive right wing down [rad/s] (FB)",
    "r": "yaw rate about the body z axis, positive nose right [rad/s] (FB)",
    "phi": "bank angle, positive right wing down [rad]",
    "uV": "inertial velocity north [m/s] (FV)",
    "vV": "inertial velocity east [m/s] (FV)",
    "y": "position east [m] (FE)",
    "chi": "ground track (course over the ground), atan2(vV, uV), from north, positive clockwise [rad]",
}

REFERENCES = ("VA_ref", "h_ref", "e_lat", "e_vert", "chi_ref", "gamma_ref", "chi_dot_ref", "gamma_dot_ref", "segment",
              "s")
"""References from the path point nearest each aircraft, in order; see
:data:`REFERENCE_DOCS`."""
REF = index(REFERENCES)
"""Row of each reference in a (10, n) reference array."""

REFERENCE_DOCS = {
    "VA_ref": "airspeed to hold [m/s]",
    "h_ref": "altitude of the path at the nearest point, positive up [m]",
    "e_lat": "lateral error, positive when the aircraft is right of the path [m]",
    "e_vert": "vertical error h - h_ref, positive when the aircraft is above the path [m]",
    "chi_ref": "the path's ground course there, from north, positive clockwise [rad]",
    "gamma_ref": "the path's flight-path angle there, positive up (-6 deg on the glide path) [rad]",
    "chi_dot_ref": "the path's course rate at the current ground speed: curvature_h x ground speed, negative in "
                   "a left turn [rad/s]",
    "gamma_dot_ref": "the path's flight-path-angle rate at the current ground speed (pitch-over), negative "
                     "pitching down [rad/s]",
    "segment": "index of the path's segment in the flight plan (0 = L1, 1 = T1, ...), as a float [-]",
    "s": "distance of the nearest point along the flight plan's ground track, from its start [m]",
}

INCREMENTS = CONTROLS
"""Rows of the returned increments: dA, dT, dR, TH1, TH2. [rad]"""

ACTUATOR_LIMITS = {
    "dA": "aileron: lag 0.15 s, -25 to +25 deg, 25 deg/s; positive rolls left (right wing up)",
    "dT": "tailplane: lag 0.15 s, -25 to +10 deg, 15 deg/s; positive pitches nose down",
    "dR": "rudder: lag 0.30 s, -30 to +30 deg, 25 deg/s; positive yaws nose left",
    "TH1": "throttle of engine 1 (left): lag 1.5 s, 0.5 to 10 deg, 1.6 deg/s; thrust TH1 x 120000 kg x g",
    "TH2": "throttle of engine 2 (right): as TH1",
}
"""Table 2.3 of the RCAM report, as the actuator and engine models apply
them to trim + increment (rcam_bench.model.parameters.ACTUATORS holds the
numbers)."""

TRIM_INPUTS = tuple(f"{k}_trim" for k in INCREMENTS)
"""Names under which a controller from another toolchain (an FMU, an ONNX
policy) may be told each aircraft's trim controls [rad]: dA_trim, ...,
TH2_trim (``ControllerInfo.trim_controls``, row by row)."""


def contract_unit(name: str) -> str:
    """The unit the contract gives a measurement, reference, increment or
    trim input, as written in its docs ("rad/s", "m", "-" for none).

    Raises KeyError for a name the contract does not know.
    """
    if name in INCREMENTS or name in TRIM_INPUTS:
        return "rad"
    doc = MEASUREMENT_DOCS.get(name) or REFERENCE_DOCS[name]
    return re.findall(r"\[([^\]]+)\]", doc)[-1]


DEFAULT_SAMPLE_TIME = 0.02


@dataclass(frozen=True)
class Unnumbered:
    """A sample time claimed by an isolated plugin that is no number, as its
    ``repr`` there (``text``): its messages show it as the in-process ones do."""

    text: str

    def __repr__(self) -> str:
        return self.text


def claimed_sample_time(value):
    """A controller's ``sample_time`` as the number it claims (:func:`rcam_bench.errors.real`),
    anything else as it is, for the message that refuses it."""
    number = real(value)
    return value if number is None else number


@dataclass(frozen=True)
class ControllerInfo:
    """What a controller is told at reset.

    Attributes
    ----------
    n: number of aircraft in the batch.
    sample_time: the controller's sample time. [s]
    trim_controls: trim [dA, dT, dR, TH1, TH2] per aircraft, shape (5, n). [rad]
    measurements: measurement channel names, in order.
    references: reference channel names, in order.
    increments: the rows of the increments to return.
    evaluation_version: e.g. "rcam-bench-v2".
    flight_plan: every aircraft's flight plan
        (:class:`rcam_bench.flightplan.BatchPlan`; ``flight_plan[i]`` is
        aircraft i's :class:`~rcam_bench.flightplan.FlightPlan`), or None
        for a flight without a path.

    ``trim_controls`` and ``flight_plan`` are the controller's own copies, in
    process as under ``--isolate``: what it writes into them changes neither
    the flight nor the references it is scored against.
    """

    n: int
    sample_time: float
    trim_controls: np.ndarray
    measurements: tuple[str, ...] = MEASUREMENTS
    references: tuple[str, ...] = REFERENCES
    increments: tuple[str, ...] = INCREMENTS
    evaluation_version: str = EVALUATION_VERSION
    flight_plan: Any = None


_INDEXES: dict[tuple[str, ...], MappingProxyType] = {}
"""Row index of each channel, per tuple of names (built once: a controller's
measurements and references are wrapped at every sample; read-only, so a
wrapper cannot change another's)."""


class Channels(Mapping):
    """Named rows of a (channels, n) array; ``c["VA"]`` is a row of shape (n,).

    ``c.array`` is the whole array, ``c.names`` its row names. Read-only.
    """

    __slots__ = ("_array", "_index", "names")

    def __init__(self, names: tuple[str, ...], array: np.ndarray):
        if array.shape[0] != len(names):
            raise ValueError(f"expected {len(names)} rows, received {array.shape[0]}")
        view = array.view()
        view.setflags(write=False)
        self._array = view
        self.names = tuple(names)
        self._index = _INDEXES.get(self.names) or _INDEXES.setdefault(self.names, MappingProxyType(index(self.names)))

    def __reduce__(self):  # pickled and copied by its names and rows (the index is shared and read-only)
        return Channels, (self.names, self._array)

    @property
    def array(self) -> np.ndarray:
        return self._array

    @property
    def n(self) -> int:
        return self._array.shape[1]

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self._array[self._index[name]]
        except KeyError:
            import difflib

            close = difflib.get_close_matches(name, self.names, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise KeyError(f"no channel {name!r}{hint} Channels are {list(self.names)}") from None

    def __iter__(self):
        return iter(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def __repr__(self) -> str:
        return f"Channels({list(self.names)}, n={self.n})"

    def take(self, i: int) -> dict[str, float]:
        """Aircraft i's values as a plain dict of floats."""
        return {k: float(self._array[j, i]) for j, k in enumerate(self.names)}


@runtime_checkable
class Controller(Protocol):
    """The protocol every controller satisfies (see the module docstring)."""

    def reset(self, n: int, info: ControllerInfo) -> None: ...

    def step(self, t: float, measurements: Channels, references: Channels) -> np.ndarray: ...


class BaseController:
    """A documented starting point; subclassing it is optional.

    Subclasses override :meth:`step` and usually :meth:`reset` (call
    ``super().reset(n, info)`` to keep ``self.n`` and ``self.info``).
    """

    name: str = "unnamed"
    version: str = "0"
    sample_time: float = DEFAULT_SAMPLE_TIME

    def reset(self, n: int, info: ControllerInfo) -> None:
        """Start a flight of n aircraft."""
        self.n = n
        self.info = info

    def step(self, t: float, measurements: Channels, references: Channels) -> np.ndarray:
        """Increments over trim, shape (5, n). The base class holds trim."""
        return np.zeros((len(INCREMENTS), measurements.n))


class PerAircraft(BaseController):
    """Adapter: a batch controller made of one scalar controller per aircraft.

    ``factory()`` builds a controller for one aircraft with
    ``reset(info)`` (info as for the batch, with n = 1 and trim_controls of
    shape (5,)) and ``step(t, measurements, references) -> 5 increments``,
    where measurements and references are plain dicts of floats. ::

        class OneAircraft:
            def reset(self, info): self.integral = 0.0
            def step(self, t, m, r): return [-0.5 * m["phi"], 0, 0, 0, 0]

        controller = PerAircraft(OneAircraft, name="wings-level")
    """

    def __init__(self, factory: Callable[[], Any], name: str | None = None, version: str | None = None,
                 sample_time: float = DEFAULT_SAMPLE_TIME):
        self._factory = factory
        self.name = name or getattr(factory, "name", getattr(factory, "__name__", "per-aircraft"))
        self.version = version or str(getattr(factory, "version", "0"))
        self.sample_time = sample_time
        self._units: list = []

    def reset(self, n: int, info: ControllerInfo) -> None:
        super().reset(n, info)
        self._units = []
        for i in range(n):
            unit = self._factory()
            unit.reset(ControllerInfo(
                n=1, sample_time=info.sample_time, trim_controls=np.array(info.trim_controls[:, i]),
                measurements=info.measurements, references=info.references, increments=info.increments,
                evaluation_version=info.evaluation_version,
                flight_plan=None if info.flight_plan is None else info.flight_plan[i],
            ))
            self._units.append(unit)

    def step(self, t: float, measurements: Channels, references: Channels) -> np.ndarray:
        out = np.empty((len(INCREMENTS), measurements.n))
        for i, unit in enumerate(self._units):
            out[:, i] = np.asarray(unit.step(t, measurements.take(i), references.take(i)), dtype=float)
        return out
