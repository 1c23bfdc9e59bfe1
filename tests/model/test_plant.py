"""The plant in time: RK4 against scipy, steady states, symmetry, actuators, energy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rcam_bench.errors import StateError
from rcam_bench.evaluation.simulator import simulate
from rcam_bench.model import parameters as P
from rcam_bench.model.equations import dynamics
from rcam_bench.model.plant import PLANT_STATES, plant_derivatives
from rcam_bench.model.signals import CONTROLS
from rcam_bench.model.trim import trim

DEG = P.DEG


def fly(point, t_final, **kw):
    return simulate(point.state, point.controls, point.aircraft, t_final, wind=point.wind, **kw)


def doublet(n, amplitude=(0.5 * DEG, 0.5 * DEG, 0.5 * DEG, 0.0, 0.0)):
    amp = np.asarray(amplitude)[:, None]

    def increments(t):
        s = 1.0 if 2.0 <= t < 4.0 else -1.0 if 4.0 <= t < 6.0 else 0.0
        return np.broadcast_to(amp * s, (5, n)).copy()

    return increments


@pytest.mark.slow
def test_trimmed_aircraft_stays_in_trim_for_300_s(nominal):
    res = fly(nominal, 300.0, record_every=100)
    h = -res["z_e"][:, 0]
    assert np.abs(h - 1000.0).max() < 1.0
    assert np.abs(res["VA"][:, 0] - 70.0).max() < 0.05


@pytest.mark.slow
def test_trimmed_climb_keeps_its_flight_path_angle():
    climb = trim(75.0, 3.0 * DEG, mass=140000.0, xcg=0.27)
    res = fly(climb, 120.0, record_every=50)
    assert np.abs(res["gamma"][:, 0] - 3.0 * DEG).max() < 0.01 * DEG
    climbed = -res["z_e"][-1, 0] - 1000.0
    assert climbed == pytest.approx(120.0 * 75.0 * np.sin(3.0 * DEG), rel=1e-3)


@pytest.mark.slow
def test_wind_trimmed_aircraft_keeps_its_ground_track():
    point = trim(80.0, 0.0, track=30.0 * DEG, wind_e=(-10.61, -10.61, 0.0))
    res = fly(point, 60.0, record_every=50)
    x, y = res["x_e"][:, 0], res["y_e"][:, 0]
    cross_track = -x * np.sin(30.0 * DEG) + y * np.cos(30.0 * DEG)
    assert np.abs(cross_track).max() < 0.01
    assert np.abs(res["chi"][:, 0] - 30.0 * DEG).max() < 1e-5
    assert point.crab_angle[0] != pytest.approx(0.0, abs=1 * DEG)


@pytest.mark.slow
def test_coordinated_turn_flies_a_circle():
    rate = 3.0 * DEG
    point = trim(80.0, 0.0, turn_rate=rate)
    res = fly(point, 60.0, record_every=10)
    x, y = res["x_e"][:, 0], res["y_e"][:, 0]
    radius = point.ground_speed[0] / rate
    centre = np.array([0.0, radius])  # right turn from north: centre to the east
    dist = np.hypot(x - centre[0], y - centre[1])
    assert np.abs(dist - radius).max() < 1.0
    assert np.abs(-res["z_e"][:, 0] - 1000.0).max() < 0.5


def test_batch_equals_single_aircraft_runs():
    masses = np.array([100000.0, 150000.0, 120000.0, 135000.0])
    xcg = np.array([0.15, 0.31, 0.23, 0.2])
    zcg = np.array([0.0, 0.21, 0.1, 0.05])
    ycg = np.array([0.0, 0.0, 0.02, -0.01])
    batch = trim(np.array([70.0, 80.0, 90.0, 75.0]), 0.0, mass=masses, xcg=xcg, ycg=ycg, zcg=zcg)
    fail = np.array([[np.inf, 5.0, np.inf, np.inf], [np.inf, np.inf, np.inf, 8.0]])
    # 10 s: the doublet (2-6 s) and both engine failures (5 and 8 s) are in it.
    res = fly(batch, 10.0, increments=doublet(4), engine_failure_time=fail)
    for i in range(4):
        single = batch.take(i)
        one = fly(single, 10.0, increments=doublet(1), engine_failure_time=fail[:, [i]])
        np.testing.assert_allclose(res.states[:, :, i], one.states[:, :, 0], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(res.outputs[:, :, i], one.outputs[:, :, 0], rtol=1e-12, atol=1e-9)


def test_vectorised_contract_of_the_equations():
    rng = np.random.default_rng(7)
    point = trim(np.linspace(60, 95, 6), 0.0, mass=np.linspace(100000.0, 150000.0, 6))
    x = point.state + rng.normal(scale=0.05, size=point.state.shape)
    u = np.concatenate((point.controls, rng.normal(scale=3.0, size=(6, 6))))
    xdot, y = dynamics(x, u, point.aircraft, outputs=True)
    for i in range(6):
        xi, yi = dynamics(x[:, [i]], u[:, [i]], point.aircraft.take(i), outputs=True)
        # Equal to round-off (einsum may sum in another order for other sizes).
        np.testing.assert_allclose(xdot[:, i], xi[:, 0], rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(y[:, i], yi[:, 0], rtol=1e-13, atol=1e-15)


_DOP853 = {}
_SWITCHES = (2.0, 4.0, 6.0)
"""Where doublet() steps."""


def _dop853(nominal, x0: bytes, t_eval: bytes):
    """The DOP853 solution of the doublet of test_rk4_matches_solve_ivp, solved once for both backends'
    RK4 (the same initial state and times), on the numpy reference backend, as (success, y (17, k)).

    It is solved piece by piece between the doublet's steps, each piece's
    increment constant: no step of the solver straddles a discontinuity, so it
    needs no cap on its step (1.7 thousand calls of the derivatives, where one
    solve capped at 0.05 s across the steps made 19.7 thousand, 3-5 s)."""
    from rcam_bench.model import backend

    if (x0, t_eval) in _DOP853:
        return _DOP853[x0, t_eval]
    inc, t = doublet(1), np.frombuffer(t_eval)
    ends = [int(np.argmin(np.abs(t - s))) for s in _SWITCHES] + [len(t) - 1]
    assert np.allclose(t[ends[:-1]], _SWITCHES, rtol=0.0, atol=1e-9), "the records hold the doublet's steps"
    x, ys, ok, lo = np.frombuffer(x0), [np.frombuffer(x0)[:, None]], True, 0
    with backend.use("numpy"):
        for hi in ends:
            held = nominal.controls + inc(0.5 * (t[lo] + t[hi]))  # the increment over the piece

            def f(_, X, held=held):
                return plant_derivatives(X[:, None], held, nominal.wind, nominal.aircraft)[:, 0]

            piece = solve_ivp(f, (t[lo], t[hi]), x, method="DOP853", rtol=1e-11, atol=1e-11, t_eval=t[lo + 1:hi + 1])
            ok &= piece.success
            ys.append(piece.y)
            x, lo = piece.y[:, -1], hi
    _DOP853[x0, t_eval] = ok, np.concatenate(ys, axis=1)
    return _DOP853[x0, t_eval]


def test_rk4_matches_solve_ivp(nominal):
    """60 s after an aileron/rudder/tailplane doublet small enough to keep
    every actuator inside its rate limit (the lag of a 0.5 deg step peaks
    at 3.3 deg/s): RK4 at 0.01 s against DOP853 at rtol 1e-11."""
    inc = doublet(1)
    res = fly(nominal, 60.0, increments=inc)
    rates = np.abs(np.diff(res.states[:, len(PLANT_STATES) - 5 :, 0], axis=0)) / 0.01
    limits = np.array([a.rate for a in P.ACTUATORS])
    assert (rates.max(axis=0) < 0.5 * limits).all()
    success, ref = _dop853(nominal, res.states[0, :, 0].tobytes(), res.t.tobytes())
    assert success and ref.shape == res.states[:, :, 0].T.shape
    for j, name in enumerate(PLANT_STATES):
        scale = max(np.ptp(ref[j]), 1e-3 if j < 9 else 1.0)
        err = np.abs(res.states[:, j, 0] - ref[j]).max() / scale
        assert err < 1e-4, (name, err)


def test_symmetric_input_produces_no_lateral_motion(nominal):
    inc = doublet(1, amplitude=(0.0, 1.0 * DEG, 0.0, 0.5 * DEG, 0.5 * DEG))
    res = fly(nominal, 20.0, increments=inc, record_every=10)  # the doublet is 2-6 s; a coupling shows at once
    assert np.ptp(res["theta"]) > 0.5 * DEG  # something happened
    for name in ("p", "r", "phi", "psi", "v_b", "y_e", "beta", "ny", "chi"):
        assert np.abs(res[name]).max() < 1e-12, name


def test_failed_left_engine_yaws_the_nose_left(nominal):
    fail = np.array([[5.0], [np.inf]])
    res = fly(nominal, 30.0, engine_failure_time=fail, record_every=10)
    after = res.t > 6.0
    assert (res["r"][after, 0] < 0).all()
    assert res["psi"][-1, 0] < -5 * DEG
    th1 = res["TH1_pos"][:, 0]
    # Decay to 0.5 deg with the 3.3 s lag of eq. 2.54.
    k = np.searchsorted(res.t, 5.0 + 3.3)
    expected = P.ENGINE_FAILURE_THROTTLE + (nominal.controls[3, 0] - P.ENGINE_FAILURE_THROTTLE) * np.exp(-1.0)
    assert th1[k] == pytest.approx(expected, rel=1e-3)
    assert th1[-1] == pytest.approx(P.ENGINE_FAILURE_THROTTLE, abs=0.01 * DEG)
    assert res["TH2_pos"][-1, 0] == pytest.approx(nominal.controls[4, 0])


def _span():
    return np.array([a.max - a.min for a in P.ACTUATORS])


def test_actuators_never_exceed_position_or_rate_limits(nominal):
    rng = np.random.default_rng(3)
    n = 8
    batch = trim(np.full(n, 80.0), 0.0)
    steps = 2000
    # Square waves far past every limit, random amplitude, period and phase per
    # surface and aircraft: each actuator slews at its rate limit into its
    # position limits and back. Such commands tumble the airframe (its states
    # overflow, which is why numpy's warnings are silenced here); the actuator
    # rows depend only on the commands and must stay exact regardless.
    t = np.arange(steps + 1)[:, None, None] * 0.01
    amp = rng.uniform(1.0, 3.0, size=(1, 5, n)) * (_span()[None, :, None])
    full_slew = np.array([(a.max - a.min) / a.rate for a in P.ACTUATORS])[None, :, None]
    period = rng.uniform(2.2, 3.0, size=(1, 5, n)) * full_slew
    phase = rng.uniform(0, 1, size=(1, 5, n))
    increments = amp * np.sign(np.sin(2 * np.pi * (t / period + phase)))
    with np.errstate(all="ignore"):
        res = fly(batch, steps * 0.01, increments=increments)
    pos = res.states[:, len(PLANT_STATES) - 5 :]
    assert np.isfinite(pos).all()
    for j, a in enumerate(P.ACTUATORS):
        assert pos[:, j].min() >= a.min - 1e-12 and pos[:, j].max() <= a.max + 1e-12, a.name
        rate = np.abs(np.diff(pos[:, j], axis=0)) / 0.01
        assert rate.max() <= a.rate * (1 + 1e-9), a.name
        # The commands were wild enough to reach both the rate and a position limit.
        assert rate.max() > 0.99 * a.rate and (np.isclose(pos[:, j], a.min).any() or np.isclose(pos[:, j], a.max).any())


def test_actuator_lag_time_constants(nominal):
    """A small step through each first-order lag reaches 63 % after tau."""
    for j, a in enumerate(P.ACTUATORS):
        step = 0.01 * a.rate * a.tau  # small enough that the rate limit stays idle
        inc = np.zeros((5, 1))
        inc[j] = step
        res = fly(nominal, a.tau, increments=inc)
        moved = res.states[-1, len(PLANT_STATES) - 5 + j, 0] - nominal.controls[j, 0]
        assert moved == pytest.approx(step * (1 - np.exp(-1.0)), rel=1e-6), a.name


def test_energy_balance(nominal):
    """d/dt (m V^2 / 2 + m g h) equals the power of the aerodynamic and
    thrust forces, m g (nx u + ny v - nz w), through a manoeuvre."""
    res = fly(nominal, 30.0, increments=doublet(1, amplitude=(2 * DEG, 2 * DEG, 2 * DEG, 1 * DEG, 0)))
    m = nominal.aircraft.mass[0]
    V, h = res["V"][:, 0], -res["z_e"][:, 0]
    energy = 0.5 * m * V**2 + m * P.G * h
    power = m * P.G * (res["nx"] * res["u_b"] + res["ny"] * res["v_b"] - res["nz"] * res["w_b"])[:, 0]
    from scipy.integrate import cumulative_trapezoid

    work = cumulative_trapezoid(power, res.t, initial=0.0)
    assert np.ptp(energy) > 1e6
    assert np.abs(energy - energy[0] - work).max() < 1e-5 * (0.5 * m * 70.0**2)


def test_nan_in_a_state_is_rejected(nominal):
    state = nominal.state.copy()
    state[4, 0] = np.nan
    with pytest.raises(StateError, match=r"initial state: 'theta' of aircraft 0 is nan; every value must be finite"):
        simulate(state, nominal.controls, nominal.aircraft, 1.0)


def test_wrong_shapes_are_rejected(nominal):
    with pytest.raises(StateError, match=r"initial state: expected an array of shape \(12, n\), received shape \(11, 1\)"):
        simulate(nominal.state[:11], nominal.controls, nominal.aircraft, 1.0)
    with pytest.raises(StateError, match=r"increments: expected shape \(5, 1\)"):
        simulate(nominal.state, nominal.controls, nominal.aircraft, 1.0, increments=np.zeros(5))
    with pytest.raises(StateError, match=r"dt must be a positive step"):
        simulate(nominal.state, nominal.controls, nominal.aircraft, 1.0, dt=0.0)


def test_channels_by_name(nominal):
    res = fly(nominal, 0.1)
    assert res["VA"].shape == (11, 1)
    assert res["dT_cmd"][0, 0] == pytest.approx(nominal.controls[1, 0])
    with pytest.raises(KeyError, match="unknown channel 'VAA'"):
        res["VAA"]
    assert set(CONTROLS) <= {c.removesuffix("_pos") for c in PLANT_STATES}
