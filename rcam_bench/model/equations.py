"""The RCAM equations of motion (chapter 2 of the RCAM report), for a batch.

One pure function, :func:`evaluate`, computes the state derivatives and,
on request, the 21 outputs of table 2.6 for n aircraft at once. Trim,
linearisation, analysis and simulation all call it; nothing else in
rcam-bench holds physics.

Conventions (NOTES.md): FE x north, y east, z down; FB x nose, y right
wing, z down; FM (cg, aerodynamic centre and engine positions) x aft,
y right, z up. Arrays are laid out (signals, n) in the order of
:mod:`rcam_bench.model.signals`. The vectorised contract holds exactly:
``evaluate(x, u, ac)[0][:, i] == evaluate(x[:, [i]], u[:, [i]], ac.take(i))[0][:, 0]``.
"""

from __future__ import annotations

import numpy as np

from rcam_bench.errors import StateError
from rcam_bench.model import parameters as P
from rcam_bench.model.signals import INPUTS, OUTPUTS, STATES

N_STATES = len(STATES)
N_INPUTS = len(INPUTS)
N_OUTPUTS = len(OUTPUTS)

_HALF_RHO_S = 0.5 * P.RHO * P.S_WING
_CLT_ST_S = P.CL_ALPHA_TAIL * P.S_TAIL / P.S_WING
_KQ_LT = P.K_Q * P.L_TAIL
_ONE_MINUS_DEDA = 1.0 - P.DOWNWASH_GRADIENT
_DEDA_ALPHA0 = P.DOWNWASH_GRADIENT * P.ALPHA0
_CM_ALPHA = -P.CL_ALPHA_TAIL * P.S_TAIL * P.L_TAIL / (P.S_WING * P.CHORD)
_C_CM_Q = P.CHORD * (-4.03 * P.S_TAIL * P.L_TAIL**2 / (P.S_WING * P.CHORD**2))
_THRUST_PER_RAD = P.M_THRUST_SCALE * P.G
_CN_BETA_SLOPE = 180.0 / (15.0 * np.pi)
# Yaw moment of the engines about the FM origin per rad of throttle
# difference: -(y_eng1 T1 + y_eng2 T2) with y_eng1 = -y_eng2.
_YAW_PER_RAD = P.Y_ENGINE[1] * _THRUST_PER_RAD


def lift_coefficient_wing_body(alpha):
    """Wing-body lift coefficient CLwb (eq. 2.28 with NOTES.md's constant).

    Parameters
    ----------
    alpha: angle of attack, any shape. [rad]

    Returns
    -------
    CLwb, same shape. [-]
    """
    return _lift_drag(np.asarray(alpha, dtype=float))[0]


def drag_coefficient(alpha):
    """Drag coefficient CD (eq. 2.36), any shape. [-]"""
    return _lift_drag(np.asarray(alpha, dtype=float))[1]


def _lift_drag(alpha):
    """(CLwb, CD) of eqs. 2.28 and 2.36, sharing the linear lift term."""
    linear = P.CL_ALPHA_WB * (alpha - P.ALPHA0)
    dev = linear - P.CL0_DRAG
    CD = P.CD0 + P.K_DRAG * dev * dev
    stalled = alpha > P.ALPHA_STALL_BREAK
    if not stalled.any():
        return linear, CD
    a3, a2, a1, a0 = P.CL_STALL_CUBIC
    cubic = ((a3 * alpha + a2) * alpha + a1) * alpha + a0
    return np.where(stalled, cubic, linear), CD


