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
from dataclasses import dataclass, field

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


def rk4_step(X, t, dt, cmd, wind, aircraft, failed=None):
    """One classical fourth-order Runge-Kutta step of the plant.

    Commands and failure flags are held over the step (zero-order hold);
    ``wind`` is either an array (6, n), held, or a :data:`WindSource`
    evaluated at each stage. The limited integrator of figure B.4 works at
    the step: a position that starts the step on a limit gets no rate out
    of it in any stage, and positions are clipped to their limits after
    the step.
    """
    w = wind if callable(wind) else (lambda t, X: wind)
    h2 = 0.5 * dt
    bounds = rate_bounds(X[N_AC:])
    k1 = plant_derivatives(X, cmd, w(t, X), aircraft, failed, bounds)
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


@dataclass
class OpenLoopResult:
    """Time histories of an open-loop simulation.

    Attributes
    ----------
    t: times, shape (k,). [s]
    states: plant states, shape (k, 17, n) (``PLANT_STATES``).
    commands: commanded positions (trim + increment), shape (k, 5, n). [rad]
    winds: wind inputs, shape (k, 6, n). [m/s]
    aircraft: the batch's parameters.
    failed: engine-failure flags, shape (k, 2, n).
    outputs: outputs of table 2.6, shape (k, 21, n) (computed on first use,
        in one vectorised call over all recorded times).
    """

    t: np.ndarray
    states: np.ndarray
    commands: np.ndarray
    winds: np.ndarray
    aircraft: P.Aircraft
    failed: np.ndarray
    _outputs: np.ndarray | None = field(default=None, repr=False)

    @property
    def outputs(self) -> np.ndarray:
        """Outputs of table 2.6, shape (k, 21, n), computed on first use."""
        if self._outputs is None:
            self._outputs = batch_outputs(self.states, self.winds, self.aircraft)
        return self._outputs

    def __getitem__(self, name: str) -> np.ndarray:
        """One channel by name, shape (k, n): a plant state, an output
        (``signals.OUTPUTS``), a command (``"dA_cmd"``...) or a wind."""
        if name in OUTPUTS:
            return self.outputs[:, OUTPUTS.index(name)]
        if name in PLANT_STATES:
            return self.states[:, PLANT_STATES.index(name)]
        if name.endswith("_cmd") and name[:-4] in CONTROLS:
            return self.commands[:, CONTROLS.index(name[:-4])]
        if name in WINDS:
            return self.winds[:, WINDS.index(name)]
        raise KeyError(f"unknown channel {name!r}; channels are {OUTPUTS + PLANT_STATES + WINDS}")

    @property
    def n(self) -> int:
        return self.states.shape[2]


def initial_plant_state(state, controls):
    """Plant state (17, n) from aircraft states (12, n) and actuator positions (5, n)."""
    state = np.asarray(state, dtype=float)
    controls = np.asarray(controls, dtype=float)
    check_finite("initial state", state, STATES)
    check_finite("initial controls", controls, CONTROLS)
    if state.shape[1] != controls.shape[1]:
        raise StateError(f"initial state has {state.shape[1]} aircraft but controls have {controls.shape[1]}")
    return np.concatenate((state, clip_positions(controls)))


