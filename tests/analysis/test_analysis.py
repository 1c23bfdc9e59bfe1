"""Open-loop analysis against physics, its JSON and its HTML report."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from rcam_bench.analysis import SECTIONS, analyze
from rcam_bench.cli import app
from rcam_bench.model import parameters as P
from rcam_bench.model.trim import trim

MASS = 120000.0
W = MASS * P.G


@pytest.fixture(scope="module")
def analysis():
    return analyze(80.0, MASS)


def test_stall_speed(analysis):
    """The analysis quotes the model's stall speed: level trim just above it, refused just below."""
    from rcam_bench.errors import TrimInfeasibleError

    vs = analysis.speeds["stall"]
    assert trim(1.01 * vs, 0.0, mass=MASS).residual < 1e-8
    with pytest.raises(TrimInfeasibleError):
        trim(0.99 * vs, 0.0, mass=MASS)


def test_minimum_drag_speed(analysis):
    perf = analysis.sections["performance"]
    v = perf["min_drag_speed"]
    pt = trim(v, 0.0, mass=MASS)
    thrust = pt.controls[3:5].sum() * P.M_THRUST_SCALE * P.G
    from rcam_bench.model.equations import drag_coefficient

    drag = 0.5 * P.RHO * v**2 * P.S_WING * float(drag_coefficient(pt.output("alpha")[0]))
    # Level flight: T cos(alpha) = D.
    assert thrust * np.cos(pt.output("alpha")[0]) == pytest.approx(drag, rel=1e-6)
    required = np.array([np.nan if x is None else x for x in perf["thrust_required"]])
    assert thrust <= np.nanmin(required) * (1 + 1e-6)
    assert perf["min_power_speed"] < v


def test_turn_radius_curves_cross_where_lift_runs_out(analysis):
    t = analysis.sections["turning"]
    cross = t["crossing_speed"]
    # At the crossing speed CLmax allows exactly 1.15 g: a level 1.15 g turn trims just above it and is
    # refused for its lift just below (the model's own turn trim, not the formula).
    k = np.sqrt(1.15**2 - 1.0)
    from rcam_bench.errors import TrimInfeasibleError

    assert trim(1.01 * cross, 0.0, mass=MASS, turn_rate=P.G * k / (1.01 * cross), strict=False).feasible.all()
    with pytest.raises(TrimInfeasibleError):
        trim(0.97 * cross, 0.0, mass=MASS, turn_rate=P.G * k / (0.97 * cross))
    va = np.array(t["VA"])
    nz = np.array([np.nan if v is None else v for v in t["radius_nz_limited"]])
    lift = np.array([np.nan if v is None else v for v in t["radius_lift_limited"]])
    i = np.searchsorted(va, cross)
    assert lift[i - 1] > nz[i - 1] and lift[i + 1] < nz[i + 1]  # lift-limited below, nz-limited above


def test_zero_sideslip_engine_out_balances_yaw_with_the_rudder(analysis):
    e = analysis.sections["engine_failure"]["equilibria"]["zero_sideslip"]
    assert e["beta"] == pytest.approx(0.0, abs=1e-12) and e["feasible"]
    qsc = 0.5 * P.RHO * 80.0**2 * P.S_WING * P.CHORD
    # The live right engine against the failed one idling at 0.5 deg.
    engine = P.Y_ENGINE[1] * (e["TH2"] - P.ENGINE_FAILURE_THROTTLE) * P.M_THRUST_SCALE * P.G
    rudder = qsc * P.CYAW_DR * e["dR"]
    # The rudder's side force acts at the aerodynamic centre, 0.11 c ahead of the cg.
    side = (0.23 - 0.12) * P.CHORD * 0.5 * P.RHO * 80.0**2 * P.S_WING * P.CY_DR * e["dR"]
    assert rudder + side == pytest.approx(engine, rel=1e-6)
    none = analysis.sections["engine_failure"]["equilibria"]["zero_rudder"]
    assert none["feasible"] is False and none["dR"] is None and "no equilibrium found" in none["problem"]


def test_vmc_is_where_full_rudder_balances_full_single_engine_thrust(analysis):
    vmc = analysis.speeds["vmc"]
    pt = trim(vmc, mass=MASS, failed_engine=1, throttle=np.radians(10.0), strict=False)
    assert np.degrees(pt.controls[2, 0]) == pytest.approx(-30.0, abs=1e-4)
    assert np.degrees(pt.controls[4, 0]) == pytest.approx(10.0)
    # Yaw balance at zero sideslip: rudder (with its side force's arm) against the live engine.
    T = (np.radians(10.0) - P.ENGINE_FAILURE_THROTTLE) * P.M_THRUST_SCALE * P.G  # live minus idling engine
    k = P.S_WING * (-P.CYAW_DR * P.CHORD - (0.23 - 0.12) * P.CHORD * P.CY_DR) * np.radians(30.0)
    assert vmc == pytest.approx(np.sqrt(2 * P.Y_ENGINE[1] * T / (P.RHO * k)), rel=1e-4)