def rotation_body_from_vertical(cph, sph, cth, sth, cps, sps):
    """R_BV of eq. 2.14 from the cosines and sines of phi, theta, psi
    (arrays of shape (n,)), as one array of shape (3, 3, n)."""
    R = np.empty((3, 3) + np.shape(cph))
    sph_sth, cph_sth = sph * sth, cph * sth
    np.multiply(cth, cps, out=R[0, 0])
    np.multiply(cth, sps, out=R[0, 1])
    np.negative(sth, out=R[0, 2])
    R[1, 0] = sph_sth * cps - cph * sps
    R[1, 1] = sph_sth * sps + cph * cps
    np.multiply(sph, cth, out=R[1, 2])
    R[2, 0] = cph_sth * cps + sph * sps
    R[2, 1] = cph_sth * sps - sph * cps
    np.multiply(cph, cth, out=R[2, 2])
    return R


def rotate(R, v):
    """R v for every aircraft: R of shape (3, 3, n), v of shape (3, n).

    Written out term by term, in a fixed order: einsum picks its kernel by
    the arrays' shapes and contiguity, and an aircraft alone (n = 1) came
    out different in the last bit from the same aircraft in a batch, which
    then grew through the flight.
    """
    return np.stack([R[i, 0] * v[0] + R[i, 1] * v[1] + R[i, 2] * v[2] for i in range(3)])


def rotate_back(R, v):
    """R^T v for every aircraft (the inverse of :func:`rotate` for a rotation)."""
    return np.stack([R[0, i] * v[0] + R[1, i] * v[1] + R[2, i] * v[2] for i in range(3)])


def air_velocity_body(v_body, R, wind):
    """Airspeed vector in FB: inertial velocity minus wind (eq. 2.26, NOTES.md).

    Parameters
    ----------
    v_body: inertial velocity in FB, shape (3, n). [m/s]
    R: R_BV, shape (3, 3, n).
    wind: [W_E, W_B], shape (6, n). [m/s]
    """
    return v_body - rotate(R, wind[:3]) - wind[3:]


def airspeed(x, wind):
    """Airspeed VA of aircraft states x (12, n) in wind (6, n), shape (n,). [m/s]"""
    euler = x[3:6]
    c, s = np.cos(euler), np.sin(euler)
    v = air_velocity_body(x[6:9], rotation_body_from_vertical(c[0], s[0], c[1], s[1], c[2], s[2]), wind)
    return np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def evaluate(x, u, aircraft, outputs: bool = False):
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
    return evaluate_split(x, u[:5], u[5:], aircraft, outputs=outputs)


