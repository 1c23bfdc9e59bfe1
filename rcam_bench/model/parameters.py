"""Constants of the RCAM (tables 2.1-2.3 of the RCAM report) and the
per-aircraft parameter batch.

Everything is SI and radians. Positions in the manufacturer frame FM
(x aft, y right, z up) are stored in metres; table 2.1 gives them as
fractions of the mean aerodynamic chord, and :meth:`Aircraft.from_chord`
takes them that way.
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field as dc_field

import numpy as np

from rcam_bench.errors import ParameterError, shown_number, shown_text

DEG = np.pi / 180.0

# --- environment --------------------------------------------------------
RHO = 1.225
"""Air density, constant at every altitude (section 2.1.4). [kg/m^3]"""
G = 9.81
"""Gravitational acceleration (eq. 2.18). [m/s^2]"""

# --- geometry (table 2.1) -----------------------------------------------
CHORD = 6.6
"""Mean aerodynamic chord c. [m]"""
S_WING = 260.0
"""Wing planform area S. [m^2]"""
S_TAIL = 64.0
"""Tail planform area St. [m^2]"""
L_TAIL = 24.8
"""Distance lt between the wing-body and the tail aerodynamic centres. [m]"""
X_AC = 0.12 * CHORD
"""x of the wing-body aerodynamic centre in FM (y = z = 0). [m]"""

# --- aerodynamics (table 2.2 and NOTES.md) -------------------------------
ALPHA0 = -11.5 * DEG
"""Zero-lift angle of attack of the wing-body. [rad]"""
CL_ALPHA_WB = 5.5
"""Wing-body lift-curve slope in the linear range. [1/rad]"""
ALPHA_STALL_BREAK = 14.5 * DEG
"""End of the linear lift range, where the cubic of eq. 2.28 takes over. [rad]"""
CL_STALL_CUBIC = (-768.5, 609.2, -155.2, 15.212)
"""Coefficients of the post-break lift cubic, highest power first (eq. 2.28;
15.212 rather than the printed 15.2 makes the curve continuous)."""
CL_MAX = 2.75
"""Maximum lift coefficient quoted by the report (figure 2.8). [-]"""
CL_ALPHA_TAIL = 3.1
"""Tail lift-curve slope. [1/rad]"""
DOWNWASH_GRADIENT = 0.25
"""d(epsilon)/d(alpha). [-]"""
K_Q = 1.3
"""Pitch-rate correction factor kq of eq. 2.30. [-]"""
CD0 = 0.13
"""Zero-lift drag coefficient of eq. 2.36. [-]"""
K_DRAG = 0.07
"""Induced-drag factor k of eq. 2.36. [-]"""
CL0_DRAG = 0.45
"""Lift coefficient of least drag, CL0 of eq. 2.36. [-]"""
CY_BETA = -1.6
"""Side-force slope with sideslip, eq. 2.38. [1/rad]"""
CY_DR = 0.24
"""Side-force slope with rudder, eq. 2.38. [1/rad]"""

# Moment coefficients about the aerodynamic centre, normalised with c (eq. 2.40).
CROLL_BETA = -1.4
"""Rolling moment per rad of sideslip. [1/rad]"""
CROLL_P = -11.0
"""Rolling moment per unit of p c / VA (roll damping). [-]"""
CROLL_R = 5.0
"""Rolling moment per unit of r c / VA. [-]"""
CROLL_DA = -0.6
"""Rolling moment per rad of aileron. [1/rad]"""
CROLL_DR = 0.22
"""Rolling moment per rad of rudder. [1/rad]"""
CM0 = -0.59
"""Pitching moment at zero tail incidence. [-]"""
CM_Q = -4.03
"""Pitch damping factor: Cm_q = CM_Q S_t l_t^2 / (S c^2) per unit of q c / VA. [-]"""
CYAW_BETA_FADE_DEG = 15.0
"""The yaw stiffness (1 - alpha / 15 deg) beta fades out at this angle of attack. [deg]"""
CYAW_P = 1.7
"""Yawing moment per unit of p c / VA. [-]"""
CYAW_R = -11.5
"""Yawing moment per unit of r c / VA (yaw damping). [-]"""
CYAW_DR = -0.63
"""Yawing moment per rad of rudder. [1/rad]"""

# --- inertia (table 2.1, eq. 2.21) --------------------------------------
PRINCIPAL_INERTIA_PER_MASS = (40.0, 64.0, 100.0)
"""Principal moments of inertia per unit mass. [m^2]"""
PRINCIPAL_AXIS_ANGLE = -2.0 * DEG
"""Rotation from body to principal axes about yB. [rad]"""

# --- engines (table 2.1, eq. 2.47) --------------------------------------
M_THRUST_SCALE = 120000.0
"""Mass m120 that scales throttle to thrust, T = TH m120 g. [kg]"""
THRUST_PER_RAD = M_THRUST_SCALE * G
"""Thrust of one engine per rad of throttle, T = TH m120 g (eq. 2.47). [N/rad]"""
Y_ENGINE = (-7.94, 7.94)
"""y of engines 1 (left) and 2 (right) in FM. [m]"""
Z_ENGINE = -1.9
"""z of both engines in FM (below the reference, FM z is up). [m]"""

# --- ranges of table 2.1 ------------------------------------------------
MASS_RANGE = (100000.0, 150000.0)
"""Mass range. [kg]"""
XCG_RANGE = (0.15, 0.31)
YCG_RANGE = (-0.03, 0.03)
ZCG_RANGE = (0.0, 0.21)
"""Centre-of-gravity ranges in FM. [fraction of the chord]"""

NOMINAL_MASS = 120000.0
NOMINAL_CG = (0.23, 0.0, 0.0)


def inertia_per_mass_body() -> tuple[float, float, float, float]:
    """Body-axis inertia per unit mass from the principal values (eq. 2.21).

    Returns
    -------
    (Ix, Iy, Iz, Ixz): in m^2, with the tensor
        ``[[Ix, 0, -Ixz], [0, Iy, 0], [-Ixz, 0, Iz]]`` (NOTES.md).
    """
    ix_p, iy_p, iz_p = PRINCIPAL_INERTIA_PER_MASS
    two = 2.0 * PRINCIPAL_AXIS_ANGLE
    ix = 0.5 * (ix_p + iz_p) + 0.5 * (ix_p - iz_p) * np.cos(two)
    iz = 0.5 * (ix_p + iz_p) - 0.5 * (ix_p - iz_p) * np.cos(two)
    # Ixz = (IX - IZ)/2 sin(2 * -2 deg) = +2.09 m^2, entering the tensor as -Ixz
    # (NOTES.md: the other sign moves the lateral modes off table 4.1).
    ixz = 0.5 * (ix_p - iz_p) * np.sin(two)
    return float(ix), float(iy_p), float(iz), float(ixz)


def real_array(name: str, value, ndim: int | None = 1, error: type[Exception] = ParameterError) -> np.ndarray:
    """``value`` as floats, of at most ``ndim`` dimensions (a scalar is 1 value; None: any, the caller
    checks its shape): the check every array argument of the API shares. A complex, text, bool or ragged
    value is refused in one line, as ``error``: complex had been cast with its imaginary part dropped (only
    a warning), text parsed, None taken as NaN.
    """
    try:
        raw = np.asarray(value)
    except ValueError:  # ragged nested lists
        raw = None
    if raw is None or raw.dtype.kind not in "iuf" or (ndim is not None and raw.ndim > ndim):
        if raw is None:
            got = f"lists of different lengths, {shown_text(value)[:60]}"
        elif raw.ndim == 0:
            got = f"{shown_text(value)[:60]} ({raw.dtype})"
        else:  # an array's own repr runs over several lines
            got = f"an array of {raw.dtype}, shape {raw.shape}"
        what = ("a real number or an array of real numbers, one per aircraft" if ndim == 1 else
                "an array of real numbers" if ndim is None else f"real numbers, in at most {ndim} dimensions")
        raise error(f"{name}: expected {what}; received {got}")
    return raw.astype(float, copy=False)  # a float array as it is, as np.asarray(value, float) had


def first_bad(name: str, arr: np.ndarray, unit: str = "") -> None:
    """Refuse a non-finite value of ``arr`` (n,), naming the first aircraft at fault and its value."""
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ParameterError(f"{name} of aircraft {bad} is {arr[bad]}{unit}; it must be finite")


def _as_row(name: str, value, n: int | None) -> np.ndarray:
    arr = np.atleast_1d(real_array(name, value))
    if n is not None and arr.size == 1:
        arr = np.full(n, arr[0])
    return arr


_FIELDS = ("mass", "x_cg_m", "y_cg_m", "z_cg_m", "Ix", "Iy", "Iz", "Ixz")


@dataclass(frozen=True)
class Aircraft:
    """Parameters of a batch of n aircraft, each an array of shape (n,).

    Attributes
    ----------
    mass: total mass m. [kg]
    x_cg_m, y_cg_m, z_cg_m: centre of gravity in FM (x aft, y right, z up). [m]
        (Named ``_m`` apart from the fractions of the chord c, ``xcg``,
        ``ycg``, ``zcg``, that table 2.1, trim and the scenarios use.)
    Ix, Iy, Iz, Ixz: body-axis inertia, tensor
        ``[[Ix, 0, -Ixz], [0, Iy, 0], [-Ixz, 0, Iz]]``. [kg m^2]

    Build with :meth:`from_chord` (cg as fractions of the chord, inertia
    scaled with mass as table 2.1 does) or directly when the inertia is
    known. Construction checks that every value is finite and physical
    and, unless ``check_ranges=False`` is passed to :meth:`from_chord`,
    that mass and cg lie in the ranges of table 2.1.
    """

    mass: np.ndarray
    x_cg_m: np.ndarray
    y_cg_m: np.ndarray
    z_cg_m: np.ndarray
    Ix: np.ndarray
    Iy: np.ndarray
    Iz: np.ndarray
    Ixz: np.ndarray

    def __post_init__(self):
        rows = {f: _as_row(f, getattr(self, f), None) for f in _FIELDS}
        n = max(a.size for a in rows.values())
        sizes = {f: a.size for f, a in rows.items() if a.size != 1}
        if len(set(sizes.values())) > 1:
            raise ParameterError(
                "parameters disagree on the number of aircraft: "
                + ", ".join(f"{f} has {k}" for f, k in sizes.items())
                + "; give one value per aircraft, or a scalar"
            )
        for field, arr in rows.items():
            if arr.size == 1:
                arr = np.full(n, arr[0])
            if not np.all(np.isfinite(arr)):
                bad = int(np.flatnonzero(~np.isfinite(arr))[0])
                raise ParameterError(f"{field} of aircraft {bad} is {arr[bad]}: parameters must be finite")
            if field in ("mass", "Ix", "Iy", "Iz") and np.any(arr <= 0):
                bad = int(np.flatnonzero(arr <= 0)[0])
                hint = " (mass in kg, table 2.1: 100000 to 150000)" if field == "mass" else ""
                raise ParameterError(f"{field} of aircraft {bad} is {arr[bad]:g}: it must be positive{hint}")
            arr.setflags(write=False)
            object.__setattr__(self, field, arr)
        det = self.Ix * self.Iz - self.Ixz**2
        if np.any(det <= 0):
            raise ParameterError("inertia tensor is not positive definite: need Ix*Iz > Ixz^2")
        # Inverse of the x-z block of the inertia tensor, used every step.
        inv_xz = (self.Iz / det, self.Ixz / det, self.Ix / det)
        packed = np.vstack([getattr(self, f) for f in _FIELDS] + list(inv_xz))
        packed.setflags(write=False)
        object.__setattr__(self, "packed", packed)

    packed: np.ndarray = dc_field(default=None, init=False, repr=False, compare=False)
    """The parameters as one array (11, n), the kernels' form: mass, x_cg_m,
    y_cg_m, z_cg_m, Ix, Iy, Iz, Ixz, then the entries (Iz, Ixz, Ix)/det of the
    inverse of the x-z block of the inertia tensor. Set on construction."""

    @property
    def n(self) -> int:
        """Number of aircraft in the batch."""
        return int(self.mass.size)

    @classmethod
    def from_chord(
        cls,
        mass=NOMINAL_MASS,
        xcg=NOMINAL_CG[0],
        ycg=NOMINAL_CG[1],
        zcg=NOMINAL_CG[2],
        n: int | None = None,
        check_ranges: bool = True,
    ) -> Aircraft:
        """Build a batch from table 2.1's quantities.

        Parameters
        ----------
        mass: total mass, scalar or array of shape (n,). [kg]
        xcg, ycg, zcg: cg position in FM, scalar or array. [fraction of c]
        n: batch size when every argument is a scalar (default 1).
        check_ranges: reject values outside table 2.1's ranges.
        """
        mass = _as_row("mass", mass, n)
        xcg, ycg, zcg = (_as_row(k, v, n) for k, v in (("xcg", xcg), ("ycg", ycg), ("zcg", zcg)))
        size = max(a.size for a in (mass, xcg, ycg, zcg))
        mass, xcg, ycg, zcg = (np.broadcast_to(a, (size,)).copy() if a.size == 1 else a for a in (mass, xcg, ycg, zcg))
        for name, arr in (("mass", mass), ("xcg", xcg), ("ycg", ycg), ("zcg", zcg)):
            first_bad(name, arr)  # the whole batch's array had been printed
        if np.any(mass <= 0):
            bad = int(np.flatnonzero(mass <= 0)[0])
            raise ParameterError(f"mass of aircraft {bad} is {mass[bad]:g} kg: it must be positive (table 2.1: 100000 to 150000 kg)")
        if check_ranges:
            _check_range("mass", mass, MASS_RANGE, "kg", None)
            _check_range("xcg", xcg, XCG_RANGE, "c", 3)
            _check_range("ycg", ycg, YCG_RANGE, "c", 3)
            _check_range("zcg", zcg, ZCG_RANGE, "c", 3)
        ix, iy, iz, ixz = inertia_per_mass_body()
        return cls(
            mass=mass,
            x_cg_m=xcg * CHORD,
            y_cg_m=ycg * CHORD,
            z_cg_m=zcg * CHORD,
            Ix=ix * mass,
            Iy=iy * mass,
            Iz=iz * mass,
            Ixz=ixz * mass,
        )

    def packed_for(self, n: int) -> np.ndarray:
        """:attr:`packed` with one column per aircraft of a batch of n: itself,
        or this one aircraft's column repeated n times, read-only like it
        (numba compiles a kernel once per layout and mutability it is handed)."""
        if self.packed.shape[1] == n:
            return self.packed
        if self.n != 1:
            raise ValueError(f"parameters of {self.n} aircraft cannot serve a batch of {n}")
        repeated = np.repeat(self.packed, n, axis=1)
        repeated.setflags(write=False)
        return repeated

    def take(self, index) -> Aircraft:
        """The sub-batch at ``index`` (an int, slice or index array)."""
        idx = np.atleast_1d(np.arange(self.n)[index])
        return Aircraft(**{f: getattr(self, f)[idx] for f in _FIELDS})

    @classmethod
    def concatenate(cls, batches) -> Aircraft:
        """One batch made of several, in order."""
        return cls(**{f: np.concatenate([getattr(b, f) for b in batches]) for f in _FIELDS})

    @property
    def cg_chord(self) -> np.ndarray:
        """cg position in FM as fractions of the chord, shape (3, n)."""
        return np.vstack([self.x_cg_m, self.y_cg_m, self.z_cg_m]) / CHORD



def _check_range(name, arr, bounds, unit, digits):
    """ParameterError where an aircraft's value lies outside ``bounds``; shown with ``digits`` decimals
    (None: %g)."""
    lo, hi = bounds
    fmt = "%g" if digits is None else f"%.{digits}f"
    tol = 1e-9 * max(abs(lo), abs(hi), 1.0)
    bad = np.flatnonzero((arr < lo - tol) | (arr > hi + tol))
    if bad.size:
        i = int(bad[0])
        shown = fmt % arr[i] if digits is None else shown_number(arr[i], digits)
        base = (f"{name} of aircraft {i} is {shown} {unit}, outside table 2.1's range "
                f"{fmt % lo} to {fmt % hi} {unit}")
        exc = ParameterError(f"{base}; pass check_ranges=False to study it anyway")
        exc.cli_message = f"{base}; give a value in that range"
        raise exc


@dataclass(frozen=True)
class ActuatorLimits:
    """First-order lag with rate and position limits (section 2.2, table 2.3)."""

    name: str
    tau: float
    """Time constant. [s]"""
    min: float
    """Lower position limit. [rad]"""
    max: float
    """Upper position limit. [rad]"""
    rate: float
    """Rate limit, both directions. [rad/s]"""


ACTUATORS = (
    ActuatorLimits("dA", 0.15, -25.0 * DEG, 25.0 * DEG, 25.0 * DEG),
    ActuatorLimits("dT", 0.15, -25.0 * DEG, 10.0 * DEG, 15.0 * DEG),
    ActuatorLimits("dR", 0.30, -30.0 * DEG, 30.0 * DEG, 25.0 * DEG),
    ActuatorLimits("TH1", 1.5, 0.5 * DEG, 10.0 * DEG, 1.6 * DEG),
    ActuatorLimits("TH2", 1.5, 0.5 * DEG, 10.0 * DEG, 1.6 * DEG),
)
"""Actuator and engine models in control order (table 2.3, eqs. 2.50-2.53)."""

ENGINE_FAILURE_TAU = 3.3
"""Time constant of a failed engine's decay, eq. 2.54. [s]"""
ENGINE_FAILURE_THROTTLE = 0.5 * DEG
"""Throttle a failed engine decays to. [rad]"""