def test_an_airspeed_the_heaviest_aircraft_cannot_hold_leaves_its_modes_out_and_says_why():
    """At 55 m/s the 120 t aircraft flies and the 150 t one is below its stall speed: `analyze --va 55` had
    ended in that case's TrimInfeasibleError, exit 2, with nothing of the aircraft asked for."""
    from rcam_bench.analysis import compute as C
    from rcam_bench.analysis import plots

    # Independently: the stall speed of level flight, lift m g at the highest lift coefficient the trim reports.
    cl_max = 2.75
    stall = {m: np.sqrt(2 * m * P.G / (P.RHO * P.S_WING * cl_max)) for m in (120e3, 150e3)}
    assert stall[120e3] < 55.0 < stall[150e3] == pytest.approx(58.0, abs=0.05)
    cases = {c["case"]: c for c in C.modes_table(55.0)}
    heavy = cases["mass 150 t, 55 m/s"]
    assert heavy["modes"] == [] and heavy["no_equilibrium"].startswith("lift limit: VA 55.0 m/s needs CL")
    assert f"the stall speed for 150000 kg at this load factor is {stall[150e3]:.1f} m/s" in heavy["no_equilibrium"]
    flown = [c for name, c in cases.items() if name != "mass 150 t, 55 m/s"]
    assert len(flown) == 11 and all("no_equilibrium" not in c for c in flown)
    assert all({"short period", "dutch roll", "roll"} <= {m["name"] for m in c["modes"]} for c in flown)
    assert plots.png_base64(plots.pole_map({"modes": list(cases.values())}))  # drawn with the case left out
    # Just above the level stall speed a rate-one turn's load factor, sqrt(1 + (V w / g)^2), asks for more
    # than CLmax: the turning section keeps its curves and says why the turn has no equilibrium.
    va, w = 59.0, np.radians(3.0)
    turn_stall = stall[150e3] * np.sqrt(np.hypot(1.0, va * w / P.G))
    assert stall[150e3] < va < turn_stall == pytest.approx(59.4, abs=0.05)
    turning = C.turning(150e3, va)
    assert turning["rate_one_turn"]["no_equilibrium"].endswith(f"at this load factor is {turn_stall:.1f} m/s")
    assert len(turning["min_radius"]) == len(turning["VA"]) and "phi" in C.turning(150e3, 62.0)["rate_one_turn"]


def test_modes_at_70_match_table_4_1(analysis, table_4_1):
    nominal = analysis.sections["modes"][0]
    assert nominal["case"] == "nominal 70 m/s"
    got = {m["name"]: m for m in nominal["modes"]}
    want = {m["name"]: m for m in table_4_1}
    for name in ("short period", "dutch roll"):
        assert complex(got[name]["real"], got[name]["imag"]) == pytest.approx(
            complex(want[name]["real"], want[name]["imag"]), rel=0.01)
    for name in ("roll", "spiral"):
        assert got[name]["real"] == pytest.approx(want[name]["real"], rel=0.01)
    assert got["phugoid"]["frequency"] == pytest.approx(want["phugoid"]["frequency"], rel=0.03)


def test_flight_path_limits_and_backside(analysis):
    perf = analysis.sections["performance"]
    i = perf["VA"].index(80.0)
    pt = trim(80.0, perf["gamma_max"][i], mass=MASS)
    assert np.degrees(pt.controls[3, 0]) == pytest.approx(10.0, abs=1e-6)  # full thrust holds gamma_max
    back = analysis.sections["backside"]
    assert back["crossing_speed"] == pytest.approx(analysis.speeds["min_drag"], abs=2.5)
    z = back["zero"]
    assert z[0] > 0 and z[-1] < 0  # right half-plane when slow, left when fast


def test_windshear_section(analysis):
    cases = {c["scenario"]: c for c in analysis.sections["windshear"]["cases"]}
    assert cases["windshear"]["peak_f_factor"] == pytest.approx(0.13, rel=0.05)
    assert cases["windshear-severe"]["peak_tailwind"] == pytest.approx(11.5, rel=0.05)


def test_json_output(tmp_path):
    res = CliRunner().invoke(app, ["analyze", "--json", "--va", "80"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    assert d["schema"] == "rcam-bench-analysis/1"
    assert set(d["speeds"]) == {"stall", "min_drag", "min_power", "vmc"}
    assert all(isinstance(v, float) for v in d["speeds"].values())
    assert set(SECTIONS) <= set(d)


def test_html_report_is_self_contained(analysis, tmp_path):
    from rcam_bench.report.html import write_analysis

    html = write_analysis(analysis, tmp_path).read_text()
    for section in ("speeds", "trim", "trim-curves", "linear-model", "modes", "frequency-responses", "performance",
                    "turning", "engine-failure", "windshear", "backside"):
        assert f'id="{section}"' in html
    assert html.count("data:image/png;base64,") == 7
    assert not re.search(r"""(src|href)=["']https?://""", html)
    assert f"{analysis.speeds['vmc']:.2f}" in html


def test_what_two_airspeeds_share_is_what_each_computes_alone(analysis):
    """The report analyses 80 and 70 m/s: the sections that do not depend on the airspeed are computed once
    per mass, and their figures drawn once; each must equal its own fresh computation, and the airspeed's
    own sections must differ."""
    from rcam_bench.analysis import compute as C
    from rcam_bench.analysis import plots

    slow = analyze(70.0, MASS)
    assert slow.sections["performance"] == C.performance(MASS) == analysis.sections["performance"]
    assert slow.sections["performance_by_mass"] == [C.performance(m) for m in C.MASSES]
    assert slow.sections["backside"] == C.backside(MASS) and slow.sections["trim_curves"] == C.trim_curves()
    assert slow.sections["performance"] is not analysis.sections["performance"]  # copies: a caller may edit one
    assert slow.sections["trim"] != analysis.sections["trim"]
    assert list(slow.sections) == list(SECTIONS)
    drawn = {}
    d80, d70 = (json.loads(json.dumps(a.to_dict(), default=lambda v: v.tolist())) for a in (analysis, slow))
    fast = plots.images(d80, drawn)
    shared = plots.images(d70, drawn)
    assert len(drawn) == 2 * len(plots.FIGURES) - 3  # trim curves, performance and back side drawn once
    assert shared["performance"] == plots.png_base64(plots.performance(d70))
    assert shared["modes"] == plots.png_base64(plots.pole_map(d70)) != fast["modes"]
