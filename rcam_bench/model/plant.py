"""The RCAM plant: aircraft, actuators and engines, integrated by RK4 over a batch.

The plant state is the 12 aircraft states of table 2.4 followed by the 5
actuator and engine positions (``PLANT_STATES``), laid out (17, n). The
actuators follow figures B.3-B.5: command = trim + increment, a
first-order lag whose rate is limited, integrated by a limited integrator
that holds the position inside table 2.3's limits. A failed engine leaves
its lag and decays as 1/(3.3 s + 1) towards 0.5 deg (eq. 2.54).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rcam_bench.errors import StateError
from rcam_bench.model import parameters as P
from rcam_bench.model.backend import clamp, kernel, prange, rk4_sum, select, stage, take_column
from rcam_bench.model.equations import check_finite, dynamics, rates
from rcam_bench.model.signals import CONTROLS, OUTPUTS, STATES, WINDS

PLANT_STATES = STATES + tuple(f"{c}_pos" for c in CONTROLS)
"""Aircraft states, then actuator/engine positions [rad]."""
N_AC = len(STATES)

PLANT_DT = 0.01
"""The plant's RK4 step in the evaluation; controller sample times and delays are multiples of it. [s]"""
_TAU_INV = np.array([1.0 / a.tau for a in P.ACTUATORS])
RATE_LIMITS = np.array([a.rate for a in P.ACTUATORS])
"""Rate limit of each actuator and engine, in CONTROLS order (table 2.3). [rad/s]"""
POSITION_MIN = np.array([a.min for a in P.ACTUATORS])
"""Lower position limit of each actuator and engine, in CONTROLS order (table 2.3). [rad]"""
POSITION_MAX = np.array([a.max for a in P.ACTUATORS])
"""Upper position limit of each actuator and engine, in CONTROLS order (table 2.3). [rad]"""
_RATE, _POS_MIN, _POS_MAX = RATE_LIMITS, POSITION_MIN, POSITION_MAX
# The same as plain floats, which the compiled kernels fold in as constants.
_TAU_INV_0, _TAU_INV_1, _TAU_INV_2, _TAU_INV_3, _TAU_INV_4 = (float(v) for v in _TAU_INV)
_RATE_0, _RATE_1, _RATE_2, _RATE_3, _RATE_4 = (float(v) for v in _RATE)
_MIN_0, _MIN_1, _MIN_2, _MIN_3, _MIN_4 = (float(v) for v in _POS_MIN)
_MAX_0, _MAX_1, _MAX_2, _MAX_3, _MAX_4 = (float(v) for v in _POS_MAX)
_FAIL_RATE = 1.0 / P.ENGINE_FAILURE_TAU
_FAIL_TH = P.ENGINE_FAILURE_THROTTLE

WindSource = Callable[[float, np.ndarray], np.ndarray]
"""``wind(t, X) -> array (6, n)`` of wind inputs for plant state X (17, n)."""


# --- kernels (one source, numpy and numba: see rcam_bench.model.backend) ------------

@kernel
def clipped_positions(X):
    """The five actuator and engine positions of plant state X held inside
    table 2.3's limits, as a tuple."""
    return (clamp(X[12], _MIN_0, _MAX_0), clamp(X[13], _MIN_1, _MAX_1), clamp(X[14], _MIN_2, _MAX_2),
            clamp(X[15], _MIN_3, _MAX_3), clamp(X[16], _MIN_4, _MAX_4))


@kernel
def limited_rate(lag, rate_limit, at_min, at_max):
    """Rate of an actuator (figures B.4, B.5): the lag's rate ``lag``, rate
    limited, and zero out of a position limit reached at the step's start
    (``at_min``/``at_max``)."""
    return clamp(lag, select(at_min, 0.0, -rate_limit), select(at_max, 0.0, rate_limit))


@kernel
def plant_rates(X, cmd, w, prm, fail1, fail2, lim, out):
    """Derivatives of the 17 plant states (aircraft, then actuators and
    engines) into ``out``. ``lim`` holds, per actuator, whether its position
    sat on its lower / upper limit at the step's start (10 entries)."""
    c = clipped_positions(X)
    rates(X, c, w, prm, out, out, False)
    out[12] = limited_rate((cmd[0] - X[12]) * _TAU_INV_0, _RATE_0, lim[0], lim[5])
    out[13] = limited_rate((cmd[1] - X[13]) * _TAU_INV_1, _RATE_1, lim[1], lim[6])
    out[14] = limited_rate((cmd[2] - X[14]) * _TAU_INV_2, _RATE_2, lim[2], lim[7])
    # A failed engine leaves its lag and decays towards 0.5 deg (eq. 2.54).
    out[15] = limited_rate(select(fail1, (_FAIL_TH - X[15]) * _FAIL_RATE, (cmd[3] - X[15]) * _TAU_INV_3), _RATE_3,
                           lim[3], lim[8])
    out[16] = limited_rate(select(fail2, (_FAIL_TH - X[16]) * _FAIL_RATE, (cmd[4] - X[16]) * _TAU_INV_4), _RATE_4,
                           lim[4], lim[9])


plant_rates.inline = True


