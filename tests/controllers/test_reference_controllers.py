"""The reference controllers (controllers/classical.py, controllers/lqi.py) and the design helpers they are built with."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rcam_bench import design as D
from rcam_bench.cli import app
from rcam_bench.controller import MEASUREMENTS, REFERENCES, Channels
from rcam_bench.model import parameters as P
from rcam_bench.model.linearize import linearize
from rcam_bench.model.trim import trim

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def classical_design(classical_module):
    return classical_module.design()


def test_design_plant_has_the_models_modes_and_the_actuator_lags():
    model = D.linear_model(VA=80.0)
    plant = D.plant(model)
    poles = plant.poles()
    # The rigid-body modes of the same linearisation are poles of the design plant.
    for mode in linearize(trim(80.0, 0.0, track=0.0)).modes():
        assert np.min(np.abs(poles - mode.eigenvalue)) < 1e-6 * max(1.0, abs(mode.eigenvalue))
    # And the lags of table 2.3, once per input.
    for tau in (P.ACTUATORS[0].tau, P.ACTUATORS[1].tau, P.ACTUATORS[2].tau, P.ACTUATORS[3].tau):
        assert np.min(np.abs(poles + 1.0 / tau)) < 1e-9
    # Both throttles together: the steady airspeed gain is twice one engine's.
    one = model.select(states=D.RIGID_STATES, inputs=("TH1",), outputs=("VA",))
    two = D.plant(model, actuators=False)
    w = 0.3j
    g_one = (one.C @ np.linalg.solve(w * np.eye(one.A.shape[0]) - one.A, one.B))[0, 0]
    assert abs(two[D.OUTPUTS.index("VA"), D.INPUTS.index("TH")](w) - 2.0 * g_one) < 1e-9 * abs(g_one)


def test_path_errors_of_the_design_plant_follow_the_kinematics():
    plant = D.plant(D.linear_model(VA=80.0), actuators=False)
    A, C = plant.A, plant.C
    e_lat, e_vert = C[D.OUTPUTS.index("e_lat")], C[D.OUTPUTS.index("e_vert")]
    chi, gamma = C[D.OUTPUTS.index("chi")], C[D.OUTPUTS.index("gamma")]
    # d(e_lat)/dt = V chi and d(e_vert)/dt = V gamma for a northbound path.
    V = 80.0
    assert np.allclose(e_lat @ A, V * chi, atol=1e-6)
    assert np.allclose(e_vert @ A, V * gamma, atol=1e-6)


def test_classical_design_meets_its_margins(classical_design):
    d = classical_design
    assert D.is_stable(D.closed_loop(d.plant, d.controller))
    by_loop = {m.loop: m for m in d.margins}
    assert set(by_loop) == set(D.LOOP_GROUPS)
    for m in d.margins:
        # The evaluation asks for stability over gains 0.5 to 2 and 0.2 s of delay.
        assert m.gain_high >= 2.0 and m.gain_low <= 0.5, m
        assert m.phase >= 35.0 and m.delay >= 0.25, m
    assert d.missed() == []  # the design's own statement of REQUIRED agrees


def test_loop_margins_match_a_direct_gain_scan(classical_design):
    """The gain margin found by stability_margins is where the scaled loop goes unstable."""
    d = classical_design
    m = {m.loop: m for m in d.margins}["rudder"]
    assert np.isfinite(m.gain_high)
    j = D.INPUTS.index("dR")

    def scaled(k):
        s = np.eye(len(D.INPUTS))
        s[j, j] = k
        return D.closed_loop(d.plant, D.static(s) * d.controller)

    assert D.is_stable(scaled(0.98 * m.gain_high))
    assert not D.is_stable(scaled(1.02 * m.gain_high))


def _channels(n, **values):
    arr = np.zeros((len(MEASUREMENTS), n))
    refs = np.zeros((len(REFERENCES), n))
    for k, v in values.items():
        if k in MEASUREMENTS:
            arr[MEASUREMENTS.index(k)] = v
        else:
            refs[REFERENCES.index(k)] = v
    return Channels(MEASUREMENTS, arr), Channels(REFERENCES, refs)


def test_path_preview_sees_the_turn_ahead_from_the_flight_plan():
    from rcam_bench.evaluation.path import ApproachPath
    from rcam_bench.evaluation.references import StraightLine
    from rcam_bench.flightplan import BatchPlan
    from rcam_bench.model.trim import trim

    line = StraightLine()
    line.reset(trim(80.0, 0.0))
    path = ApproachPath()
    preview = D.PathPreview(BatchPlan([path.plan, path.plan, line.flight_plan(1)[0]]))
    # Aircraft 0: on L1 240 m before the turn; 1: 400 m before; 2: a straight
    # manoeuvre path at the same s.
    m, r = _channels(3, uV=np.array([0.0, 0.0, 80.0]), vV=np.array([80.0, 80.0, 0.0]),
                     s=np.array([1760.0, 1600.0, 1760.0]), chi_ref=np.array([np.pi / 2, np.pi / 2, 0.0]),
                     segment=np.zeros(3), VA_ref=80.0)
    chi_dot, gamma_dot = preview.ahead(m, r, lead=3.0)
    rate_one = -80.0 / path.turn_radius
    assert chi_dot[0] == pytest.approx(rate_one)
    assert chi_dot[1] == 0.0 and chi_dot[2] == 0.0
    assert np.all(gamma_dot == 0.0)
    assert preview.turn_radius.tolist() == [path.turn_radius, path.turn_radius, np.inf]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["classical", "lqi"])
def test_reference_controller_passes_the_nominal_scenario(name, tmp_path):
    """The CI gate: `rcam-bench evaluate controllers/<name>.py --scenario nominal` exits 0."""
    res = CliRunner().invoke(app, ["evaluate", str(ROOT / "controllers" / f"{name}.py"), "--scenario", "nominal",
                                   "--out", str(tmp_path), "--no-report", "--no-rerun", "--quiet"])
    results = json.loads((tmp_path / "results.json").read_text())
    failing = [(r["criterion"], r["value"], r["limit"]) for r in results["records"] if not r["passed"]]
    assert res.exit_code == 0, failing
    assert results["summary"]["passed"]
