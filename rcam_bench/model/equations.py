"""The RCAM equations of motion (chapter 2 of the RCAM report), for a batch.

One pure function, :func:`dynamics`, computes the state derivatives and,
on request, the 21 outputs of table 2.6 for n aircraft at once. Trim,
linearisation, analysis and simulation all call it; nothing else in
rcam-bench holds physics.

Conventions (NOTES.md): FE x north, y east, z down; FB x nose, y right
wing, z down; FM (cg, aerodynamic centre and engine positions) x aft,
y right, z up. Arrays are laid out (signals, n) in the order of
:mod:`rcam_bench.model.signals`. The vectorised contract holds exactly:
``dynamics(x, u, ac)[0][:, i] == dynamics(x[:, [i]], u[:, [i]], ac.take(i))[0][:, 0]``.
"""

from __future__ import annotations

import numpy as np

from rcam_bench.errors import StateError
from rcam_bench.model import backend
from rcam_bench.model.backend import kernel, select
from rcam_bench.model import parameters as P
from rcam_bench.model.signals import OUTPUTS, STATES

N_STATES = len(STATES)
N_OUTPUTS = len(OUTPUTS)

_HALF_RHO_S = 0.5 * P.RHO * P.S_WING
_CLT_ST_S = P.CL_ALPHA_TAIL * P.S_TAIL / P.S_WING
_KQ_LT = P.K_Q * P.L_TAIL
_ONE_MINUS_DEDA = 1.0 - P.DOWNWASH_GRADIENT
_DEDA_ALPHA0 = P.DOWNWASH_GRADIENT * P.ALPHA0
_CM_ALPHA = -P.CL_ALPHA_TAIL * P.S_TAIL * P.L_TAIL / (P.S_WING * P.CHORD)
_C_CM_Q = P.CHORD * (P.CM_Q * P.S_TAIL * P.L_TAIL**2 / (P.S_WING * P.CHORD**2))
_CN_BETA_SLOPE = 180.0 / (P.CYAW_BETA_FADE_DEG * np.pi)
# Yaw moment of the engines about the FM origin per rad of throttle
# difference: -(y_eng1 T1 + y_eng2 T2) with y_eng1 = -y_eng2.
_YAW_PER_RAD = P.Y_ENGINE[1] * P.THRUST_PER_RAD


def lift_coefficient_wing_body(alpha):
    """Wing-body lift coefficient CLwb (eq. 2.28 with NOTES.md's constant).

    Parameters
    ----------
    alpha: angle of attack, any shape. [rad]

    Returns
    -------
    CLwb, same shape. [-]
    """
    return lift_drag(np.asarray(alpha, dtype=float))[0]


def drag_coefficient(alpha):
    """Drag coefficient CD (eq. 2.36), any shape. [-]"""
    return lift_drag(np.asarray(alpha, dtype=float))[1]


@kernel
def lift_drag(alpha):
    """(CLwb, CD) of eqs. 2.28 and 2.36, sharing the linear lift term."""
    linear = P.CL_ALPHA_WB * (alpha - P.ALPHA0)
    dev = linear - P.CL0_DRAG
    CD = P.CD0 + P.K_DRAG * dev * dev
    a3, a2, a1, a0 = P.CL_STALL_CUBIC
    cubic = ((a3 * alpha + a2) * alpha + a1) * alpha + a0
    return select(alpha > P.ALPHA_STALL_BREAK, cubic, linear), CD


@kernel
def rotation_body_from_vertical(phi, theta, psi):
    """R_BV of eq. 2.14 as nine entries (r00, r01, ..., r22), each of phi's shape."""
    return rotation_from_trig(np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi))


@kernel
def rotation_from_trig(cph, sph, cth, sth, cps, sps):
    """R_BV of eq. 2.14 from the cosines and sines of phi, theta and psi, as nine entries."""
    sph_sth, cph_sth = sph * sth, cph * sth
    return (cth * cps, cth * sps, -sth,
            sph_sth * cps - cph * sps, sph_sth * sps + cph * cps, sph * cth,
            cph_sth * cps + sph * sps, cph_sth * sps - sph * cps, cph * cth)


