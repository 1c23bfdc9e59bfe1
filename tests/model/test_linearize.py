"""Linear models against tables C.3 and 4.1, and against the physics."""

from __future__ import annotations

import control
import numpy as np
import pytest

from rcam_bench.errors import ParameterError
from rcam_bench.model import parameters as P
from rcam_bench.model.linearize import linearize
from rcam_bench.model.signals import INPUTS, OUTPUTS, STATES
from rcam_bench.model.trim import trim

_COLUMN = {"vB": "v_b", "uB": "u_b", "wB": "w_b"}
_ROW = {"dp": "p", "dr": "r", "dphi": "phi", "dpsi": "psi", "dvB": "v_b",
        "dq": "q", "dtheta": "theta", "duB": "u_b", "dwB": "w_b"}
# NOTES.md: the nx, ny, nz rows of C.3 are the u, v, w-dot rows over g, not
# the specific forces of table 2.6.
_NOT_SPECIFIC_FORCES = {"nx", "ny", "nz"}
# The printed duB/dWzE lost its minus sign in the PDF: it is fixed by the
# rest of its row (see test_c3_sign_lost_in_duB_WzE).
_SIGN_LOST = {("duB", "WzE")}


def entry(model, row, col):
    c = _COLUMN.get(col, col)
    if row in _ROW:
        i, (M_x, M_u) = model.states.index(_ROW[row]), (model.A, model.B)
    else:
        i, (M_x, M_u) = model.outputs.index(row), (model.C, model.D)
    if c in model.states:
        return M_x[i, model.states.index(c)]
    return M_u[i, model.inputs.index(c)]


def close_to_table(value, printed):
    """Within 1 %, allowing the table's 4-decimal rounding."""
    return abs(value - printed) <= 0.01 * abs(printed) + 5.1e-5


def test_report_method_reproduces_table_c3(nominal, table_c3):
    model = linearize(nominal, method="report")
    bad = []
    for (row, col), printed in table_c3.items():
        if row in _NOT_SPECIFIC_FORCES or (row, col) in _SIGN_LOST:
            continue
        value = entry(model, row, col)
        if not close_to_table(value, printed):
            bad.append((row, col, printed, round(value, 5)))
    assert not bad, f"{len(bad)} entries of C.3 off by more than 1 %: {bad}"
    assert len(table_c3) == 30 * 20


def test_c3_sign_lost_in_duB_WzE(nominal, table_c3):
    """A wind down in FE is, in body axes at pitch theta, -sin(theta) of a
    body-x gust plus cos(theta) of a body-z gust; the table's own WxB and
    WzB entries then give -0.1073, and so does the model."""
    theta = np.radians(5.0)
    from_table = -np.sin(theta) * table_c3[("duB", "WxB")] + np.cos(theta) * table_c3[("duB", "WzB")]
    assert from_table == pytest.approx(-table_c3[("duB", "WzE")], rel=0.01)
    model = linearize(nominal, method="report")
    assert entry(model, "duB", "WzE") == pytest.approx(-table_c3[("duB", "WzE")], rel=0.01)


# Entries of C.3 that the report's coarse one-sided step put there (NOTES.md)
# or that are second order at a symmetric trim, with their exact values.
def _exact_artefacts(point):
    g, th = P.G, point.state[4, 0]
    return {
        ("dq", "p"): 0.0, ("dq", "r"): 0.0,                       # gyroscopic, p = r = 0
        ("duB", "theta"): -g * np.cos(th), ("dwB", "theta"): -g * np.sin(th),
        ("dvB", "phi"): g * np.cos(th), ("dwB", "phi"): 0.0,      # gravity
        ("dwB", "vB"): 0.0, ("dwB", "WyE"): 0.0, ("dwB", "WyB"): 0.0,
        ("wV", "phi"): 0.0, ("uV", "phi"): 0.0, ("gamma", "phi"): 0.0,
        ("VA", "vB"): 0.0, ("VA", "WyE"): 0.0, ("VA", "WyB"): 0.0, ("V", "vB"): 0.0,
        ("VA", "WzE"): np.sin(point.gamma_air[0]),                 # = 0 in level flight
        ("VA", "WzB"): -np.sin(point.output("alpha")[0]),
        ("uV", "theta"): 0.0, ("uV", "psi"): 0.0,                  # rotating V about itself
    }


