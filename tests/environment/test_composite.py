"""The environment composed with the plant."""

from __future__ import annotations

import numpy as np
import pytest

from rcam_bench.environment import DrydenTurbulence, Environment, Windshear
from rcam_bench.errors import ParameterError
from rcam_bench.evaluation.simulator import simulate
from rcam_bench.model.trim import trim

CROSSWIND = np.array([-10.61, -10.61, 0.0])  # 15 m/s from 045


def test_wind_trimmed_aircraft_holds_its_ground_track_in_a_crosswind():
    point = trim(80.0, 0.0, track=np.radians(90.0), wind_e=CROSSWIND)
    env = Environment(1, steady_wind=CROSSWIND)
    res = simulate(point.state, point.controls, point.aircraft, 60.0, wind=env, record_every=10)
    # Track 090: the ground track is y; x (north) must not drift.
    assert np.abs(res["x_e"][:, 0]).max() < 1.0
    assert np.abs(-res["z_e"][:, 0] - 1000.0).max() < 1.0
    assert res["y_e"][-1, 0] == pytest.approx(60.0 * point.ground_speed[0], rel=1e-4)


def test_components_switch_per_aircraft_and_compose():
    n = 4
    point = trim(np.full(n, 80.0), np.radians(-6.0), wind_e=np.array([[0, 0, -10.61, -10.61],
                                                                          [0, 0, -10.61, -10.61],
                                                                          [0, 0, 0, 0]]))
    steady = point.wind[:3]
    turb = DrydenTurbulence([1, 2, 3, 4], enabled=[False, True, False, True])
    shear = Windshear(x_axis=3000.0, y_axis=0.0, course=0.0, circulation=[20000.0, 0.0, 20000.0, 20000.0],
                      core_radius=300.0, spacing=1000.0, height=600.0)
    env = Environment(n, steady_wind=steady, turbulence=turb, windshear=shear)
    res = simulate(point.state, point.controls, point.aircraft, 20.0, wind=env, record_every=10)
    gust = res.winds[:, 3:]
    assert np.all(gust[:, :, [0, 2]] == 0.0) and np.all(np.abs(gust[:, :, [1, 3]]).max(axis=(0, 1)) > 0.1)
    shear_part = res.winds[:, :3] - steady[None]
    assert np.all(shear_part[:, :, 1] == 0.0) and np.abs(shear_part[:, :, 0]).max() > 0.5
    # Steady wind plus shear plus turbulence on aircraft 3, all at once.
    assert np.abs(shear_part[:, :, 3]).max() > 0.5 and np.abs(gust[:, :, 3]).max() > 0.1
    assert np.all(np.isfinite(res.states))


def test_environment_input_checks():
    with pytest.raises(ParameterError, match=r"steady wind: expected 3 finite components"):
        Environment(2, steady_wind=np.zeros((2, 2)))
    with pytest.raises(ParameterError, match="turbulence is set up for 3 aircraft, the environment for 2"):
        Environment(2, turbulence=DrydenTurbulence([1, 2, 3]))
