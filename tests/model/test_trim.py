"""Trim against table C.1 and against the physics of the equilibrium."""

from __future__ import annotations

import re

import numpy as np
import pytest

from rcam_bench.errors import ParameterError, TrimInfeasibleError
from rcam_bench.model import parameters as P
from rcam_bench.model.equations import dynamics
from rcam_bench.model.trim import stall_speed, trim

DEG = P.DEG


def test_nominal_trim_matches_table_c1(nominal, table_c1):
    ctrl = table_c1["controls_deg"]
    got = dict(zip(("dA", "dT", "dR", "TH1", "TH2"), np.degrees(nominal.controls[:, 0])))
    for name in ("dA", "dT", "dR", "TH1", "TH2"):
        assert got[name] == pytest.approx(ctrl[name], abs=0.02), name
    flight = table_c1["flight"]
    assert np.degrees(nominal.output("alpha")[0]) == pytest.approx(flight["alpha_deg"], abs=0.02)
    assert np.degrees(nominal.output("theta")[0]) == pytest.approx(flight["theta_deg"], abs=0.02)
    assert nominal.output("VA")[0] == pytest.approx(flight["VA_m_s"], abs=1e-9)
    assert nominal.output("V")[0] == pytest.approx(flight["V_m_s"], abs=1e-9)
    assert -nominal.output("z")[0] == pytest.approx(flight["h_m"])


def _accelerations(point):
    u = np.concatenate((point.controls, point.wind))
    return dynamics(point.state, u, point.aircraft)


def test_trim_is_an_equilibrium(nominal):
    xdot = _accelerations(nominal)
    assert np.abs(xdot[:9]).max() < 1e-10
    assert nominal.residual.max() < 1e-10


def test_climb_trim_has_requested_gamma_and_more_thrust(nominal):
    climb = trim(70.0, 3.0 * DEG)
    assert np.degrees(climb.output("gamma")[0]) == pytest.approx(3.0, abs=1e-9)
    # The extra thrust lifts the weight component: dT_total = W sin(gamma) / (m120 g)
    # plus the small change of drag with alpha.
    extra = (climb.controls[3:5].sum() - nominal.controls[3:5].sum()) * P.M_THRUST_SCALE * P.G
    assert extra == pytest.approx(120000.0 * P.G * np.sin(3.0 * DEG), rel=0.05)


def test_wind_trim_is_exact_wind_triangle():
    """15 m/s from 045 deg on a northbound 6 deg descent: ground speed and
    crab follow from |V e - W| = VA exactly, not from B.2's small angles."""
    wind = np.array([-10.61, -10.61, 0.0])
    point = trim(80.0, -6.0 * DEG, track=0.0, wind_e=wind)
    V = point.ground_speed[0]
    e = np.array([np.cos(-6 * DEG), 0.0, np.sin(6 * DEG)])
    assert np.linalg.norm(V * e - wind) == pytest.approx(80.0, rel=1e-12)
    assert point.output("VA")[0] == pytest.approx(80.0, rel=1e-12)
    assert point.output("chi")[0] == pytest.approx(0.0, abs=1e-12)
    assert point.output("gamma")[0] == pytest.approx(-6.0 * DEG, abs=1e-12)
    # Wind from the right-front: the nose points into it (right of track).
    assert point.crab_angle[0] < 0 and point.state[5, 0] > 0
    assert np.abs(_accelerations(point)[:9]).max() < 1e-9


@pytest.mark.parametrize("track_deg, same_as", [(370.0, 10.0), (-190.0, 170.0), (1e308, None)])
def test_a_track_beyond_half_a_turn_trims_as_its_angle_inside(track_deg, same_as):
    """A track is an angle: 370 deg is 10 deg (crab, ground speed and the equations' residual alike). A
    track of 1e308 deg had been trimmed on sines of an argument with no digits left below 2 pi: a crab
    angle of 84 deg in calm air."""
    wind = np.array([-10.61, -10.61, 0.0])
    point = trim(80.0, -6.0 * DEG, track=track_deg * DEG, wind_e=wind)
    assert np.abs(_accelerations(point)[:9]).max() < 1e-9
    assert -np.pi <= point.state[5, 0] <= np.pi
    if same_as is not None:
        inside = trim(80.0, -6.0 * DEG, track=same_as * DEG, wind_e=wind)
        assert point.crab_angle[0] == pytest.approx(inside.crab_angle[0], abs=1e-12)
        assert point.ground_speed[0] == pytest.approx(inside.ground_speed[0], rel=1e-12)
        assert point.output("chi")[0] == pytest.approx(inside.output("chi")[0], abs=1e-12)
    calm = trim(80.0, 0.0, track=track_deg * DEG)
    assert calm.crab_angle[0] == pytest.approx(0.0, abs=1e-12)