@kernel
def rk4(X, cmd, w, prm, fail1, fail2, dt, work, out):
    """One classical fourth-order Runge-Kutta step of the plant into ``out``.

    Commands, failure flags and the wind are held over the step. The limited
    integrator of figure B.4 works at the step: a position that starts the
    step on a limit gets no rate out of it in any stage, and positions are
    held inside their limits after the step. ``work`` is scratch of 5 x 17
    rows.
    """
    lim = (X[12] <= _MIN_0, X[13] <= _MIN_1, X[14] <= _MIN_2, X[15] <= _MIN_3, X[16] <= _MIN_4,
           X[12] >= _MAX_0, X[13] >= _MAX_1, X[14] >= _MAX_2, X[15] >= _MAX_3, X[16] >= _MAX_4)
    k1, k2, k3, k4, Xs = work[0], work[1], work[2], work[3], work[4]
    h2 = 0.5 * dt
    plant_rates(X, cmd, w, prm, fail1, fail2, lim, k1)
    stage(Xs, X, h2, k1)
    plant_rates(Xs, cmd, w, prm, fail1, fail2, lim, k2)
    stage(Xs, X, h2, k2)
    plant_rates(Xs, cmd, w, prm, fail1, fail2, lim, k3)
    stage(Xs, X, dt, k3)
    plant_rates(Xs, cmd, w, prm, fail1, fail2, lim, k4)
    rk4_sum(out, X, k1, k2, k3, k4, dt / 6.0)
    c = clipped_positions(out)
    for i in range(5):
        out[12 + i] = c[i]


# --- the numpy face of the kernels ----------------------------------------------------

def clip_positions(pos):
    """Positions held inside table 2.3's limits, shape (5, n)."""
    return np.clip(pos, _POS_MIN[:, None], _POS_MAX[:, None])


def plant_derivatives(X, cmd, wind, aircraft, failed=None):
    """Derivative of the plant state (the kernel :func:`plant_rates`, with the
    limits taken at X).

    Parameters
    ----------
    X: plant state, array of shape (17, n) (``PLANT_STATES``).
    cmd: commanded positions, shape (5, n). [rad]
    wind: wind inputs, shape (6, n) (``signals.WINDS``). [m/s]
    aircraft: the batch's :class:`~rcam_bench.model.parameters.Aircraft`.
    failed: engine-failure flags, shape (2, n), or None.

    Returns
    -------
    Array of shape (17, n).
    """
    X = np.asarray(X, dtype=float)
    fail = np.zeros((2, X.shape[1]), bool) if failed is None else np.asarray(failed, bool)
    lim = tuple(X[12 + k] <= _POS_MIN[k] for k in range(5)) + tuple(X[12 + k] >= _POS_MAX[k] for k in range(5))
    out = np.empty_like(X)
    plant_rates(X, np.asarray(cmd, float), np.asarray(wind, float), aircraft.packed, fail[0], fail[1], lim, out)
    return out


def initial_plant_state(state, controls):
    """Plant state (17, n) from aircraft states (12, n) and actuator positions (5, n)."""
    state = P.real_array("initial state", state, None, StateError)
    controls = P.real_array("initial controls", controls, None, StateError)
    check_finite("initial state", state, STATES)
    check_finite("initial controls", controls, CONTROLS)
    if state.shape[1] != controls.shape[1]:
        raise StateError(f"initial state has {state.shape[1]} aircraft but controls have {controls.shape[1]}")
    return np.concatenate((state, clip_positions(controls)))


@kernel
def outputs_columns(states, winds, prm, y):
    """The outputs y (n, k, 21) of recorded histories ``states`` (n, k, 17) in
    ``winds`` (n, k or 1, 6), aircraft by aircraft (the compiled form of
    :func:`batch_outputs`, which hands it the (k, channels, n) records
    transposed; they are laid out aircraft by aircraft, so the samples are the
    inner loop)."""
    n, k, _ = states.shape
    per_sample = winds.shape[1] > 1
    for a in prange(n):
        xdot = np.empty(17)
        xa = np.empty(17)
        wa = np.empty(6)
        ya = np.empty(21)
        pa = np.empty(prm.shape[0])
        take_column(pa, prm, a)  # its own copy: a view of prm would update prm's shared reference count
        for i in range(k):
            for r in range(17):
                xa[r] = states[a, i, r]
            for r in range(6):
                wa[r] = winds[a, i, r] if per_sample else winds[a, 0, r]
            rates(xa, clipped_positions(xa), wa, pa, xdot, ya, True)
            for r in range(21):
                y[a, i, r] = ya[r]


outputs_columns.parallel = True


def batch_outputs(states, winds, aircraft, backend: str = "numpy"):
    """Outputs of table 2.6 for recorded histories in one vectorised call.

    Parameters
    ----------
    states: shape (k, 17, n); winds: shape (k, 6, n).
    backend: "numpy" or "numba".

    Returns
    -------
    Array of shape (k, 21, n).
    """
    k, _, n = states.shape
    if backend == "numba":
        from rcam_bench.model.backend import compiled, kernel_input, threads_for

        threads_for(k * n)
        # In the records' layout, aircraft by aircraft: the kernel reads and writes (n, k, channels), which
        # for records is C-contiguous whatever n and k (one compilation; the (k, channels, n) views are C-, F- or
        # neither-contiguous by n and k, and numba compiles each layout anew).
        y = np.empty((n, k, len(OUTPUTS)))
        # One wind held over the flight is a read-only broadcast: its first sample, as a kernel input.
        w = kernel_input(winds[:1].transpose(2, 0, 1)) if winds.strides[0] == 0 else winds.transpose(2, 0, 1)
        compiled("outputs_columns")(states.transpose(2, 0, 1), w, aircraft.packed_for(n), y)
        return y.transpose(1, 2, 0)
    x = states[:, :N_AC].transpose(1, 0, 2).reshape(N_AC, k * n)
    pos = clip_positions(states[:, N_AC:].transpose(1, 0, 2).reshape(len(CONTROLS), k * n))
    w = winds.transpose(1, 0, 2).reshape(len(WINDS), k * n)
    ac = aircraft if aircraft.n == 1 else aircraft.take(np.tile(np.arange(n), k))
    y = dynamics(x, np.concatenate((pos, w)), ac, outputs=True)[1]
    return y.reshape(len(OUTPUTS), k, n).transpose(1, 0, 2)

