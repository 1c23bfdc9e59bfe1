"""The flight plan: the path a controller is asked to fly, as data (evaluation.md section 4).

A flight-management system knows its flight plan; so does a controller
here. At reset it is given one :class:`FlightPlan` per aircraft (the path
scenarios share the approach's; each manoeuvre and margin aircraft has its
straight line, and a manoeuvre its step) in ``info.flight_plan``, a
:class:`BatchPlan`. Among its references it gets ``s``: the distance along
the plan's ground track of the path point nearest it. The plan gives the
path's references at any distance, so the path ahead is
``info.flight_plan.at(r["s"] + distance)``.

Geometry: positions in FE (x north, y east) and altitude h up, in m;
courses from north, positive clockwise (090 = east); flight-path angles
positive up; all angles in rad. ``s`` is measured along the ground track
(the horizontal distance flown), from the plan's start.

Segment kinds:

- ``straight``: a straight ground track at constant flight-path angle
  ``gamma_start`` (0: level; negative: a descent such as the glide path);
- ``turn``: a circular arc of ``radius``, to the left (``turn = -1``,
  course decreasing) or right (+1), level;
- ``pitch-over``: a straight ground track along which the flight-path
  angle changes from ``gamma_start`` to ``gamma_end`` on a vertical circle
  of ``radius`` (arc length per radian of gamma).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from rcam_bench.errors import ParameterError
from rcam_bench.model.backend import after, clamp, compiled, kernel, kernel_input, select

KINDS = ("straight", "turn", "pitch-over")


@dataclass(frozen=True)
class Segment:
    """One segment of a flight plan.

    Attributes
    ----------
    id: its name ("L1", "T1", ...).
    kind: "straight", "turn" or "pitch-over".
    start: (x, y, h) where it starts. [m]
    course: ground course at its start. [rad]
    length: ground distance along it. [m]
    radius: turn radius (turn) or vertical radius (pitch-over); 0 otherwise. [m]
    turn: -1 left, +1 right (turn only), else 0.
    gamma_start, gamma_end: flight-path angle at its start and end. [rad]
    s_start, s_end: its start and end along the plan's ground track. [m]
    """

    id: str
    kind: str
    start: tuple[float, float, float]
    course: float
    length: float
    radius: float = 0.0
    turn: int = 0
    gamma_start: float = 0.0
    gamma_end: float = 0.0
    s_start: float = 0.0
    s_end: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self) | {"start": list(self.start)}


@dataclass(frozen=True)
class Step:
    """A manoeuvre's reference step (evaluation.md section 3): at ``time``,
    the airspeed reference moves by ``dVA`` [m/s], the altitude reference by
    ``dh`` [m], the path by ``dlateral`` to the right [m]."""

    time: float
    dVA: float = 0.0
    dh: float = 0.0
    dlateral: float = 0.0


@dataclass(frozen=True)
class FlightPlan:
    """A path as segments, end to end, and optionally a manoeuvre's step.

    ``at(s)`` evaluates it at distances ``s`` (any shape), extending the
    first segment backward and the last one forward.
    """

    segments: tuple[Segment, ...]
    VA_ref: float = 80.0
    step: Step | None = None

    @property
    def length(self) -> float:
        """Ground length of the whole plan. [m]"""
        return self.segments[-1].s_end

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(seg.id for seg in self.segments)

    def segment_index(self, s) -> np.ndarray:
        """Index of the segment holding each s (clipped to the first and last)."""
        return after(self._table.s_start[1:], np.asarray(s, float))

    @cached_property
    def _table(self) -> _Table:
        return _Table(self.segments)

    def at(self, s) -> dict[str, np.ndarray]:
        """The plan at distances ``s`` along its ground track.

        Returns
        -------
        dict of arrays shaped like ``s``: ``x``, ``y``, ``h`` [m], ``course``,
        ``gamma`` [rad], ``curvature_h`` (d course / d s, negative in a left
        turn) and ``curvature_v`` (d gamma / d arc length, negative pitching
        down) [1/m], ``segment`` (index). The references of the path there at
        ground speed V: chi_dot_ref = curvature_h V, gamma_dot_ref =
        curvature_v V / cos(gamma).
        """
        k, point = plan_point(self._table.columns, np.asarray(s, dtype=float))
        out = dict(zip(POINT, point))
        out["segment"] = k
        return out

    def curvature(self, s) -> tuple[np.ndarray, np.ndarray]:
        """``(at(s)["curvature_h"], at(s)["curvature_v"])``, the same numbers
        without the rest of the point, in less than half the time. [1/m]"""
        return plan_curvature(self._table.columns, np.asarray(s, dtype=float))

    def to_dict(self) -> dict:
        return {"segments": [seg.to_dict() for seg in self.segments], "VA_ref": self.VA_ref,
                "step": None if self.step is None else asdict(self.step)}

    @classmethod
    def from_dict(cls, d: dict) -> FlightPlan:
        segs = tuple(Segment(**{**seg, "start": tuple(float(v) for v in seg["start"])}) for seg in d["segments"])
        step = None if d.get("step") is None else Step(**d["step"])
        return cls(segs, float(d.get("VA_ref", 80.0)), step)


_STRAIGHT, _TURN, _PITCH = (KINDS.index(k) for k in KINDS)


@kernel
def segment_point(c, u):
    """A segment at distance ``u`` from its start: (x, y, h, course, gamma,
    curvature_h, curvature_v). ``c`` is its row of :class:`_Table`'s
    columns: 25 numbers per aircraft compiled, (25, n) over a batch. Every
    kind's formula runs and each point keeps its own kind's (the geometry
    of every segment kind is written here once)."""
    turn = c[0] == _TURN
    pitch = c[0] == _PITCH
    # straight and pitch-over: a straight ground track; a turn: a circle of radius R
    chi = c[5] + c[10] * u / c[11]
    x = select(turn, c[13] + c[12] * np.sin(chi), c[2] + u * c[6])
    y = select(turn, c[14] - c[12] * np.cos(chi), c[3] + u * c[7])
    # pitch-over: gamma on a vertical circle of radius Rp
    gp = clamp(np.arcsin(clamp(c[19] + c[16] * u / c[17], -1.0, 1.0)), c[21], c[22])
    h = select(pitch, c[4] + c[18] * (c[20] - np.cos(gp)), c[4] + u * c[8])
    curvature_h, curvature_v = segment_curvature(c, u)
    return x, y, h, select(turn, chi, c[5]), select(pitch, gp, c[9]), curvature_h, curvature_v


@kernel
def segment_curvature(c, u):
    """The last two of :func:`segment_point`, (curvature_h, curvature_v),
    alone: what a look-ahead on the plan reads, without the rest of the point.
    A turn's curvature (column 15, d / R) and a pitch-over's (column 24,
    dp / Rp) are 0 on every segment of another kind (:class:`_Table`), so
    neither asks the kind: a controller asks at every sample, and a call on
    a few aircraft is numpy's fixed cost per operation."""
    return c[15], select(np.logical_and(u >= 0.0, u <= c[23]), c[24], 0.0)