def test_wind_trim_with_vertical_wind_flies_steeper_in_the_air():
    up = trim(70.0, 0.0, wind_e=(0.0, 0.0, -2.0))  # 2 m/s updraft
    assert up.output("gamma")[0] == pytest.approx(0.0, abs=1e-12)
    assert np.sin(up.gamma_air[0]) == pytest.approx(-2.0 / 70.0, rel=1e-9)


def test_coordinated_turn_trim():
    rate = 3.0 * DEG
    turn = trim(80.0, 0.0, turn_rate=rate)
    phi = turn.state[3, 0]
    # Zero sideslip, steady: bank close to the point-mass value atan(V omega / g).
    assert turn.output("beta")[0] == pytest.approx(0.0, abs=1e-12)
    assert np.degrees(phi) == pytest.approx(np.degrees(np.arctan(80.0 * rate / P.G)), abs=1.5)
    # Euler rates: phi and theta steady, psi at the turn rate.
    xdot = _accelerations(turn)
    assert xdot[3, 0] == pytest.approx(0.0, abs=1e-10)
    assert xdot[4, 0] == pytest.approx(0.0, abs=1e-10)
    assert xdot[5, 0] == pytest.approx(rate, rel=1e-9)
    assert np.abs(xdot[:3]).max() < 1e-10 and np.abs(xdot[6:9]).max() < 1e-9


def test_turns_are_mirror_images():
    right = trim(80.0, 0.0, turn_rate=3.0 * DEG)
    left = trim(80.0, 0.0, turn_rate=-3.0 * DEG)
    assert left.state[3, 0] == pytest.approx(-right.state[3, 0], abs=1e-10)
    assert left.controls[0, 0] == pytest.approx(-right.controls[0, 0], abs=1e-10)
    assert left.controls[2, 0] == pytest.approx(-right.controls[2, 0], abs=1e-10)
    assert left.controls[1, 0] == pytest.approx(right.controls[1, 0], abs=1e-10)


@pytest.mark.parametrize("lateral", ["zero_sideslip", "zero_bank"])
def test_engine_out_trim(lateral):
    point = trim(80.0, 0.0, failed_engine=1, lateral=lateral)
    assert point.controls[3, 0] == pytest.approx(P.ENGINE_FAILURE_THROTTLE)
    # The live right engine yaws the nose left: the rudder pushes it right (dR < 0).
    assert point.controls[2, 0] < -5 * DEG
    if lateral == "zero_sideslip":
        assert point.output("beta")[0] == pytest.approx(0.0, abs=1e-12)
        assert point.state[3, 0] > 0  # bank towards the live engine
    else:
        assert point.state[3, 0] == pytest.approx(0.0, abs=1e-12)
    assert np.abs(_accelerations(point)[:9]).max() < 1e-9


def test_engine_out_mirror():
    one = trim(80.0, 0.0, failed_engine=1)
    two = trim(80.0, 0.0, failed_engine=2)
    assert two.controls[2, 0] == pytest.approx(-one.controls[2, 0], abs=1e-10)
    assert two.controls[4, 0] == pytest.approx(one.controls[3, 0])
    assert two.controls[3, 0] == pytest.approx(one.controls[4, 0], abs=1e-10)


def test_batch_trim_equals_single_trims():
    masses = np.array([100000.0, 120000.0, 150000.0])
    xcg = np.array([0.15, 0.23, 0.31])
    batch = trim(np.array([60.0, 75.0, 90.0]), np.array([0.0, 2.0, -3.0]) * DEG, mass=masses, xcg=xcg)
    for i in range(3):
        single = trim(batch.output("VA")[i], batch.output("gamma")[i], mass=masses[i], xcg=xcg[i])
        np.testing.assert_allclose(batch.controls[:, i], single.controls[:, 0], atol=1e-10)
        np.testing.assert_allclose(batch.state[:, i], single.state[:, 0], atol=1e-8)