@kernel
def air_velocity_body(ub, vb, wb, R, w):
    """Airspeed vector in FB (eq. 2.26, NOTES.md): inertial velocity minus the
    FE wind rotated to FB (R_BV, nine entries) minus the FB gusts; ``w`` holds
    [W_E, W_B] as six rows."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    ua = ub - (r00 * w[0] + r01 * w[1] + r02 * w[2]) - w[3]
    va = vb - (r10 * w[0] + r11 * w[1] + r12 * w[2]) - w[4]
    wa = wb - (r20 * w[0] + r21 * w[1] + r22 * w[2]) - w[5]
    return ua, va, wa


@kernel
def airspeed_kernel(x, w):
    """Airspeed VA of states ``x`` in winds ``w``. [m/s]"""
    ua, va, wa = air_velocity_body(x[6], x[7], x[8], rotation_body_from_vertical(x[3], x[4], x[5]), w)
    return np.sqrt(ua * ua + va * va + wa * wa)


@kernel
def rotate(R, v0, v1, v2):
    """R (v0, v1, v2) for R_BV as nine entries (FE to FB), as three values."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    return r00 * v0 + r01 * v1 + r02 * v2, r10 * v0 + r11 * v1 + r12 * v2, r20 * v0 + r21 * v1 + r22 * v2


