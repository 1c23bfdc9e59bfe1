"""The standard approach path of evaluation.md section 1, and its references.

The path is a ground track (L1 east, a rate-one left turn T1, then north
through L2, D1 and G1) with an altitude profile over the distance flown
along that track (level, a circular pitch-over D1 of radius 13 000 m from
0 to -6 deg, the -6 deg glide path G1 down to the gate at 50 m).
Positions are FE (x north, y east) and altitude h up; "progress" is the
distance along the ground track from the start of L1. [m]

The reference source projects each aircraft horizontally onto the track,
starting from its previous projection and never jumping back along the
path (robust where the turn and the long final lie close), and reports the
references of evaluation.md section 4.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from rcam_bench.controller import REF, REFERENCES
from rcam_bench.flightplan import BatchPlan, FlightPlan, chain, plan_point
from rcam_bench.model import backend
from rcam_bench.model.backend import clamp, kernel, select
from rcam_bench.model.parameters import DEG, G
from rcam_bench.model.signals import Y

SEGMENTS = ("L1", "T1", "L2", "D1", "G1")
_X, _Y, _Z, _UV, _VV = Y["x"], Y["y"], Y["z"], Y["uV"], Y["vV"]
(_VA_REF, _H_REF, _E_LAT, _E_VERT, _CHI_REF, _GAMMA_REF, _CHI_DOT_REF, _GAMMA_DOT_REF, _SEGMENT,
 _S) = (REF[k] for k in REFERENCES)


@kernel
def project_point(table, geometry, x, y, previous):
    """Progress of the horizontal projection of (x, y), continuing from
    ``previous``: the nearest of the projections on L1, T1 and the northbound
    line that is not more than 100 m behind the previous one nor more than
    1000 m ahead of it; ``previous`` where none is. ``geometry`` is
    :attr:`ApproachPath.geometry`."""
    s1, s2, s5, cx, cy, radius, fx = (geometry[0], geometry[1], geometry[2], geometry[3], geometry[4], geometry[5],
                                      geometry[6])
    best = previous
    nearest = np.inf + 0.0 * x
    for kind in range(3):
        if kind == 0:    # L1 (extends back)
            c = clamp(y, -1e4, s1)
        elif kind == 1:  # T1: the angle turned from the arc's start (radial pointing south of the centre)
            c = s1 + radius * clamp(np.arctan2(y - cy, -(x - cx)), 0.0, np.pi / 2)
        else:            # L2 + D1 + G1 (extends on)
            c = clamp(s2 + (x - fx), s2, s5 + 1e4)
        point = plan_point(table, c)[1]
        dist = np.hypot(point[0] - x, point[1] - y)
        dist = select(np.logical_and(c >= previous - 100.0, c <= previous + 1000.0), dist, np.inf)
        closer = dist < nearest
        best = select(closer, c, best)
        nearest = select(closer, dist, nearest)
    return best


@kernel
def path_references(table, geometry, VA_ref, y, progress, refs):
    """The references of evaluation.md section 4 into ``refs`` (10) from the
    outputs ``y`` (21) of table 2.6, moving ``progress`` on (an aircraft's
    non-finite position keeps it)."""
    x, yy, h = y[_X], y[_Y], -y[_Z]
    finite = np.logical_and(np.isfinite(x), np.isfinite(yy))
    s = select(finite, project_point(table, geometry, select(finite, x, 0.0), select(finite, yy, 0.0), progress),
               progress)
    k, point = plan_point(table, s)
    px, py, h_ref, chi, gamma, kh, kv = point
    v_ground = np.hypot(y[_UV], y[_VV])
    refs[_VA_REF] = VA_ref
    refs[_H_REF] = h_ref
    refs[_E_LAT] = -(x - px) * np.sin(chi) + (yy - py) * np.cos(chi)
    refs[_E_VERT] = h - h_ref
    refs[_CHI_REF] = chi
    refs[_GAMMA_REF] = gamma
    refs[_CHI_DOT_REF] = kh * v_ground
    refs[_GAMMA_DOT_REF] = kv * v_ground / np.cos(gamma)
    refs[_SEGMENT] = k
    refs[_S] = s
    return s


@kernel
def path_references_columns(table, geometry, VA_ref, y, progress, refs):
    """:func:`path_references` aircraft by aircraft (what numba compiles)."""
    for a in range(y.shape[1]):
        progress[a] = path_references(table, geometry, VA_ref, y[:, a], progress[a], refs[:, a])


@dataclass(frozen=True)
class ApproachPath:
    """Geometry of the approach. All lengths in m, angles in rad.

    Attributes
    ----------
    h0: altitude of L1, T1 and L2.
    l1: length of L1 (course 090).
    turn_radius: radius of T1 (left, 090 to 000).
    l2: length of L2 (course 000).
    pitch_radius: vertical radius of D1.
    glide: flight-path angle of G1 (negative).
    gate_h: altitude of the gate at the end of G1.
    """

    h0: float = 1000.0
    l1: float = 2000.0
    turn_radius: float = 1528.0
    l2: float = 4000.0
    pitch_radius: float = 13000.0
    glide: float = -6.0 * DEG
    gate_h: float = 50.0

    # --- segment boundaries in progress (ground distance) ----------------
    @property
    def starts(self) -> np.ndarray:
        """Progress at the start of L1, T1, L2, D1, G1 and at the gate."""
        t1 = self.l1
        l2 = t1 + self.turn_radius * np.pi / 2
        d1 = l2 + self.l2
        g1 = d1 + self.pitch_radius * np.sin(-self.glide)
        h_g1 = self.h0 - self.pitch_radius * (1 - np.cos(self.glide))
        gate = g1 + (h_g1 - self.gate_h) / np.tan(-self.glide)
        return np.array([0.0, t1, l2, d1, g1, gate])

    @property
    def gate(self) -> float:
        """Progress of the gate. [m]"""
        return float(self.starts[-1])

    @property
    def turn_centre(self) -> np.ndarray:
        """Centre of T1 in FE (x north, y east)."""
        return np.array([self.turn_radius, self.l1])

    @property
    def final_start(self) -> np.ndarray:
        """Ground position where T1 ends and the northbound track begins."""
        return np.array([self.turn_radius, self.l1 + self.turn_radius])

    def length_3d(self) -> float:
        """Flown length of the whole path (with the descent's slope). [m]"""
        s = self.starts
        d1 = self.pitch_radius * (-self.glide)
        g1 = (s[5] - s[4]) / np.cos(self.glide)
        return float(s[2] + self.l2 + d1 + g1)

    # --- the path as functions of progress --------------------------------
    @cached_property
    def plan(self) -> FlightPlan:
        """The path as a flight plan (what a controller is given at reset); its
        ``s`` is this path's progress, and it is the one source of the path's
        geometry."""
        return chain([
            {"id": "L1", "kind": "straight", "length": self.l1},
            {"id": "T1", "kind": "turn", "radius": self.turn_radius, "turn": -1, "angle": np.pi / 2},
            {"id": "L2", "kind": "straight", "length": self.l2},
            {"id": "D1", "kind": "pitch-over", "radius": self.pitch_radius, "gamma": 0.0, "gamma_end": self.glide},
            {"id": "G1", "kind": "straight", "gamma": self.glide,
             "length": (self.h0 - self.pitch_radius * (1 - np.cos(self.glide)) - self.gate_h) / np.tan(-self.glide)},
        ], start=(0.0, 0.0, self.h0), course=np.pi / 2, VA_ref=80.0)

    def segment(self, progress) -> np.ndarray:
        """Segment index (0 = L1 ... 4 = G1) at each progress."""
        return self.plan.segment_index(progress)

    def ground(self, progress):
        """(x, y, course) of the ground track at each progress."""
        at = self.plan.at(progress)
        return at["x"], at["y"], at["course"]

    def altitude(self, progress):
        """(h, gamma) of the path at each progress."""
        at = self.plan.at(progress)
        return at["h"], at["gamma"]

    def curvature(self, progress):
        """(horizontal, vertical) curvature: d(course)/d(progress) and
        d(gamma)/d(arc length). [1/m]"""
        at = self.plan.at(progress)
        return at["curvature_h"], at["curvature_v"]

    def position(self, progress) -> np.ndarray:
        """Path points (x, y, h) at each progress, shape (3, ...)."""
        x, y, _ = self.ground(progress)
        h, _ = self.altitude(progress)
        return np.stack((x, y, h))

    # --- projection ---------------------------------------------------------
    @cached_property
    def geometry(self) -> np.ndarray:
        """What the projection needs: progress at T1, L2 and the gate, the
        centre of T1 (x, y), its radius and the x where the northbound line starts."""
        st = self.starts
        c, f = self.turn_centre, self.final_start
        return np.array([st[1], st[2], st[5], c[0], c[1], self.turn_radius, f[0]])

    def project(self, x, y, previous):
        """Progress of the horizontal projection of (x, y), continuing from
        ``previous`` (arrays (n,)): the nearest of the projections on L1, T1
        and the northbound line that is not more than 100 m behind the
        previous one nor more than 1000 m ahead of it (:func:`project_point`)."""
        return project_point(self.plan._table.columns, self.geometry, np.asarray(x, float), np.asarray(y, float),
                             np.asarray(previous, float))


class PathReferences:
    """The reference source of the evaluation: references of evaluation.md
    section 4 from the path point nearest each aircraft.

    Parameters
    ----------
    path: the :class:`ApproachPath`.
    VA_ref: airspeed reference. [m/s]
    start_progress: progress of each aircraft at the start, (n,). [m]
    failure_progress: (2, n) progress at which engines 1 and 2 fail (inf never).
    divergence: |e_lat| or |e_vert| beyond which an aircraft has diverged. [m]

    ``status`` ends an aircraft when its progress reaches the gate.
    """

    names = REFERENCES

    def __init__(self, path: ApproachPath, VA_ref: float = 80.0, start_progress=0.0, failure_progress=None,
                 divergence: float = 500.0):
        self.path = path
        self.VA_ref = float(VA_ref)
        self.start_progress = start_progress
        self.failure_progress = failure_progress
        self.divergence = divergence
        self.backend = "numpy"

    def use_backend(self, name: str) -> None:
        """Compute the references on backend ``name`` (the flight's)."""
        self.backend = name

    def reset(self, trim) -> None:
        n = trim.n
        self.progress = np.broadcast_to(np.asarray(self.start_progress, float), (n,)).copy()
        fp = np.full((2, n), np.inf) if self.failure_progress is None else self.failure_progress
        self.fail_at = np.broadcast_to(np.asarray(fp, float), (2, n)).copy()

    def __call__(self, t, outputs):
        refs = np.empty((len(REFERENCES), outputs.shape[1]))
        table, geometry = self.path.plan._table.columns, self.path.geometry
        if self.backend == "numba":
            backend.compiled("path_references_columns")(table, geometry, self.VA_ref,
                                                        backend.kernel_input(outputs), self.progress, refs)
        else:
            self.progress = path_references(table, geometry, self.VA_ref, outputs, self.progress, refs)
        return refs

    def flight_plan(self, n: int) -> BatchPlan:
        """Every aircraft's flight plan: the approach path."""
        return BatchPlan([self.path.plan] * n)

    def status(self, t, outputs, refs):
        gate, lat, vert = self._status
        finished = self.progress >= gate
        far_lat = np.abs(refs[_E_LAT]) > self.divergence
        far_vert = np.abs(refs[_E_VERT]) > self.divergence
        return finished, {lat: far_lat, vert: far_vert}

    @cached_property
    def _status(self):
        """The gate's progress and the two divergence reasons (asked at every sample)."""
        return self.path.gate, f"|e_lat| > {self.divergence:g} m", f"|e_vert| > {self.divergence:g} m"

    def engine_failures(self, t, outputs, refs):
        return self.progress[None, :] >= self.fail_at


def coordinated_bank(chi_dot_ref, v_ground):
    """Bank angle of a coordinated turn at the path's turn rate. [rad]"""
    return np.arctan(v_ground * chi_dot_ref / G)