def simulate(
    state,
    controls,
    aircraft: P.Aircraft,
    t_final: float,
    dt: float = 0.01,
    increments=None,
    wind=None,
    engine_failure_time=None,
    record_every: int = 1,
) -> OpenLoopResult:
    """Fly a batch open loop with given command histories.

    Parameters
    ----------
    state: initial aircraft states, shape (12, n).
    controls: trim controls, shape (5, n); the commands are these plus the
        increments, and the actuators start here. [rad]
    aircraft: parameters of the n aircraft.
    t_final: duration. [s]
    dt: RK4 step. [s]
    increments: None (hold trim), an array of shape (5, n) held throughout,
        an array of shape (steps, 5, n), one per step, or a callable
        ``increments(t) -> (5, n)``. [rad]
    wind: None (calm), an array of shape (6, n) held throughout, a
        :data:`WindSource` evaluated at every RK4 stage, or an environment
        (an object with ``wind(t, X)`` and ``advance(t, dt, X)``, such as
        :class:`rcam_bench.environment.Environment`) sampled once per step
        and held over it. [m/s]
    engine_failure_time: None or array of shape (2, n): time at which
        engine 1 / 2 of each aircraft fails (``inf`` for never). [s]
    record_every: record every this many steps.

    Returns
    -------
    :class:`OpenLoopResult`.
    """
    X = initial_plant_state(state, controls)
    trim = X[N_AC:].copy()
    n = X.shape[1]
    if aircraft.n not in (1, n):
        raise StateError(f"aircraft: expected parameters for {n} aircraft, received {aircraft.n}")
    if not (dt > 0 and np.isfinite(dt)):
        raise StateError(f"dt must be a positive step in seconds, received {dt}")
    steps = round(t_final / dt)
    wind = np.zeros((len(WINDS), n)) if wind is None else wind
    environment = wind if hasattr(wind, "advance") else None
    if environment is None and not callable(wind):
        wind = np.broadcast_to(np.asarray(wind, dtype=float), (len(WINDS), n))
        check_finite("wind", wind, WINDS)
    fail_t = None
    if engine_failure_time is not None:
        fail_t = np.broadcast_to(np.asarray(engine_failure_time, dtype=float), (2, n))
    get_increment = _increment_source(increments, steps, n)

    k = steps // record_every + 1
    t_rec = np.empty(k)
    states = np.empty((k, X.shape[0], n))
    commands = np.empty((k, len(CONTROLS), n))
    # A held wind or no failure is recorded once, as a broadcast view.
    varying = environment is not None or callable(wind)
    winds = np.empty((k, len(WINDS), n)) if varying else np.broadcast_to(wind, (k, len(WINDS), n))
    failed_rec = np.empty((k, 2, n), dtype=bool) if fail_t is not None else np.broadcast_to(False, (k, 2, n))
    j = 0
    for i in range(steps + 1):
        t = i * dt
        cmd = trim + get_increment(i, t)
        failed = None if fail_t is None else (t >= fail_t)
        w = environment.wind(t, X) if environment is not None else wind
        if i % record_every == 0:
            t_rec[j] = t
            states[j] = X
            commands[j] = cmd
            if varying:
                winds[j] = w if environment is not None else wind(t, X)
            if failed is not None:
                failed_rec[j] = failed
            j += 1
        if i == steps:
            break
        X_next = rk4_step(X, t, dt, cmd, w, aircraft, failed)
        if environment is not None:
            environment.advance(t, dt, X)
        X = X_next
    return OpenLoopResult(
        t=t_rec[:j],
        states=states[:j],
        commands=commands[:j],
        winds=winds[:j],
        aircraft=aircraft,
        failed=failed_rec[:j],
    )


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


def _increment_source(increments, steps, n):
    if increments is None:
        zero = np.zeros((len(CONTROLS), n))
        return lambda i, t: zero
    if callable(increments):

        def from_callable(i, t):
            inc = np.asarray(increments(t), dtype=float)
            if inc.shape != (len(CONTROLS), n):
                raise StateError(f"increments({t:g}): expected shape (5, {n}), received {inc.shape}")
            return inc

        return from_callable
    inc = np.asarray(increments, dtype=float)
    if inc.shape == (len(CONTROLS), n):
        check_finite("increments", inc, CONTROLS)
        return lambda i, t: inc
    if inc.shape == (steps + 1, len(CONTROLS), n) or inc.shape == (steps, len(CONTROLS), n):
        if not np.all(np.isfinite(inc)):
            raise StateError("increments: every value must be finite")
        last = inc.shape[0] - 1
        return lambda i, t: inc[min(i, last)]
    raise StateError(
        f"increments: expected shape (5, {n}) or ({steps}, 5, {n}) (one per step) or a callable, received {inc.shape}"
    )