POINT = ("x", "y", "h", "course", "gamma", "curvature_h", "curvature_v")
"""What :func:`segment_point` returns, in order."""


@kernel
def plan_point(table, s):
    """A plan at distance ``s``: the index of its segment there and
    :func:`segment_point`. ``table`` is the plan's :class:`_Table` columns
    (25, segments); ``s`` a float compiled, any shape over a batch."""
    k = after(table[1, 1:], s)
    return k, segment_point(table[:, k], s - table[1, k])


@kernel
def plan_curvature(table, s):
    """A plan's (curvature_h, curvature_v) at distances ``s`` (see :func:`plan_point`)."""
    k = after(table[1, 1:], s)
    return segment_curvature(table[:, k], s - table[1, k])


@kernel
def batch_curvature(table, first, bounds, own, s, out):
    """:meth:`BatchPlan.curvature` aircraft by aircraft (what numba compiles)
    into ``out`` (2, n): each aircraft's segment counted as
    :meth:`BatchPlan._segments` counts it, then :func:`segment_curvature`.
    The same numbers as numpy's, bit for bit, on every input: a lookup, one
    subtraction and two comparisons, no function of the libraries' own."""
    for a in range(s.shape[0]):
        k = 0
        for j in range(bounds.shape[1]):
            if own[a, j] and not s[a] < bounds[a, j]:
                k += 1
        row = first[a] + k
        h, v = segment_curvature(table[:, row], s[a] - table[1, row])
        out[0, a] = h
        out[1, a] = v