def test_forward_cg_needs_more_nose_up_tailplane():
    fwd = trim(70.0, 0.0, xcg=0.15)
    aft = trim(70.0, 0.0, xcg=0.31)
    assert fwd.controls[1, 0] < aft.controls[1, 0]


def test_stall_speed_is_where_the_lift_curve_runs_out():
    """CLmax is the peak of the model's own wing-body lift curve (eq. 2.28, figure 2.8: 2.75 at 18 deg,
    found here by a bounded search), and the stall speed is where level trim stops being possible: just
    above it trims, just below it is refused for its lift."""
    import scipy.optimize

    from rcam_bench.model.equations import lift_coefficient_wing_body

    peak = scipy.optimize.minimize_scalar(lambda a: -float(lift_coefficient_wing_body(a)), bounds=(0.0, 0.5),
                                          method="bounded", options={"xatol": 1e-9})
    assert -peak.fun == pytest.approx(P.CL_MAX, rel=1e-3) and np.degrees(peak.x) == pytest.approx(18.0, abs=0.1)
    vs = stall_speed(120000.0)
    assert vs == pytest.approx(51.8, abs=0.05)  # sqrt(2 m g / (rho S CLmax)), here as a number
    assert trim(1.01 * vs, 0.0).residual < 1e-8
    with pytest.raises(TrimInfeasibleError) as err:
        trim(0.99 * vs, 0.0)
    assert err.value.limits == ("CLmax",)


# --- bad input -------------------------------------------------------------

def test_below_stall_speed_names_the_lift_limit():
    with pytest.raises(TrimInfeasibleError, match=r"lift limit: VA 40.0 m/s needs CL 4.62 > CLmax 2.75") as err:
        trim(40.0, 0.0)
    assert err.value.limits == ("CLmax",)


def test_steep_climb_names_the_thrust_limit():
    with pytest.raises(TrimInfeasibleError, match=r"thrust limit: needs TH1 .* > max 10.0 deg") as err:
        trim(70.0, 20.0 * DEG)
    assert "TH1 max" in err.value.limits


def test_an_airspeed_no_flight_path_can_hold_is_refused_before_the_solve():
    """The bound is where the least drag (CD0) equals full thrust plus the
    whole weight (a vertical dive): above it no trim exists; below it the
    solver runs and names what limits it (here, at 250 m/s, the throttle)."""
    mass = 120000.0
    with pytest.raises(TrimInfeasibleError, match=r"VA 300 m/s is beyond what full thrust holds on any flight "
                                                  r"path \(at most (\d+) m/s") as err:
        trim(300.0, 0.0, mass=mass)
    bound = float(re.search(r"at most (\d+) m/s", str(err.value)).group(1))
    full = 2 * 10.0 * DEG * P.THRUST_PER_RAD
    drag = 0.5 * P.RHO * bound**2 * P.S_WING * P.CD0
    assert abs(drag - (full + mass * P.G)) < 0.01 * (full + mass * P.G)  # to the bound's rounding to 1 m/s
    assert err.value.limits == ("TH1 max", "TH2 max")
    with pytest.raises(TrimInfeasibleError, match=r"thrust limit: needs TH1 .* > max 10.0 deg"):
        trim(0.9 * bound, 0.0, mass=mass)


def test_steep_descent_names_the_idle_limit():
    with pytest.raises(TrimInfeasibleError, match=r"idle thrust limit: needs TH1 .* < min 0.5 deg"):
        trim(80.0, -10.0 * DEG)


def test_slow_engine_out_names_the_rudder_limit():
    with pytest.raises(TrimInfeasibleError, match=r"dR limit: needs dR -4\d\.\d\d deg < min -30.0 deg"):
        trim(55.0, 0.0, failed_engine=1)


def test_wind_stronger_than_airspeed():
    with pytest.raises(TrimInfeasibleError, match=r"wind 30 m/s is too strong for VA 20 m/s"):
        trim(20.0, 0.0, wind_e=(-30.0, 0.0, 0.0))