def test_central_method_matches_table_c3_and_exact_values(nominal, table_c3):
    model = linearize(nominal)
    exact = _exact_artefacts(nominal)
    bad = []
    for (row, col), printed in table_c3.items():
        if row in _NOT_SPECIFIC_FORCES or (row, col) in _SIGN_LOST:
            continue
        value = entry(model, row, col)
        if (row, col) in exact:
            if abs(value - exact[(row, col)]) > 1e-6:
                bad.append((row, col, "exact", exact[(row, col)], value))
        elif not close_to_table(value, printed):
            bad.append((row, col, printed, round(value, 5)))
    assert not bad, bad


def test_load_factor_rows_are_specific_forces(nominal):
    """nz is -FzA/(m g): a tailplane deflection changes lift, so nz; a
    throttle change leaves nz (aerodynamic only) alone but moves nx."""
    model = linearize(nominal)
    assert entry(model, "nz", "dT") == pytest.approx(-entry(model, "dwB", "dT") / P.G, rel=1e-6)
    assert entry(model, "nx", "TH1") == pytest.approx(P.M_THRUST_SCALE / 120000.0, rel=1e-6)
    assert entry(model, "nz", "TH1") == pytest.approx(0.0, abs=1e-9)


def _by_name(modes):
    return {m.name: m for m in modes}


@pytest.mark.parametrize("method", ["central", "report"])
def test_modes_match_table_4_1(nominal, table_4_1, method):
    got = _by_name(linearize(nominal, method=method).modes())
    want = {m["name"]: m for m in table_4_1}
    for name in ("short period", "dutch roll"):
        assert complex(got[name].real, got[name].imag) == pytest.approx(
            complex(want[name]["real"], want[name]["imag"]), rel=0.01
        ), name
    for name in ("roll", "spiral"):
        assert got[name].real == pytest.approx(want[name]["real"], rel=0.01), name
        assert got[name].imag == 0.0
    assert got["phugoid"].frequency == pytest.approx(want["phugoid"]["frequency"], rel=0.03)
    assert got["heading"].real == pytest.approx(0.0, abs=1e-9)
    if method == "report":
        # NOTES.md: the report's method reproduces the phugoid itself.
        assert got["phugoid"].real == pytest.approx(want["phugoid"]["real"], rel=0.01)
        assert got["phugoid"].damping == pytest.approx(want["phugoid"]["damping"], rel=0.01)
    else:
        assert got["phugoid"].damping == pytest.approx(0.082, abs=0.002)


def test_mode_quantities_agree_with_python_control(nominal):
    """Frequency and damping of each named mode against control.damp of the rigid-body system; the time
    constant of a real mode against the time its free response takes to fall to 1/e (from the matrix
    exponential of its 1x1 block, scipy.linalg.expm)."""
    import scipy.linalg

    model = linearize(nominal)
    rigid = [STATES.index(s) for s in STATES if not s.endswith("_e")]
    with np.errstate(invalid="ignore"):  # the heading integrator's zero pole: 0/0 damping, unused
        wn, zeta, poles = control.damp(control.ss(model.A[np.ix_(rigid, rigid)], np.zeros((len(rigid), 1)),
                                                  np.eye(len(rigid)), 0), doprint=False)
    for m in linearize(nominal).modes():
        if m.frequency == 0:
            assert m.damping is None and m.time_constant is None
            continue
        k = int(np.argmin(np.abs(poles - complex(m.real, abs(m.imag)))))
        assert m.frequency == pytest.approx(wn[k], rel=1e-9) and m.damping == pytest.approx(zeta[k], rel=1e-9)
        if m.imag == 0:
            assert scipy.linalg.expm(np.array([[m.real * m.time_constant]]))[0, 0] == pytest.approx(np.exp(-1.0))


def test_modes_are_named_across_the_envelope():
    for va in (70.0, 80.0, 90.0):
        for mass, xcg, zcg in ((100000.0, 0.15, 0.0), (150000.0, 0.31, 0.21)):
            names = sorted(m.name for m in linearize(trim(va, 0.0, mass=mass, xcg=xcg, zcg=zcg)).modes())
            assert names == sorted(["short period", "phugoid", "dutch roll", "heading", "roll", "spiral"]), (va, mass)


