"""Dryden turbulence: statistics against eqs. 2.56-2.62, seeds, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import welch

from rcam_bench.environment.dryden import DrydenTurbulence, intensities, scale_lengths, spectra
from rcam_bench.errors import ParameterError


def fly_filters(turb, VA, h, dt, steps):
    out = np.empty((steps, 3, turb.n))
    for i in range(steps):
        out[i] = turb.gusts(VA, h)
        turb.advance(dt, VA, h)
    return out


def test_intensities_and_scales_follow_the_report():
    # Above 305 m: sigma_u = sigma_v = sigma_w = 0.1 W20 and L = 305 m.
    su, sv, sw = intensities(1000.0, 15.4)
    assert (su, sv, sw) == pytest.approx((1.54, 1.54, 1.54))
    assert [float(v) for v in scale_lengths(1000.0)] == pytest.approx([305.0, 305.0, 305.0])
    # Below: eq. 2.58 and 2.60-2.61 (MIL-F-8785C's low-altitude model in metres).
    su, _, sw = intensities(100.0, 15.4)
    assert sw == pytest.approx(1.54)
    assert su == pytest.approx(1.54 / (0.177 + 0.0027 * 100.0) ** 0.4)
    Lu, _, Lw = scale_lengths(100.0)
    assert Lu == pytest.approx(100.0 / (0.177 + 0.0027 * 100.0) ** 1.2)
    assert Lw == pytest.approx(100.0)
    # Nearly continuous at 305 m, as the report's constants intend.
    assert float(intensities(304.999)[0]) == pytest.approx(float(intensities(305.0)[0]), rel=1e-3)
    assert float(scale_lengths(304.999)[0]) == pytest.approx(305.0, rel=1e-3)


def test_spectra_integrate_to_the_variance():
    omega = np.linspace(0.0, 2000.0, 2_000_001)
    for h in (1000.0, 100.0):
        sig = intensities(h)
        for phi, s in zip(spectra(omega, 80.0, h), sig):
            # sigma^2 = (1/2 pi) * integral over all omega = (1/pi) * integral over omega >= 0.
            var = np.trapezoid(phi, omega) / np.pi
            assert var == pytest.approx(float(s) ** 2, rel=2e-3)


@pytest.fixture(scope="module")
def long_run():
    """64 aircraft at 1000 m and 64 at 100 m, 80 m/s, 3000 s each, sampled at 10 Hz
    (the discretisation is exact for any step at fixed speed and altitude). Sampling
    folds the spectrum above the Nyquist frequency (31 rad/s) back below it: the
    spectra fall as omega^-2 there, which adds (5/57.8)^2 + (5/67.8)^2 = 1.3 % at
    5 rad/s, the top of the bands compared, against their 20 % tolerance."""
    n = 128
    h = np.where(np.arange(n) < 64, 1000.0, 100.0)
    VA = np.full(n, 80.0)
    dt = 0.1
    turb = DrydenTurbulence(np.arange(n) + 1000)
    return h, dt, fly_filters(turb, VA, h, dt, int(3000.0 / dt))


@pytest.mark.parametrize("altitude", [1000.0, 100.0])
def test_gust_standard_deviations(long_run, altitude):
    h, _, gusts = long_run
    group = gusts[:, :, h == altitude]
    sigma = np.array([float(s) for s in intensities(altitude)])
    np.testing.assert_allclose(group.std(axis=(0, 2)), sigma, rtol=0.05)


@pytest.mark.parametrize("altitude", [1000.0, 100.0])
def test_gust_spectra_follow_eq_2_56(long_run, altitude):
    h, dt, gusts = long_run
    group = gusts[:, :, h == altitude]
    f, psd = welch(group, fs=1.0 / dt, nperseg=int(2000.0 / dt), axis=0)
    psd = psd.mean(axis=2)  # average the aircraft: (frequency, axis)
    omega = 2 * np.pi * f
    # Welch's one-sided density per Hz is 2 Phi(2 pi f) in the report's convention.
    theory = 2.0 * np.stack(spectra(omega, 80.0, altitude)).T
    edges = np.logspace(np.log10(0.01), np.log10(5.0), 10)
    for lo, hi in zip(edges[:-1], edges[1:]):
        band = (omega >= lo) & (omega < hi)
        assert band.any()
        ratio = psd[band].mean(axis=0) / theory[band].mean(axis=0)
        assert np.all(np.abs(ratio - 1.0) < 0.2), (lo, hi, ratio)


def test_std_at_the_simulation_step():
    """128 aircraft for 100 s each at the plant's 0.01 s: the 12 800 aircraft-seconds (some 3 400
    correlation times L/V) of 32 aircraft for 400 s, in a quarter of the steps."""
    turb = DrydenTurbulence(np.arange(128) + 5)
    VA, h = np.full(128, 80.0), np.full(128, 1000.0)
    gusts = fly_filters(turb, VA, h, 0.01, 10000)
    np.testing.assert_allclose(gusts.std(axis=(0, 2)), 1.54, rtol=0.05)


def test_same_seed_same_gusts_whatever_the_batch():
    VA, h = 80.0, 600.0
    alone = fly_filters(DrydenTurbulence([42]), np.full(1, VA), np.full(1, h), 0.01, 500)[:, :, 0]
    seeds = [7, 8, 42, 9, 10]
    crowd = fly_filters(DrydenTurbulence(seeds), np.full(5, VA), np.full(5, h), 0.01, 500)[:, :, 2]
    np.testing.assert_array_equal(alone, crowd)
    other = fly_filters(DrydenTurbulence(np.arange(300) + 42), np.full(300, VA), np.full(300, h), 0.01, 500)[:, :, 0]
    np.testing.assert_array_equal(alone, other)


def test_different_seeds_are_uncorrelated(long_run):
    """Pooled over the 64 pairs of neighbouring seeds at each altitude, so that
    the estimate's own scatter (about 0.008) is far below the 0.05 bound."""
    h, _, g = long_run
    for altitude in (1000.0, 100.0):
        grp = g[:, :, h == altitude]
        for axis in range(3):
            a = grp[:, axis, 0::2].T.ravel()
            b = grp[:, axis, 1::2].T.ravel()
            assert abs(np.corrcoef(a, b)[0, 1]) < 0.05
        # The three axes of one aircraft are independent too.
        assert abs(np.corrcoef(grp[:, 0].ravel(), grp[:, 2].ravel())[0, 1]) < 0.05


def test_disabled_aircraft_feel_no_gusts():
    turb = DrydenTurbulence([1, 2, 3], enabled=[True, False, True])
    g = fly_filters(turb, np.full(3, 80.0), np.full(3, 500.0), 0.01, 100)
    assert np.all(g[:, :, 1] == 0.0) and np.all(g[:, :, 0] != 0.0)


def test_bad_input():
    with pytest.raises(ParameterError, match=r"W20 is -1 m/s: the wind at 20 ft must be zero or positive"):
        DrydenTurbulence([1], W20=-1.0)
    with pytest.raises(ParameterError, match="one non-negative integer per aircraft"):
        DrydenTurbulence([1.5])