class _Table:
    """Segments as columns of numbers, so that a batch at distances s along
    plans of several segments is evaluated in one pass: each distance takes
    its segment's row and :func:`segment_point` runs over the batch."""

    def __init__(self, segments):
        rows = []
        for seg in segments:
            x0, y0, h0 = seg.start
            chi0 = seg.course
            kind = KINDS.index(seg.kind)
            # d and dp are 0 on the other kinds: their curvatures d / R and dp / Rp are 0 there (segment_curvature)
            d = seg.turn if kind == _TURN else 0
            R = seg.radius if kind == _TURN else 1.0
            dp = (1.0 if seg.gamma_end > seg.gamma_start else -1.0) if kind == _PITCH else 0.0
            Rp = seg.radius if kind == _PITCH else 1.0
            lo, hi = sorted((seg.gamma_start, seg.gamma_end))
            rows.append((kind, seg.s_start, x0, y0, h0, chi0, math.cos(chi0), math.sin(chi0), math.tan(seg.gamma_start),
                         seg.gamma_start, d, R, d * R, x0 - d * R * math.sin(chi0), y0 + d * R * math.cos(chi0),
                         d / R, dp, Rp, dp * Rp, math.sin(seg.gamma_start), math.cos(seg.gamma_start), lo, hi,
                         seg.length, dp / Rp))
        self.columns = np.array(rows, dtype=float).T  # (25, segments)
        self.s_start = self.columns[1]

    def evaluate(self, rows, s) -> dict[str, np.ndarray]:
        """The segments ``rows`` (n,) at distances ``s`` (n,) along their plans."""
        return self.along(rows, s - self.s_start[rows])

    def along(self, rows, u) -> dict[str, np.ndarray]:
        """The segments ``rows`` (n,) at distances ``u`` (n,) from their starts."""
        return dict(zip(POINT, segment_point(self.columns[:, rows], u)))  # one gather for every column

    def curvature(self, rows, s) -> tuple[np.ndarray, np.ndarray]:
        """(curvature_h, curvature_v) of the segments ``rows`` (n,) at distances ``s`` (n,) along their plans."""
        return segment_curvature(self.columns[:, rows], s - self.s_start[rows])


def chain(specs, start=(0.0, 0.0, 0.0), course: float = 0.0, VA_ref: float = 80.0, step: Step | None = None
          ) -> FlightPlan:
    """Segments laid end to end: ``specs`` are dicts of id, kind, length (or,
    for a pitch-over, gamma_end and radius) and radius/turn/gamma; each one
    starts where the previous one ends."""
    segs, s, pos, chi, gamma = [], 0.0, tuple(float(v) for v in start), float(course), 0.0
    for spec in specs:
        kind = spec["kind"]
        if kind not in KINDS:
            raise ValueError(f"segment kind {kind!r}: expected one of {KINDS}")
        radius, turn = float(spec.get("radius", 0.0)), int(spec.get("turn", 0))
        g0 = float(spec.get("gamma", gamma))
        g1 = float(spec.get("gamma_end", g0))
        if kind == "pitch-over":
            length = radius * abs(math.sin(g1) - math.sin(g0))
        else:
            length = float(spec["length"]) if "length" in spec else radius * float(spec["angle"])
        seg = Segment(spec["id"], kind, pos, chi, length, radius, turn, g0, g1, s, s + length)
        end = _Table([seg]).along(np.zeros(1, dtype=int), np.array([length]))
        segs.append(seg)
        pos = (float(end["x"][0]), float(end["y"][0]), float(end["h"][0]))
        chi, gamma, s = float(end["course"][0]), g1, s + length
    return FlightPlan(tuple(segs), VA_ref, step)


class _Lookup(NamedTuple):
    """A batch's distinct plans in one table: ``groups`` is (plan, its
    aircraft, its first row) per plan; per aircraft, ``first`` is its plan's
    first row, ``bounds`` the starts of its segments after the first
    (n, longest - 1; +inf beyond its own) and ``own`` which of those are its own."""

    table: _Table
    groups: list
    first: np.ndarray
    bounds: np.ndarray
    own: np.ndarray