@kernel
def rotate_back(R, v0, v1, v2):
    """R^T (v0, v1, v2) (FB to FE), the inverse of :func:`rotate`."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    return r00 * v0 + r10 * v1 + r20 * v2, r01 * v0 + r11 * v1 + r21 * v2, r02 * v0 + r12 * v1 + r22 * v2


def airspeed(x, wind):
    """Airspeed VA of aircraft states x (12, n) in wind (6, n), shape (n,). [m/s]"""
    return airspeed_kernel(np.asarray(x, dtype=float), np.asarray(wind, dtype=float))


@kernel
def rates(x, c, w, prm, xdot, y, with_outputs):
    """The RCAM's state derivatives, and on request its outputs: the kernel.

    Parameters
    ----------
    x: the 12 states of table 2.4 (``signals.STATES``), rows indexed x[0]..x[11].
    c: the 5 control positions [dA, dT, dR, TH1, TH2]. [rad]
    w: the 6 wind inputs [W_E, W_B]. [m/s]
    prm: the 11 rows of :attr:`Aircraft.packed`.
    xdot: written: the 12 derivatives.
    y: written when ``with_outputs``: the 21 outputs of table 2.6.

    Each argument is indexed by signal: ``x[0]`` is a float for one
    aircraft (the compiled backend) or a row of n (numpy).
    """
    p, q, r, phi, theta, psi, u_b, v_b, w_b = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8]
    dA, dT, dR, TH1, TH2 = c[0], c[1], c[2], c[3], c[4]
    mass, ax, y_cg, z_cg, Ix, Iy, Iz, Ixz, i11, i13, i33 = (
        prm[0], prm[1] - P.X_AC, prm[2], prm[3], prm[4], prm[5], prm[6], prm[7], prm[8], prm[9], prm[10])

    cph, sph, cth, sth = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    R = rotation_from_trig(cph, sph, cth, sth, np.cos(psi), np.sin(psi))
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    ua, va, wa = air_velocity_body(u_b, v_b, w_b, R, w)
    uw2 = ua * ua + wa * wa
    VA = np.sqrt(uw2 + va * va)
    inv_va = 1.0 / VA
    alpha = np.arctan2(wa, ua)
    beta = np.arcsin(va * inv_va)
    qbar_s = _HALF_RHO_S * VA * VA

    # Aerodynamic coefficients (eqs. 2.27-2.38); alpha - eps = 0.75 alpha + 0.25 alpha0.
    alpha_eps = _ONE_MINUS_DEDA * alpha + _DEDA_ALPHA0
    q_va = q * inv_va
    CLwb, CD = lift_drag(alpha)
    CL = CLwb + _CLT_ST_S * (alpha_eps + dT + _KQ_LT * q_va)
    CY = P.CY_BETA * beta + P.CY_DR * dR

    # Forces: stability axes [-D, Y, -L] rotated to FB by alpha (eq. 2.13).
    inv_uw = 1.0 / np.sqrt(uw2)
    ca = ua * inv_uw
    sa = wa * inv_uw
    fx_a = qbar_s * (CL * sa - CD * ca)
    fy_a = qbar_s * CY
    fz_a = -qbar_s * (CD * sa + CL * ca)

    # Moments about the aerodynamic centre, in FB, normalised with c (eq. 2.40).
    c_va = P.CHORD * inv_va
    Cl = P.CROLL_BETA * beta + c_va * (P.CROLL_P * p + P.CROLL_R * r) + P.CROLL_DA * dA + P.CROLL_DR * dR
    Cm = P.CM0 + _CM_ALPHA * (alpha_eps + dT) + _C_CM_Q * q_va
    Cn = (1.0 - _CN_BETA_SLOPE * alpha) * beta + c_va * (P.CYAW_P * p + P.CYAW_R * r) + P.CYAW_DR * dR
    qbar_sc = qbar_s * P.CHORD
    # Transfer to the cg: M_cg = M_ac + arm x F_A, with the arm cg -> ac in
    # FB [x_cg - x_ac, -y_cg, z_cg] (NOTES.md).
    # Thrust along xB (eqs. 2.47-2.49): arm cg -> engine i in FB is
    # [., y_eng_i - y_cg, z_cg - z_eng], moment [0, arm_z T_i, -arm_y T_i].
    thrust = (TH1 + TH2) * P.THRUST_PER_RAD
    fx_total = fx_a + thrust
    L = qbar_sc * Cl - y_cg * fz_a - z_cg * fy_a
    M = qbar_sc * Cm + z_cg * fx_a - ax * fz_a + (z_cg - P.Z_ENGINE) * thrust
    N = qbar_sc * Cn + ax * fy_a + y_cg * fx_total + _YAW_PER_RAD * (TH1 - TH2)

    # Force equations (eqs. 2.16-2.18): forces over mass, gravity (the
    # third column of R_BV times g), minus omega x V_B.
    inv_m = 1.0 / mass
    xdot[6] = fx_total * inv_m - (q * w_b - r * v_b) + P.G * r02
    xdot[7] = fy_a * inv_m - (r * u_b - p * w_b) + P.G * r12
    xdot[8] = fz_a * inv_m - (p * v_b - q * u_b) + P.G * r22

    # Moment equations (eq. 2.19), tensor [[Ix,0,-Ixz],[0,Iy,0],[-Ixz,0,Iz]].
    hx = Ix * p - Ixz * r
    hy = Iy * q
    hz = Iz * r - Ixz * p
    ml = L - (q * hz - r * hy)
    mn = N - (p * hy - q * hx)
    xdot[0] = i11 * ml + i13 * mn
    xdot[1] = (M - (r * hx - p * hz)) / Iy
    xdot[2] = i13 * ml + i33 * mn

    # Euler angle rates (eqs. 2.23-2.24).
    sq_cr = sph * q + cph * r
    xdot[3] = p + sq_cr * (sth / cth)
    xdot[4] = cph * q - sph * r
    xdot[5] = sq_cr / cth

    # Position in FE (eq. 2.22): R_VB V_B with R_VB = R_BV^T.
    uV = r00 * u_b + r10 * v_b + r20 * w_b
    vV = r01 * u_b + r11 * v_b + r21 * w_b
    wV = r02 * u_b + r12 * v_b + r22 * w_b
    xdot[9] = uV
    xdot[10] = vV
    xdot[11] = wV
    if with_outputs:
        V = np.sqrt(u_b * u_b + v_b * v_b + w_b * w_b)
        mg = mass * P.G
        y[0] = q
        y[1] = fx_total / mg
        y[2] = -fz_a / mg
        y[3] = wV
        y[4] = x[11]
        y[5] = VA
        y[6] = V
        y[7] = beta
        y[8] = p
        y[9] = r
        y[10] = phi
        y[11] = uV
        y[12] = vV
        y[13] = x[10]
        y[14] = np.arctan2(vV, uV)
        y[15] = psi
        y[16] = theta
        y[17] = alpha
        y[18] = -np.arcsin(wV / V)
        y[19] = x[9]
        y[20] = fy_a / mg


rates.inline = True  # into every caller: a plant step calls it four times (see backend)


def dynamics(x, u, aircraft, outputs: bool = False):
    """State derivatives (and outputs) of the RCAM for a batch of aircraft.

    Parameters
    ----------
    x: array of shape (12, n), the states of table 2.4 (``signals.STATES``).
    u: array of shape (11, n), the inputs of table 2.5: surface and throttle
        positions [rad] then wind in FE and gusts in FB [m/s]
        (``signals.INPUTS``).
    aircraft: :class:`~rcam_bench.model.parameters.Aircraft` with n aircraft
        (or 1, broadcast over the batch).
    outputs: also return the 21 outputs of table 2.6.

    Returns
    -------
    xdot: array of shape (12, n).
    y: array of shape (21, n) (``signals.OUTPUTS``), only when ``outputs``.
    """
    return dynamics_split(x, u[:5], u[5:], aircraft, outputs=outputs)


def dynamics_split(x, controls, wind, aircraft, outputs: bool = False, out=None):
    """:func:`dynamics` with the controls (5, n) and winds (6, n) passed apart,
    and optionally writing the derivatives into ``out`` (12, n): the call of
    :func:`rates` on the default backend (:func:`rcam_bench.model.backend.use`)."""
    x = np.asarray(x, dtype=float)
    shape = x.shape[1:]
    xdot = np.empty((N_STATES,) + shape) if out is None else out
    y = np.empty((N_OUTPUTS,) + shape) if outputs else None
    c, w, prm = np.asarray(controls, dtype=float), np.asarray(wind, dtype=float), aircraft.packed
    if x.ndim == 2 and backend.default_backend() == "numba":
        n = x.shape[1]
        prm = aircraft.packed_for(n)
        y_out = np.empty((N_OUTPUTS, n)) if y is None else y
        backend.compiled("rates_columns")(x, np.broadcast_to(c, (5, n)), np.broadcast_to(w, (6, n)), prm, xdot,
                                          y_out, outputs)
    else:
        rates(x, c, w, prm, xdot, y, outputs)
    return (xdot, y) if outputs else xdot


@kernel
def rates_columns(x, c, w, prm, xdot, y, with_outputs):
    """:func:`rates` for every column (aircraft) of 2-D arrays: the compiled backend's batch call."""
    for a in range(x.shape[1]):
        rates(x[:, a], c[:, a], w[:, a], prm[:, a], xdot[:, a], y[:, a], with_outputs)


def check_finite(name: str, arr, names: tuple[str, ...]) -> None:
    """Raise :class:`StateError` naming the first non-finite entry of ``arr``.

    Parameters
    ----------
    name: what the array is ("initial state", ...).
    arr: array of shape (len(names), n).
    names: the signal names of its rows.
    """
    arr = np.asarray(arr, dtype=float)
    if arr.ndim != 2 or arr.shape[0] != len(names):
        raise StateError(f"{name}: expected an array of shape ({len(names)}, n), received shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        row, col = (int(v[0]) for v in np.nonzero(bad))
        raise StateError(
            f"{name}: '{names[row]}' of aircraft {col} is {arr[row, col]}; every value must be finite "
            "(start from a trim point, e.g. rcam_bench.trim(...).state)"
        )