def test_negative_mass_is_rejected():
    with pytest.raises(ParameterError, match=r"mass of aircraft 0 is -5 kg: it must be positive"):
        trim(70.0, 0.0, mass=-5.0)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"xcg": 0.40}, r"xcg of aircraft 0 is 0.400 c, outside table 2.1's range 0.150 to 0.310 c"),
        ({"ycg": -0.05}, r"ycg of aircraft 0 is -0.050 c, outside table 2.1's range -0.030 to 0.030 c"),
        ({"zcg": 0.3}, r"zcg of aircraft 0 is 0.300 c, outside table 2.1's range 0.000 to 0.210 c"),
        ({"mass": 90000.0}, r"mass of aircraft 0 is 90000 kg, outside table 2.1's range 100000 to 150000 kg"),
    ],
)
def test_out_of_range_parameters_are_rejected(kwargs, message):
    with pytest.raises(ParameterError, match=message):
        trim(70.0, 0.0, **kwargs)


def test_bad_request_values():
    with pytest.raises(ParameterError, match="VA of aircraft 0 is -70 m/s; give a positive airspeed"):
        trim(-70.0, 0.0)
    # A batch's message names its first aircraft at fault and that value, not the whole array.
    with pytest.raises(ParameterError, match=r"trim: VA of aircraft 2 is 0 m/s; give a positive airspeed$"):
        trim(np.array([70.0, 80.0, 0.0, -1.0]), 0.0)
    with pytest.raises(ParameterError, match=r"gamma of aircraft 1 is nan; it must be finite$"):
        trim(70.0, np.array([0.0, np.nan]))
    with pytest.raises(ParameterError, match=r"wind_e of aircraft 0 is \[inf, 0.0, 0.0\] m/s; it must be finite$"):
        trim(70.0, 0.0, wind_e=(np.inf, 0.0, 0.0))
    with pytest.raises(ParameterError, match="failed_engine of aircraft 0 is 3; it must be 0 \\(none\\), 1 or 2"):
        trim(70.0, 0.0, failed_engine=3)
    with pytest.raises(ParameterError, match="lateral: expected one of"):
        trim(70.0, 0.0, lateral="zero_yaw")


@pytest.mark.parametrize("kwargs, message", [
    # Complex had flown with its imaginary part dropped (a warning only), text been parsed, None taken as NaN.
    ({"VA": np.array([70 + 1j, 80.0])}, r"trim: VA: expected a real number or an array of real numbers, one per "
                                        r"aircraft; received an array of complex128, shape \(2,\)$"),
    ({"VA": None}, r"trim: VA: .*; received None \(object\)$"),
    ({"VA": "70"}, r"trim: VA: .*; received '70' \(<U2\)$"),
    ({"VA": np.full((2, 2), 70.0)}, r"trim: VA: .*; received an array of float64, shape \(2, 2\)$"),
    ({"VA": [70.0, [80.0, 1.0]]}, r"trim: VA: .*; received lists of different lengths"),
    ({"failed_engine": True}, r"trim: failed_engine: .*; received True \(bool\)$"),
    ({"mass": 120e3 + 1j}, r"^mass: expected a real number .*; received \(120000\+1j\) \(complex128\)$"),
    ({"mass": np.array([120e3, np.nan])}, r"^mass of aircraft 1 is nan; it must be finite$"),
    ({"wind_e": (1j, 0.0, 0.0)}, r"trim: wind_e: expected real numbers, in at most 2 dimensions"),
    ({"wind_e": 3.0}, r"trim: wind_e: expected 3 components \(north, east, down\), received shape \(\)$"),
    ({"throttle": float("nan")}, r"trim: throttle of aircraft 0 is nan rad; it must be finite$"),
    ({"throttle": [0.1, 0.2, 0.3]}, r"trim: throttle has 3 values for 1 aircraft"),
    ({"aircraft": "heavy"}, r"trim: aircraft must be an rcam_bench Aircraft .* received str$"),
])
def test_a_value_the_model_cannot_take_is_one_line_naming_it(kwargs, message):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ParameterError, match=message):
            trim(**{"VA": 70.0, **kwargs})