def evaluate_split(x, controls, wind, aircraft, outputs: bool = False, out=None):
    """:func:`evaluate` with the controls (5, n) and winds (6, n) passed apart,
    and optionally writing the derivatives into ``out`` (12, n): the form
    the integrator calls every stage."""
    p, q, r, phi, theta, psi, u_b, v_b, w_b = x[:9]
    dA, dT, dR, TH1, TH2 = controls
    v_body = x[6:9]
    ac = aircraft
    shape = v_body.shape[1:]

    euler = x[3:6]
    cph, cth, cps = np.cos(euler)
    sph, sth, sps = np.sin(euler)
    R = rotation_body_from_vertical(cph, sph, cth, sth, cps, sps)
    v_air = air_velocity_body(v_body, R, wind)
    ua, va, wa = v_air
    uw2 = ua * ua + wa * wa
    VA = np.sqrt(uw2 + va * va)
    inv_va = 1.0 / VA
    alpha = np.arctan2(wa, ua)
    beta = np.arcsin(va * inv_va)
    qbar_s = _HALF_RHO_S * VA * VA

    # Aerodynamic coefficients (eqs. 2.27-2.38); alpha - eps = 0.75 alpha + 0.25 alpha0.
    alpha_eps = _ONE_MINUS_DEDA * alpha + _DEDA_ALPHA0
    q_va = q * inv_va
    CLwb, CD = _lift_drag(alpha)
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
    Cl = -1.4 * beta + c_va * (-11.0 * p + 5.0 * r) - 0.6 * dA + 0.22 * dR
    Cm = -0.59 + _CM_ALPHA * (alpha_eps + dT) + _C_CM_Q * q_va
    Cn = (1.0 - _CN_BETA_SLOPE * alpha) * beta + c_va * (1.7 * p - 11.5 * r) - 0.63 * dR
    qbar_sc = qbar_s * P.CHORD
    # Transfer to the cg: M_cg = M_ac + arm x F_A, with the arm cg -> ac in
    # FB [x_cg - x_ac, -y_cg, z_cg] (NOTES.md).
    # Thrust along xB (eqs. 2.47-2.49): arm cg -> engine i in FB is
    # [., y_eng_i - y_cg, z_cg - z_eng], moment [0, arm_z T_i, -arm_y T_i].
    ax, y_cg, z_cg = ac.x_cg - P.X_AC, ac.y_cg, ac.z_cg
    thrust = (TH1 + TH2) * _THRUST_PER_RAD
    fx_total = fx_a + thrust
    L = qbar_sc * Cl - y_cg * fz_a - z_cg * fy_a
    M = qbar_sc * Cm + z_cg * fx_a - ax * fz_a + (z_cg - P.Z_ENGINE) * thrust
    N = qbar_sc * Cn + ax * fy_a + y_cg * fx_total + _YAW_PER_RAD * (TH1 - TH2)

    xdot = np.empty((N_STATES,) + shape) if out is None else out
    # Force equations (eqs. 2.16-2.18): forces over mass, gravity (the
    # third column of R_BV times g), minus omega x V_B.
    inv_m = 1.0 / ac.mass
    xdot[6] = fx_total * inv_m - (q * w_b - r * v_b)
    xdot[7] = fy_a * inv_m - (r * u_b - p * w_b)
    xdot[8] = fz_a * inv_m - (p * v_b - q * u_b)
    xdot[6:9] += P.G * R[:, 2]

    # Moment equations (eq. 2.19), tensor [[Ix,0,-Ixz],[0,Iy,0],[-Ixz,0,Iz]].
    Ix, Iy, Iz, Ixz = ac.Ix, ac.Iy, ac.Iz, ac.Ixz
    hx = Ix * p - Ixz * r
    hy = Iy * q
    hz = Iz * r - Ixz * p
    ml = L - (q * hz - r * hy)
    mn = N - (p * hy - q * hx)
    i11, i13, i33 = ac.inv_xz
    xdot[0] = i11 * ml + i13 * mn
    xdot[1] = (M - (r * hx - p * hz)) / Iy
    xdot[2] = i13 * ml + i33 * mn

    # Euler angle rates (eqs. 2.23-2.24).
    sq_cr = sph * q + cph * r
    xdot[3] = p + sq_cr * (sth / cth)
    xdot[4] = cph * q - sph * r
    xdot[5] = sq_cr / cth

    # Position in FE (eq. 2.22): R_VB V_B with R_VB = R_BV^T.
    xdot[9:12] = rotate_back(R, v_body)
    if not outputs:
        return xdot

    uV, vV, wV = xdot[9:12]
    V = np.sqrt(u_b * u_b + v_b * v_b + w_b * w_b)
    mg = ac.mass * P.G
    y = np.empty((N_OUTPUTS,) + shape)
    y[0], y[1], y[2], y[3], y[4] = q, fx_total / mg, -fz_a / mg, wV, x[11]
    y[5], y[6], y[7], y[8], y[9], y[10] = VA, V, beta, p, r, phi
    y[11], y[12], y[13], y[14] = uV, vV, x[10], np.arctan2(vV, uV)
    y[15], y[16], y[17], y[18], y[19], y[20] = psi, theta, alpha, -np.arcsin(wV / V), x[9], fy_a / mg
    return xdot, y


def derivatives(x, u, aircraft):
    """State derivatives only: ``evaluate(x, u, aircraft)``. Shape (12, n)."""
    return evaluate(x, u, aircraft)


def outputs(x, u, aircraft):
    """The 21 outputs of table 2.6, array of shape (21, n)."""
    return evaluate(x, u, aircraft, outputs=True)[1]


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
