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
from rcam_bench.model.equations import check_finite, evaluate, evaluate_split
from rcam_bench.model.signals import CONTROLS, OUTPUTS, STATES, WINDS

PLANT_STATES = STATES + tuple(f"{c}_pos" for c in CONTROLS)
"""Aircraft states, then actuator/engine positions [rad]."""
N_AC = len(STATES)

_TAU_INV = np.array([1.0 / a.tau for a in P.ACTUATORS])[:, None]
_RATE = np.array([a.rate for a in P.ACTUATORS])[:, None]
_POS_MIN = np.array([a.min for a in P.ACTUATORS])[:, None]
_POS_MAX = np.array([a.max for a in P.ACTUATORS])[:, None]
_ENGINE_ROWS = slice(3, 5)

WindSource = Callable[[float, np.ndarray], np.ndarray]
"""``wind(t, X) -> array (6, n)`` of wind inputs for plant state X (17, n)."""


def rate_bounds(pos):
    """Rate bounds (lo, hi) of the limited integrator at positions ``pos`` (5, n):
    the rate limits, closed to zero on the side of a position limit reached."""
    lo = np.where(pos > _POS_MIN, -_RATE, 0.0)
    hi = np.where(pos < _POS_MAX, _RATE, 0.0)
    return lo, hi


def actuator_rates(pos, cmd, failed=None, bounds=None):
    """Rates of the actuator and engine positions (figures B.4, B.5).

    Parameters
    ----------
    pos: positions, array of shape (5, n). [rad]
    cmd: commanded positions (trim + increment), shape (5, n). [rad]
    failed: engine-failure flags, bool array of shape (2, n) for engines
        1 and 2, or None.
    bounds: :func:`rate_bounds` to use instead of those at ``pos`` (the
        integrator takes them once per step, at the step's start).

    Returns
    -------
    Rates, shape (5, n), inside the rate limits and zero where a position
    sits on a limit and the rate would push it further. [rad/s]
    """
    rate = (cmd - pos) * _TAU_INV
    if failed is not None and failed.any():
        decay = (P.ENGINE_FAILURE_THROTTLE - pos[_ENGINE_ROWS]) * (1.0 / P.ENGINE_FAILURE_TAU)
        rate[_ENGINE_ROWS] = np.where(failed, decay, rate[_ENGINE_ROWS])
    # Rate limiter, then the limited integrator: no rate out of a limit.
    lo, hi = rate_bounds(pos) if bounds is None else bounds
    return np.clip(rate, lo, hi, out=rate)


def clip_positions(pos):
    """Positions held inside table 2.3's limits, shape (5, n)."""
    return np.clip(pos, _POS_MIN, _POS_MAX)


def plant_derivatives(X, cmd, wind, aircraft, failed=None, bounds=None):
    """Derivative of the plant state.

    Parameters
    ----------
    X: plant state, array of shape (17, n) (``PLANT_STATES``).
    cmd: commanded positions, shape (5, n). [rad]
    wind: wind inputs, shape (6, n) (``signals.WINDS``). [m/s]
    aircraft: the batch's :class:`~rcam_bench.model.parameters.Aircraft`.
    failed: engine-failure flags, shape (2, n), or None.
    bounds: actuator rate bounds, see :func:`actuator_rates`.

    Returns
    -------
    Array of shape (17, n).
    """
    pos = X[N_AC:]
    out = np.empty_like(X)
    evaluate_split(X[:N_AC], clip_positions(pos), wind, aircraft, out=out[:N_AC])
    out[N_AC:] = actuator_rates(pos, cmd, failed, bounds)
    return out


def rk4_step(X, t, dt, cmd, wind, aircraft, failed=None, k1_aircraft=None):
    """One classical fourth-order Runge-Kutta step of the plant.

    Commands and failure flags are held over the step (zero-order hold);
    ``wind`` is either an array (6, n), held, or a :data:`WindSource`
    evaluated at each stage. The limited integrator of figure B.4 works at
    the step: a position that starts the step on a limit gets no rate out
    of it in any stage, and positions are clipped to their limits after
    the step. ``k1_aircraft`` is the aircraft part of the first stage when
    the caller has already evaluated it (with the same wind).
    """
    w = wind if callable(wind) else (lambda t, X: wind)
    h2 = 0.5 * dt
    bounds = rate_bounds(X[N_AC:])
    if k1_aircraft is None:
        k1 = plant_derivatives(X, cmd, w(t, X), aircraft, failed, bounds)
    else:
        k1 = np.empty_like(X)
        k1[:N_AC] = k1_aircraft
        k1[N_AC:] = actuator_rates(X[N_AC:], cmd, failed, bounds)
    Xs = X + h2 * k1
    k2 = plant_derivatives(Xs, cmd, w(t + h2, Xs), aircraft, failed, bounds)
    np.multiply(k2, h2, out=Xs)
    Xs += X
    k3 = plant_derivatives(Xs, cmd, w(t + h2, Xs), aircraft, failed, bounds)
    np.multiply(k3, dt, out=Xs)
    Xs += X
    k4 = plant_derivatives(Xs, cmd, w(t + dt, Xs), aircraft, failed, bounds)
    # X + dt/6 (k1 + 2 k2 + 2 k3 + k4), in place on the stage arrays.
    k2 += k3
    k2 *= 2.0
    k1 += k4
    k1 += k2
    k1 *= dt / 6.0
    k1 += X
    np.clip(k1[N_AC:], _POS_MIN, _POS_MAX, out=k1[N_AC:])
    return k1


def initial_plant_state(state, controls):
    """Plant state (17, n) from aircraft states (12, n) and actuator positions (5, n)."""
    state = np.asarray(state, dtype=float)
    controls = np.asarray(controls, dtype=float)
    check_finite("initial state", state, STATES)
    check_finite("initial controls", controls, CONTROLS)
    if state.shape[1] != controls.shape[1]:
        raise StateError(f"initial state has {state.shape[1]} aircraft but controls have {controls.shape[1]}")
    return np.concatenate((state, clip_positions(controls)))


def batch_outputs(states, winds, aircraft):
    """Outputs of table 2.6 for recorded histories in one vectorised call.

    Parameters
    ----------
    states: shape (k, 17, n); winds: shape (k, 6, n).

    Returns
    -------
    Array of shape (k, 21, n).
    """
    k, _, n = states.shape
    x = states[:, :N_AC].transpose(1, 0, 2).reshape(N_AC, k * n)
    pos = clip_positions(states[:, N_AC:].transpose(1, 0, 2).reshape(len(CONTROLS), k * n))
    w = winds.transpose(1, 0, 2).reshape(len(WINDS), k * n)
    ac = aircraft if aircraft.n == 1 else aircraft.take(np.tile(np.arange(n), k))
    y = evaluate(x, np.concatenate((pos, w)), ac, outputs=True)[1]
    return y.reshape(len(OUTPUTS), k, n).transpose(1, 0, 2)
