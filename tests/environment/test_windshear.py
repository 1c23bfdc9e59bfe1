"""The windshear: shape of the field, the evaluation's numbers, placement errors."""

from __future__ import annotations

import numpy as np
import pytest

from rcam_bench.environment.windshear import Windshear, f_factor, still_air_pass
from rcam_bench.errors import ParameterError

GAMMA = np.radians(-6.0)


def glide_path(circulation):
    """The evaluation's G1 as a segment northbound from h = 1000 m down to
    50 m, with the axis where the reference is at 400 m."""
    length = (1000.0 - 50.0) / np.sin(-GAMMA)
    start = np.array([0.0, 0.0, -1000.0])
    shear = Windshear.on_segment(start, 0.0, GAMMA, length, axis_altitude=400.0, circulation=circulation)
    return shear, start, length


def test_no_vertical_wind_on_the_ground():
    shear = Windshear(0.0, 0.0, 0.3, 20000.0, 300.0, 1000.0, 600.0)
    s = np.linspace(-5000, 5000, 101)
    pos = np.stack((s * np.cos(0.3), s * np.sin(0.3), np.zeros_like(s)))[:, None, :]
    w = shear.wind_e(pos)[:, 0]
    assert np.abs(w[2]).max() < 1e-12
    assert np.abs(w[:2]).max() > 5.0  # strong outflow along the ground


def test_symmetric_downburst():
    shear = Windshear(100.0, -50.0, np.radians(30.0), 20000.0, 300.0, 1000.0, 600.0)
    c = np.array([np.cos(np.radians(30.0)), np.sin(np.radians(30.0))])
    s = np.linspace(100.0, 3000.0, 30)
    for h in (100.0, 400.0, 600.0, 900.0):
        ahead = np.stack((100.0 + s * c[0], -50.0 + s * c[1], np.full_like(s, -h)))[:, None, :]
        behind = np.stack((100.0 - s * c[0], -50.0 - s * c[1], np.full_like(s, -h)))[:, None, :]
        wa, wb = shear.wind_e(ahead)[:, 0], shear.wind_e(behind)[:, 0]
        np.testing.assert_allclose(wa[2], wb[2], atol=1e-12)        # vertical symmetric
        np.testing.assert_allclose(wa[:2], -wb[:2], atol=1e-12)     # horizontal antisymmetric
        # Horizontal wind along the course only.
        np.testing.assert_allclose(wa[0] * c[1] - wa[1] * c[0], 0.0, atol=1e-12)
    on_axis = shear.wind_e(np.array([[100.0], [-50.0], [-500.0]]))
    assert on_axis[2, 0] > 3.0 and abs(on_axis[0, 0]) < 1e-12  # downdraft on the axis


@pytest.mark.parametrize(
    "circulation, head, down, tail, fmax",
    [(20000.0, 5.0, 4.7, 7.7, 0.13), (30000.0, 7.6, 7.0, 11.5, 0.19)],
)
def test_the_evaluations_windshear_along_the_glide_path(circulation, head, down, tail, fmax):
    shear, start, length = glide_path(circulation)
    pos, t = still_air_pass(start, 0.0, GAMMA, length, 80.0, dt=0.05)
    w = shear.wind_e(pos[:, None, :])[:, 0]
    along = w[0]  # course 000: wind along track is WxE
    h = -pos[2]
    assert -along.min() == pytest.approx(head, rel=0.05)
    assert w[2].max() == pytest.approx(down, rel=0.05)
    assert along.max() == pytest.approx(tail, rel=0.05)
    assert h[np.argmin(along)] == pytest.approx(500.0, abs=25.0)
    assert h[np.argmax(along)] == pytest.approx(290.0, abs=25.0)
    # Headwind first, then downdraft, then tailwind.
    assert np.argmin(along) < np.argmax(w[2]) < np.argmax(along)
    F = f_factor(w, t, 80.0, GAMMA, 0.0)
    assert F.max() == pytest.approx(fmax, rel=0.05)


def test_circulation_zero_is_calm_and_field_scales_linearly():
    weak, start, length = glide_path(10000.0)
    strong, _, _ = glide_path(20000.0)
    pos, _ = still_air_pass(start, 0.0, GAMMA, length, 80.0, dt=1.0)
    np.testing.assert_allclose(strong.wind_e(pos[:, None])[:, 0], 2 * weak.wind_e(pos[:, None])[:, 0])
    calm, _, _ = glide_path(0.0)
    assert np.all(calm.wind_e(pos[:, None]) == 0.0)


def test_batch_of_fields():
    shear = Windshear(0.0, 0.0, 0.0, np.array([0.0, 20000.0, 30000.0]), 300.0, 1000.0, 600.0)
    pos = np.array([[-1500.0] * 3, [0.0] * 3, [-300.0] * 3])
    w = shear.wind_e(pos)
    assert w[0, 0] == 0.0 and w[0, 2] == pytest.approx(1.5 * w[0, 1])


def test_bad_input():
    with pytest.raises(ParameterError, match=r"core_radius is 0 m: it must be positive .*infinite at the vortex lines"):
        Windshear(0.0, 0.0, 0.0, 20000.0, 0.0, 1000.0, 600.0)
    with pytest.raises(ParameterError, match=r"axis at altitude 1200 m is off the path: the segment spans 50 to 1000 m"):
        Windshear.on_segment([0, 0, -1000.0], 0.0, GAMMA, 950.0 / np.sin(-GAMMA), axis_altitude=1200.0)
    with pytest.raises(ParameterError, match=r"axis -10 m along the segment is off the path"):
        Windshear.on_segment([0, 0, -1000.0], 0.0, 0.0, 4000.0, axis_distance=-10.0)
    with pytest.raises(ParameterError, match="circulation must be zero or positive"):
        Windshear(0.0, 0.0, 0.0, -5.0, 300.0, 1000.0, 600.0)
