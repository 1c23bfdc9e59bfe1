"""The windshear of section 2.3.3: a downburst as a pair of line vortices.

Two counter-rotating line vortices lie across the course, ``spacing`` either
side of the symmetry axis at ``height``; their mirror images below the
ground make the vertical wind vanish there. Each induces the finite-core
velocity ``Gamma r / (2 pi (r^2 + rc^2))`` about its line. The flow is
downward between the vortices and outward below them: flying along the
course through the axis one meets a headwind, a downdraft, then a
tailwind. The report interpolates a table of this field; here it is
evaluated analytically at each aircraft's position.

Every parameter is an array over the batch (circulation 0 switches it off),
so one batch can fly the windshear, the severe one and none at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rcam_bench.errors import ParameterError
from rcam_bench.model.backend import kernel
from rcam_bench.model.parameters import G


@dataclass(frozen=True)
class Windshear:
    """A downburst field for a batch of n aircraft (each attribute shape (n,)).

    Attributes
    ----------
    x_axis, y_axis: ground position of the symmetry axis in FE. [m]
    course: direction of flight through the field, from north; the
        vortex plane contains it. [rad]
    circulation: Gamma of each vortex (0 for none). [m^2/s]
    core_radius: rc of the finite-core profile. [m]
    spacing: distance of each vortex from the axis. [m]
    height: altitude of the vortices. [m]
    """

    x_axis: np.ndarray
    y_axis: np.ndarray
    course: np.ndarray
    circulation: np.ndarray
    core_radius: np.ndarray
    spacing: np.ndarray
    height: np.ndarray

    def __post_init__(self):
        fields = ("x_axis", "y_axis", "course", "circulation", "core_radius", "spacing", "height")
        arrs = {f: np.atleast_1d(np.asarray(getattr(self, f), dtype=float)) for f in fields}
        n = max(a.size for a in arrs.values())
        for f, a in arrs.items():
            if a.size not in (1, n) or a.ndim != 1:
                raise ParameterError(f"windshear {f}: expected a scalar or {n} values, received shape {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ParameterError(f"windshear {f} must be finite, received {a}")
            object.__setattr__(self, f, np.broadcast_to(a, (n,)).copy())
        for f, hint in (("core_radius", "300 m in the evaluation"), ("spacing", "1000 m"), ("height", "600 m")):
            bad = getattr(self, f) <= 0
            if bad.any():
                raise ParameterError(
                    f"windshear {f} is {getattr(self, f)[bad][0]:g} m: it must be positive ({hint}); "
                    + ("a zero core makes the wind infinite at the vortex lines" if f == "core_radius" else "")
                )
        if np.any(self.circulation < 0):
            raise ParameterError(
                "windshear circulation must be zero or positive (a downburst); "
                f"received {self.circulation[self.circulation < 0][0]:g} m^2/s"
            )

    @property
    def n(self) -> int:
        return self.circulation.size

    @classmethod
    def on_segment(
        cls,
        start_e,
        course: float,
        gamma: float,
        length: float,
        *,
        axis_altitude: float | None = None,
        axis_distance: float | None = None,
        circulation=20000.0,
        core_radius=300.0,
        spacing=1000.0,
        height=600.0,
    ) -> Windshear:
        """Place the field on a straight path segment.

        Parameters
        ----------
        start_e: start of the segment in FE (x north, y east, z down). [m]
        course, gamma: course and flight-path angle of the segment. [rad]
        length: length of the segment along its direction. [m]
        axis_altitude: put the axis where the segment is at this altitude, or
        axis_distance: this far along the segment. [m]
        circulation, core_radius, spacing, height: as the attributes,
            scalars or arrays over the batch.

        Raises
        ------
        ParameterError: the axis is off the segment.
        """
        start = np.asarray(start_e, dtype=float)
        h0 = -start[2]
        if (axis_altitude is None) == (axis_distance is None):
            raise ParameterError("windshear placement: give exactly one of axis_altitude or axis_distance")
        if axis_altitude is not None:
            h1 = h0 + length * np.sin(gamma)
            lo, hi = min(h0, h1), max(h0, h1)
            if not (lo <= axis_altitude <= hi) or np.sin(gamma) == 0 and axis_altitude != h0:
                raise ParameterError(
                    f"windshear axis at altitude {axis_altitude:g} m is off the path: the segment spans "
                    f"{lo:g} to {hi:g} m; choose an altitude in that range"
                )
            axis_distance = (axis_altitude - h0) / np.sin(gamma) if np.sin(gamma) != 0 else 0.0
        if not (0.0 <= axis_distance <= length):
            raise ParameterError(
                f"windshear axis {axis_distance:g} m along the segment is off the path: the segment is "
                f"{length:g} m long; choose a distance in 0 to {length:g} m"
            )
        ground = axis_distance * np.cos(gamma)
        return cls(
            x_axis=start[0] + ground * np.cos(course),
            y_axis=start[1] + ground * np.sin(course),
            course=course,
            circulation=circulation,
            core_radius=core_radius,
            spacing=spacing,
            height=height,
        )

    def along_and_up(self, positions_e):
        """Distance along the course from the axis and altitude, each (n,) or (n, k)."""
        pos = np.asarray(positions_e, dtype=float)
        x, y, z = pos[0], pos[1], pos[2]
        shape = (-1,) + (1,) * (x.ndim - 1)
        c, s = np.cos(self.course).reshape(shape), np.sin(self.course).reshape(shape)
        along = (x - self.x_axis.reshape(shape)) * c + (y - self.y_axis.reshape(shape)) * s
        return along, -z

    @property
    def packed(self) -> np.ndarray:
        """The parameters as one array (7, n), the kernel's form, in the attributes' order."""
        return np.vstack([self.x_axis, self.y_axis, self.course, self.circulation, self.core_radius,
                          self.spacing, self.height])

    def wind_e(self, positions_e):
        """Wind in FE [WxE, WyE, WzE] at positions (3, n) (or (3, n, k)). [m/s]

        The horizontal wind lies along the course; WzE is positive down.
        """
        pos = np.asarray(positions_e, dtype=float)
        sh = self.packed.reshape((7, -1) + (1,) * (pos.ndim - 2))
        return np.stack(shear_wind(pos[0], pos[1], pos[2], sh))


@kernel
def _vortex(along, h, centre_s, centre_h, k_gamma, rc2):
    """(along, up) velocity of one finite-core line vortex of circulation
    ``k_gamma`` (signed, over 2 pi) centred at (centre_s, centre_h)."""
    ds, dh = along - centre_s, h - centre_h
    k = k_gamma / (ds * ds + dh * dh + rc2)
    return -k * dh, k * ds


@kernel
def shear_wind(x, y, z, sh):
    """The kernel of :meth:`Windshear.wind_e`: wind in FE (north, east, down)
    at position (x, y, z) for the field ``sh`` (:attr:`Windshear.packed`)."""
    c, s = np.cos(sh[2]), np.sin(sh[2])
    along = (x - sh[0]) * c + (y - sh[1]) * s
    h = -z
    k = sh[3] / (2.0 * np.pi)
    rc2 = sh[4] * sh[4]
    d, H = sh[5], sh[6]
    # Left vortex turns clockwise in the (along, up) plane, right one
    # anticlockwise; their images below the ground turn the other way.
    a1, u1 = _vortex(along, h, -d, H, -k, rc2)
    a2, u2 = _vortex(along, h, d, H, k, rc2)
    a3, u3 = _vortex(along, h, -d, -H, k, rc2)
    a4, u4 = _vortex(along, h, d, -H, -k, rc2)
    u_along = ((a1 + a2) + a3) + a4
    u_up = ((u1 + u2) + u3) + u4
    return u_along * c, u_along * s, -u_up


def f_factor(wind_e, t, VA, gamma_a, course):
    """The windshear hazard index along a flight, as the report defines it.

    F = (dWx/dt)/g cos(gamma_a) - (dWz/dt)/g sin(gamma_a) + Wz/VA, with Wx the
    wind along the track (positive tailwind) and Wz the wind down.

    Parameters
    ----------
    wind_e: wind in FE met along the flight, shape (3, k). [m/s]
    t: times of the samples, shape (k,). [s]
    VA: airspeed, scalar or shape (k,). [m/s]
    gamma_a: air-relative flight-path angle, scalar or shape (k,). [rad]
    course: track, scalar or shape (k,). [rad]

    Returns
    -------
    F, shape (k,); positive F costs energy (about the climb gradient lost).
    """
    wind_e = np.asarray(wind_e, dtype=float)
    Wx = wind_e[0] * np.cos(course) + wind_e[1] * np.sin(course)
    Wz = wind_e[2]
    dWx = np.gradient(Wx, t)
    dWz = np.gradient(Wz, t)
    return dWx / G * np.cos(gamma_a) - dWz / G * np.sin(gamma_a) + Wz / VA


def still_air_pass(start_e, course, gamma, length, VA, dt=0.1):
    """Positions and times of a still-air pass at airspeed VA along a straight
    segment: shape (3, k) and (k,)."""
    start = np.asarray(start_e, dtype=float)
    t = np.arange(0.0, length / VA + 1e-9, dt)
    s = VA * t
    direction = np.array([np.cos(gamma) * np.cos(course), np.cos(gamma) * np.sin(course), -np.sin(gamma)])
    return start[:, None] + direction[:, None] * s[None, :], t
