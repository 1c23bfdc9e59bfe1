"""The approach path: lengths, joins, continuity, projection, error signs."""

from __future__ import annotations

import numpy as np
import pytest

from rcam_bench.controller import REFERENCES
from rcam_bench.evaluation.path import ApproachPath, PathReferences
from rcam_bench.model.signals import OUTPUTS, Y

P = ApproachPath()


def test_segment_lengths_and_gate():
    st = P.starts
    assert st[1] == 2000.0
    assert st[2] - st[1] == pytest.approx(1528.0 * np.pi / 2)            # a quarter circle
    assert st[3] - st[2] == 4000.0
    assert st[4] - st[3] == pytest.approx(13000.0 * np.sin(np.radians(6)))  # D1 on the ground
    h_gate, g = P.altitude(np.array([P.gate]))
    assert h_gate[0] == pytest.approx(50.0) and np.degrees(g[0]) == pytest.approx(-6.0)
    # Rate one at 80 m/s: the radius flies 3 deg/s.
    assert np.degrees(80.0 / P.turn_radius) == pytest.approx(3.0, abs=0.001)


def test_path_is_continuous_with_continuous_course_and_gamma():
    s = np.linspace(0, P.gate, 200001)
    pos = P.position(s)
    step = np.hypot(np.diff(pos[0]), np.diff(pos[1]))
    np.testing.assert_allclose(step, s[1] - s[0], rtol=1e-6)  # progress is ground distance
    assert np.abs(np.diff(pos[2])).max() < 0.01
    _, _, chi = P.ground(s)
    _, gamma = P.altitude(s)
    assert np.abs(np.diff(chi)).max() < 1e-3 and np.abs(np.diff(gamma)).max() < 1e-4
    # Course 090 on L1, 000 after the turn; gamma 0 until D1, -6 deg on G1.
    assert np.degrees(P.ground(np.array([100.0]))[2][0]) == 90.0
    assert P.ground(np.array([P.starts[2] + 1.0]))[2][0] == 0.0
    # The slope of h along the ground matches gamma.
    dh = np.gradient(pos[2], s)
    np.testing.assert_allclose(dh, np.tan(gamma), atol=1e-4)


def _outputs(x, y, h, ve=80.0):
    n = len(x)
    out = np.zeros((len(OUTPUTS), n))
    out[Y["x"]], out[Y["y"]], out[Y["z"]] = x, y, -np.asarray(h)
    out[Y["uV"]] = ve
    return out


def test_errors_and_signs_on_each_segment():
    refs = PathReferences(P)

    class T:
        n = 3

    refs.reset(T())
    # L1 eastbound: north of the path is left (negative e_lat).
    refs.progress = np.array([500.0, 500.0, 500.0])
    r = refs(0.0, _outputs([10.0, -10.0, 0.0], [500.0, 500.0, 500.0], [1005.0, 995.0, 1000.0]))
    e_lat, e_vert = r[REFERENCES.index("e_lat")], r[REFERENCES.index("e_vert")]
    np.testing.assert_allclose(e_lat, [-10.0, 10.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(e_vert, [5.0, -5.0, 0.0], atol=1e-9)
    # In the left turn: outside the circle is right of the path.
    c = P.turn_centre
    ang = np.radians(45.0)
    R = P.turn_radius
    x = c[0] - (R + np.array([20.0, -20.0, 0.0])) * np.cos(ang)
    y = c[1] + (R + np.array([20.0, -20.0, 0.0])) * np.sin(ang)
    refs.progress = np.full(3, P.starts[1] + R * ang - 5.0)
    r = refs(0.0, _outputs(x, y, [1000.0] * 3))
    np.testing.assert_allclose(r[REFERENCES.index("e_lat")], [20.0, -20.0, 0.0], atol=1e-6)
    assert r[REFERENCES.index("segment")][0] == 1
    assert r[REFERENCES.index("chi_dot_ref")][0] == pytest.approx(-80.0 / R)  # left: course decreasing
    # On G1 northbound: east is right; the reference altitude follows the slope.
    s_g = P.starts[4] + 1000.0
    px, py, _ = P.ground(np.array([s_g]))
    h_ref, _ = P.altitude(np.array([s_g]))
    refs.progress = np.full(3, s_g - 10.0)
    r = refs(0.0, _outputs(px.repeat(3), py + np.array([3.0, -3.0, 0.0]), h_ref + np.array([0.0, 0.0, -7.0])))
    np.testing.assert_allclose(r[REFERENCES.index("e_lat")], [3.0, -3.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(r[REFERENCES.index("e_vert")], [0.0, 0.0, -7.0], atol=1e-6)
    assert r[REFERENCES.index("gamma_ref")][0] == pytest.approx(np.radians(-6.0))


def test_projection_never_jumps_back_along_the_path():
    """The end of L2 lies 1528 m north of the start of L1's extension; an
    aircraft on L2 must stay on L2 even where L1 (behind it) is nearer."""
    prev = np.array([P.starts[2] + 3900.0])
    x, y = np.array([P.final_start[0] + 3900.0]), np.array([P.final_start[1] - 2500.0])  # far left of L2
    s = P.project(x, y, prev)
    assert s[0] >= prev[0] - 100.0
    # And an aircraft moving along follows monotonically through T1.
    prog = np.array([0.0])
    last = 0.0
    for q in np.linspace(0, P.starts[3], 400):
        px, py, chi = P.ground(np.array([q]))
        # 15 m right of the path (outside the turn).
        prog = P.project(px - 15.0 * np.sin(chi), py + 15.0 * np.cos(chi), prog)
        assert prog[0] >= last - 1e-6
        assert prog[0] == pytest.approx(q, abs=1.0)
        last = prog[0]
    assert last == pytest.approx(P.starts[3], abs=30.0)
