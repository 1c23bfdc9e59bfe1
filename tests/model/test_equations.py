"""Aerodynamic building blocks and parameters."""

from __future__ import annotations

import numpy as np
import pytest

from rcam_bench.errors import ParameterError
from rcam_bench.model import parameters as P
from rcam_bench.model.equations import drag_coefficient, lift_coefficient_wing_body


def test_lift_curve_is_continuous_at_14_5_deg():
    a = P.ALPHA_STALL_BREAK
    below = lift_coefficient_wing_body(a - 1e-9)
    above = lift_coefficient_wing_body(a + 1e-9)
    assert above == pytest.approx(below, abs=1e-3)
    # The printed constant 15.2 would leave a step of 0.012.
    a3, a2, a1, _ = P.CL_STALL_CUBIC
    printed = ((a3 * a + a2) * a + a1) * a + 15.2
    assert abs(printed - below) > 0.01


def test_lift_curve_peaks_at_18_deg_with_clmax():
    alpha = np.radians(np.linspace(10, 25, 15001))
    cl = lift_coefficient_wing_body(alpha)
    assert np.degrees(alpha[np.argmax(cl)]) == pytest.approx(18.0, abs=0.3)
    assert cl.max() == pytest.approx(P.CL_MAX, abs=0.01)
    assert lift_coefficient_wing_body(P.ALPHA0) == pytest.approx(0.0, abs=1e-12)


def test_drag_polar_minimum_at_cl0():
    alpha_cl0 = P.ALPHA0 + P.CL0_DRAG / P.CL_ALPHA_WB
    assert drag_coefficient(alpha_cl0) == pytest.approx(P.CD0)
    assert drag_coefficient(alpha_cl0 + 0.1) > P.CD0


def test_body_inertia_from_principal_axes():
    ix, iy, iz, ixz = P.inertia_per_mass_body()
    assert (ix, iy, iz, ixz) == pytest.approx((40.07, 64.0, 99.93, 2.09), abs=0.005)
    # Invariants of the rotation: trace and determinant of the x-z block.
    assert ix + iz == pytest.approx(140.0)
    assert ix * iz - ixz**2 == pytest.approx(40.0 * 100.0)


def test_aircraft_batch_parameters():
    ac = P.Aircraft.from_chord(mass=[100000.0, 150000.0], xcg=0.2)
    assert ac.n == 2
    np.testing.assert_allclose(ac.Iy, 64.0 * np.array([100000.0, 150000.0]))
    np.testing.assert_allclose(ac.x_cg_m, 0.2 * P.CHORD)
    with pytest.raises(ParameterError, match="disagree on the number of aircraft: mass has 2, x_cg_m has 3"):
        P.Aircraft(mass=[1.0, 2.0], x_cg_m=[0, 0, 0], y_cg_m=0, z_cg_m=0, Ix=1, Iy=1, Iz=1, Ixz=0)
    with pytest.raises(ParameterError, match="Iy of aircraft 0 is -1: it must be positive"):
        P.Aircraft(mass=1.0, x_cg_m=0, y_cg_m=0, z_cg_m=0, Ix=1, Iy=-1, Iz=1, Ixz=0)
    with pytest.raises(ParameterError, match="not positive definite"):
        P.Aircraft(mass=1.0, x_cg_m=0, y_cg_m=0, z_cg_m=0, Ix=1, Iy=1, Iz=1, Ixz=2)
    with pytest.raises(ParameterError, match="x_cg_m of aircraft 0 is nan"):
        P.Aircraft(mass=1.0, x_cg_m=np.nan, y_cg_m=0, z_cg_m=0, Ix=1, Iy=1, Iz=1, Ixz=0)