class BatchPlan:
    """The flight plans of a batch: ``plans[i]`` is aircraft i's.

    ``at(s)`` with ``s`` of shape (n,) evaluates each aircraft's plan at its
    own distance, e.g. ``info.flight_plan.at(r["s"] + 400.0)`` is the path
    400 m ahead of every aircraft.
    """

    def __init__(self, plans):
        self.plans = tuple(plans)
        self.backend = "numpy"
        self._groups: dict[int, tuple[FlightPlan, np.ndarray]] = {}
        for i, p in enumerate(self.plans):
            key = id(p)
            plan, idx = self._groups.get(key, (p, []))
            idx.append(i)
            self._groups[key] = (plan, idx)
        self._groups = {k: (p, np.array(idx)) for k, (p, idx) in self._groups.items()}

    def __len__(self) -> int:
        return len(self.plans)

    def __getitem__(self, i: int) -> FlightPlan:
        return self.plans[i]

    def distinct(self) -> list[tuple[FlightPlan, np.ndarray]]:
        """(plan, aircraft indices) for each distinct plan."""
        return list(self._groups.values())

    @cached_property
    def _lookup(self) -> _Lookup:
        """Every distinct plan's segments in one table, and where each aircraft's are (see :class:`_Lookup`)."""
        groups, segments = [], []
        for plan, idx in self._groups.values():
            groups.append((plan, idx, len(segments)))
            segments += plan.segments
        n, longest = len(self.plans), max(len(p.segments) for p in self.plans)
        first = np.empty(n, dtype=np.int64)
        bounds = np.full((n, longest - 1), np.inf)
        own = np.zeros((n, longest - 1), dtype=bool)
        for plan, idx, row in groups:
            first[idx] = row
            bounds[idx, :len(plan.segments) - 1] = plan._table.s_start[1:]
            own[idx, :len(plan.segments) - 1] = True
        return _Lookup(_Table(segments), groups, first, bounds, own)

    def at(self, s) -> dict[str, np.ndarray]:
        """Each aircraft's plan at its own distance, shape (n,) (see :meth:`FlightPlan.at`)."""
        s = self._per_aircraft(s)
        look = self._lookup
        if len(look.groups) == 1:
            return look.groups[0][0].at(s)
        k = self._segments(s)
        out = look.table.evaluate(look.first + k, s)
        out["segment"] = k
        return out

    def use_backend(self, name: str) -> None:
        """Look up :meth:`curvature` on backend ``name``: the flight gives a
        controller in process its plan on the flight's backend. Both give
        the same numbers, bit for bit (:func:`batch_curvature`); an isolated
        controller's plan stays on numpy, whose process then loads no numba.

        The compiled lookup is compiled (or read from the cache) here, before
        the controller's reset: in its first step, a compilation on an empty
        cache (a second or more) counted against the step's time limit. Where
        numba cannot compile it, the plan stays on numpy, the same numbers."""
        self.backend = name
        if name == "numba":
            try:
                self.curvature(np.zeros(len(self.plans)))
            except ParameterError:
                self.backend = "numpy"

    def curvature(self, s) -> tuple[np.ndarray, np.ndarray]:
        """Each aircraft's ``(curvature_h, curvature_v)`` at its own distance
        (see :meth:`FlightPlan.curvature`), shape (n,) each. [1/m]"""
        s = self._per_aircraft(s)
        look = self._lookup
        if self.backend == "numba":  # a controller asks at every sample: one call, not numpy's dozen
            out = np.empty((2, len(self.plans)))
            compiled("batch_curvature")(look.table.columns, look.first, look.bounds, look.own, kernel_input(s), out)
            return out[0], out[1]
        if len(look.groups) == 1:
            return look.groups[0][0].curvature(s)
        return look.table.curvature(look.first + self._segments(s), s)

    def _per_aircraft(self, s) -> np.ndarray:
        """``s`` as floats, one per aircraft (a controller's look-ahead asks at
        every sample: an array that already is one is not broadcast)."""
        s = np.asarray(s, float)
        return s if s.shape == (len(self.plans),) else np.broadcast_to(s, (len(self.plans),))

    def _segments(self, s) -> np.ndarray:
        """Each aircraft's segment at s: how many of its own later starts lie
        at or below s (FlightPlan.segment_index for every plan at once; a NaN
        counts them all)."""
        look = self._lookup
        return np.count_nonzero(~(s[:, None] < look.bounds) & look.own, axis=1)

    def to_dict(self) -> dict:
        """Distinct plans and each aircraft's index into them (JSON)."""
        plans, index, seen = [], [], {}
        for p in self.plans:
            if id(p) not in seen:
                seen[id(p)] = len(plans)
                plans.append(p.to_dict())
            index.append(seen[id(p)])
        return {"plans": plans, "index": index}

    @classmethod
    def from_dict(cls, d: dict) -> BatchPlan:
        plans = [FlightPlan.from_dict(p) for p in d["plans"]]
        return cls([plans[int(i)] for i in d["index"]])

    def to_json(self) -> bytes:
        """The plans as JSON, as they travel to an isolated controller (its :meth:`from_json`)."""
        return json.dumps(self.to_dict()).encode()

    @classmethod
    def from_json(cls, data: bytes) -> BatchPlan:
        return cls.from_dict(json.loads(data))

    def replica(self) -> BatchPlan:
        """A copy that shares nothing with this one, made as an isolated
        controller's is (through JSON): what a controller in process does to
        its ``info.flight_plan`` cannot reach the references it is scored on."""
        return BatchPlan.from_json(self.to_json())
