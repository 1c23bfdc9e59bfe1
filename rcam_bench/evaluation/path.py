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
from rcam_bench.flightplan import BatchPlan, FlightPlan, chain
from rcam_bench.model.parameters import DEG, G
from rcam_bench.model.signals import Y

SEGMENTS = ("L1", "T1", "L2", "D1", "G1")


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
    def project(self, x, y, previous):
        """Progress of the horizontal projection of (x, y), continuing from
        ``previous`` (arrays (n,)): the nearest of the projections on L1, T1
        and the northbound line that is not more than 100 m behind the
        previous one nor more than 1000 m ahead of it."""
        st = self.starts
        cands = np.stack((
            np.clip(y, st[0] - 1e4, st[1]),                                  # L1 (extends back)
            self._project_arc(x, y),                                         # T1
            np.clip(st[2] + (x - self.final_start[0]), st[2], st[5] + 1e4),  # L2 + D1 + G1 (extends on)
        ))
        px, py, _ = self.ground(cands)
        dist = np.hypot(px - x, py - y)
        ok = (cands >= previous - 100.0) & (cands <= previous + 1000.0)
        dist = np.where(ok, dist, np.inf)
        best = np.argmin(dist, axis=0)
        chosen = np.take_along_axis(cands, best[None], axis=0)[0]
        return np.where(np.isfinite(dist.min(axis=0)), chosen, previous)

    def _project_arc(self, x, y):
        c = self.turn_centre
        # Angle turned from the arc's start (radial pointing south of the centre).
        ang = np.arctan2(y - c[1], -(x - c[0]))
        ang = np.clip(ang, 0.0, np.pi / 2)
        return self.starts[1] + self.turn_radius * ang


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

    def reset(self, trim) -> None:
        n = trim.n
        self.progress = np.broadcast_to(np.asarray(self.start_progress, float), (n,)).copy()
        fp = np.full((2, n), np.inf) if self.failure_progress is None else self.failure_progress
        self.fail_at = np.broadcast_to(np.asarray(fp, float), (2, n)).copy()

    def __call__(self, t, outputs):
        x, y, h = outputs[Y["x"]], outputs[Y["y"]], -outputs[Y["z"]]
        finite = np.isfinite(x) & np.isfinite(y)
        s = self.path.project(np.where(finite, x, 0.0), np.where(finite, y, 0.0), self.progress)
        self.progress = np.where(finite, s, self.progress)
        s = self.progress
        at = self.path.plan.at(s)
        px, py, chi, h_ref, gamma = at["x"], at["y"], at["course"], at["h"], at["gamma"]
        kh, kv = at["curvature_h"], at["curvature_v"]
        v_ground = np.hypot(outputs[Y["uV"]], outputs[Y["vV"]])
        refs = np.empty((len(REFERENCES), x.size))
        refs[REF["VA_ref"]] = self.VA_ref
        refs[REF["h_ref"]] = h_ref
        refs[REF["e_lat"]] = -(x - px) * np.sin(chi) + (y - py) * np.cos(chi)
        refs[REF["e_vert"]] = h - h_ref
        refs[REF["chi_ref"]] = chi
        refs[REF["gamma_ref"]] = gamma
        refs[REF["chi_dot_ref"]] = kh * v_ground
        refs[REF["gamma_dot_ref"]] = kv * v_ground / np.cos(gamma)
        refs[REF["segment"]] = at["segment"]
        refs[REF["s"]] = s
        return refs

    def flight_plan(self, n: int) -> BatchPlan:
        """Every aircraft's flight plan: the approach path."""
        return BatchPlan([self.path.plan] * n)

    def status(self, t, outputs, refs):
        finished = self.progress >= self.path.gate
        far_lat = np.abs(refs[REF["e_lat"]]) > self.divergence
        far_vert = np.abs(refs[REF["e_vert"]]) > self.divergence
        return finished, {f"|e_lat| > {self.divergence:g} m": far_lat, f"|e_vert| > {self.divergence:g} m": far_vert}

    def engine_failures(self, t, outputs, refs):
        return self.progress[None, :] >= self.fail_at


def coordinated_bank(chi_dot_ref, v_ground):
    """Bank angle of a coordinated turn at the path's turn rate. [rad]"""
    return np.arctan(v_ground * chi_dot_ref / G)