def test_slow_heavy_aft_aircraft_loses_its_phugoid_and_dutch_roll_damping():
    """60 m/s, 150 t, cg aft and high: alpha near 14 deg. Cn_beta = 1 - alpha 180/(15 pi)
    has nearly vanished, the Dutch roll goes unstable and roll and spiral
    merge into one oscillation; the phugoid splits into two real roots."""
    point = trim(60.0, 0.0, mass=150000.0, xcg=0.31, zcg=0.21)
    assert np.degrees(point.output("alpha")[0]) == pytest.approx(13.8, abs=0.1)
    modes = linearize(point).modes()
    names = [m.name for m in modes]
    assert names.count("phugoid (aperiodic)") == 2
    assert "roll-spiral oscillation" in names
    assert _by_name(modes)["dutch roll"].real > 0


def test_state_space_system_has_signal_names(nominal):
    sys = linearize(nominal).ss()
    assert isinstance(sys, control.StateSpace)
    assert sys.state_labels == list(STATES)
    assert sys.input_labels == list(INPUTS)
    assert sys.output_labels == list(OUTPUTS)
    lon = linearize(nominal).longitudinal().ss()
    assert lon.state_labels == ["q", "theta", "u_b", "w_b"]
    # A tailplane step settles to a new steady flight: no pitch rate, and,
    # since positive dT adds tail lift, a lower angle of attack.
    assert abs(control.dcgain(lon[lon.output_labels.index("q"), lon.input_labels.index("dT")])) < 1e-9
    assert control.dcgain(lon[lon.output_labels.index("alpha"), lon.input_labels.index("dT")]) < 0


def test_longitudinal_and_lateral_decouple_at_symmetric_trim(nominal):
    model = linearize(nominal)
    lon = [model.states.index(s) for s in ("q", "theta", "u_b", "w_b")]
    lat = [model.states.index(s) for s in ("p", "r", "phi", "psi", "v_b")]
    assert np.abs(model.A[np.ix_(lon, lat)]).max() < 1e-8
    assert np.abs(model.A[np.ix_(lat, lon)]).max() < 1e-8
    full = np.sort_complex(np.linalg.eigvals(model.A[:9, :9]))
    parts = np.sort_complex(np.concatenate((np.linalg.eigvals(model.longitudinal().A),
                                            np.linalg.eigvals(model.lateral().A))))
    np.testing.assert_allclose(full, parts, atol=1e-9)


def test_linear_model_predicts_small_nonlinear_response(nominal):
    """A 0.1 deg tailplane step: the linear model's pitch-rate response over
    the first 5 s matches the nonlinear plant to a few percent."""
    from rcam_bench.evaluation.simulator import simulate

    step = np.radians(0.1)
    inc = np.zeros((5, 1))
    inc[1] = step
    # Bypass the actuator lag: command the surface directly by starting it
    # at the stepped position.
    ctrl = nominal.controls.copy()
    ctrl[1] += step
    res = simulate(nominal.state, ctrl, nominal.aircraft, 5.0, dt=0.01)
    sys = linearize(nominal).ss()
    q_dt = sys[OUTPUTS.index("q"), INPUTS.index("dT")]
    t = res.t
    lin = control.forced_response(q_dt, t, np.full(t.size, step)).outputs
    q = res["q"][:, 0]
    assert np.abs(q - lin).max() < 0.03 * np.abs(lin).max()


@pytest.mark.parametrize("args, kwargs, message", [
    ((None,), {}, r"linearize: give a trim point \(rcam_bench.trim\(...\)\), received NoneType$"),
    (("nominal",), {"index": 1}, r"linearize: index 1 is not one of the trim batch's aircraft, 0 to 0$"),
    (("nominal",), {"index": 0.5}, r"linearize: index 0.5 is not one of"),
    (("nominal",), {"step": 0.0}, r"linearize: step 0.0 is not a perturbation; give a positive, finite number"),
    (("nominal",), {"step": float("nan")}, r"linearize: step nan is not a perturbation"),
    (("nominal",), {"step": "small"}, r"linearize: step 'small' is not a perturbation"),
])
def test_what_linearize_cannot_take_is_one_line(nominal, args, kwargs, message):
    # None had ended in an AttributeError, step 0 in a model of NaN (a warning), a NaN step in one silently.
    args = tuple(nominal if a == "nominal" else a for a in args)
    with pytest.raises(ParameterError, match=message):
        linearize(*args, **kwargs)
    assert np.isfinite(linearize(nominal, index=np.int64(0), step=1e-5).A).all()
