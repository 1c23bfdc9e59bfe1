"""Dryden turbulence (section 2.3.2 of the RCAM report), vectorised and seeded.

Intensities and scale lengths depend on altitude and on W20, the wind at
20 ft (eqs. 2.57-2.62); the forming filters of eqs. 2.65-2.67 are

    H_u(s) = sigma_u sqrt(2 L_u / V) / (1 + T_u s),                 T = L / V
    H_v(s) = sigma_v sqrt(L_v / V) (1 + sqrt(3) T_v s) / (1 + T_v s)^2   (w alike)

driven by unit white noise. Each is built from unit lags 1/(1 + T s)
(the v and w filters as two in cascade: (1 + sqrt3 T s)/(1 + T s)^2 =
sqrt3 z1 + (1 - sqrt3) z2 with z1 = n/(1 + T s), z2 = z1/(1 + T s)),
discretised exactly for the white-noise input at each step with the
time constant T evaluated at that aircraft's current airspeed and
altitude. The filters start in their stationary distribution.

The spectra use the report's convention, sigma^2 = (1/2 pi) times the
integral of Phi over all omega, so that Phi_u(0) = 2 sigma_u^2 L_u / V.

Every aircraft draws its noise from its own numpy Generator, seeded from
its own seed only: an aircraft's gusts are the same whatever the batch it
flies in and whatever else runs.
"""

from __future__ import annotations

import numpy as np

from rcam_bench.errors import ParameterError
from rcam_bench.model.backend import kernel, select

W20_MODERATE = 15.4
"""Wind at 20 ft for 'moderate' turbulence (30 kts). [m/s]"""
H_TRANSITION = 305.0
"""Altitude above which intensities and scales are constant (1000 ft). [m]"""
H_MIN = 3.0
"""Lower bound of the low-altitude model (eq. 2.60). [m]"""
_SQRT3 = np.sqrt(3.0)
_N_NOISE = 5  # u: one lag; v and w: two lags each


def intensities(h, W20=W20_MODERATE):
    """Gust standard deviations (eqs. 2.57-2.59).

    Parameters
    ----------
    h: altitude, any shape. [m]
    W20: wind speed at 20 ft. [m/s]

    Returns
    -------
    (sigma_u, sigma_v, sigma_w), each of h's shape. [m/s]
    """
    h = np.asarray(h, dtype=float)
    su, sv, sw = intensities_kernel(h, np.asarray(W20, dtype=float))
    return su * np.ones_like(h), sv * np.ones_like(h), sw * np.ones_like(h)


@kernel
def intensities_kernel(h, W20):
    """The kernel of :func:`intensities`."""
    h = np.maximum(h, H_MIN)
    sigma_w = 0.1 * W20
    sigma_uv = select(h < H_TRANSITION, sigma_w / (0.177 + 0.0027 * h) ** 0.4, sigma_w)
    return sigma_uv, sigma_uv, sigma_w


def scale_lengths(h):
    """Turbulence scale lengths (eqs. 2.60-2.62).

    Returns
    -------
    (L_u, L_v, L_w), each of h's shape. [m]
    """
    L_uv, _, L_w = scale_lengths_kernel(np.asarray(h, dtype=float))
    return L_uv, L_uv.copy(), L_w


@kernel
def scale_lengths_kernel(h):
    """The kernel of :func:`scale_lengths`."""
    h = np.maximum(h, H_MIN)
    low = h < H_TRANSITION
    L_uv = select(low, h / (0.177 + 0.0027 * h) ** 1.2, H_TRANSITION)
    L_w = select(low, h, H_TRANSITION)
    return L_uv, L_uv, L_w


@kernel
def dryden_gusts(s, VA, h, W20):
    """Body-axis gusts (WxB, WyB, WzB) from the filter states ``s`` (5 rows) at
    airspeed VA and altitude h. [m/s]"""
    su, sv, sw = intensities_kernel(h, W20)
    L_uv, _, L_w = scale_lengths_kernel(h)
    inv_v = 1.0 / np.maximum(VA, 1.0)
    T_uv, T_w = L_uv * inv_v, L_w * inv_v
    return (su * np.sqrt(2.0 * T_uv) * s[0],
            sv * np.sqrt(T_uv) * (_SQRT3 * s[1] + (1.0 - _SQRT3) * s[2]),
            sw * np.sqrt(T_w) * (_SQRT3 * s[3] + (1.0 - _SQRT3) * s[4]))


@kernel
def _cascade(z1, z2, e1, e2, T, dt):
    """One exact step of the white-noise-driven cascade of two unit lags
    1/(1 + T s) (the v and w filters), with unit normals e1, e2."""
    ck = dt / T
    d = np.exp(-ck)
    ak = 1.0 / T
    one_minus = -np.expm1(-2.0 * ck)  # 1 - d^2
    d2 = d * d
    # Process-noise covariance Q = P - Phi P Phi^T of the cascade,
    # P = a [[1/2, 1/4], [1/4, 1/4]], Phi = d [[1, 0], [c, 1]].
    q11 = ak * 0.5 * one_minus
    q12 = ak * (0.25 * one_minus - 0.5 * d2 * ck)
    q22 = ak * (0.25 * one_minus - d2 * (0.5 * ck * ck + 0.5 * ck))
    l11 = np.sqrt(q11)
    l21 = q12 / l11
    l22 = np.sqrt(np.maximum(q22 - l21 * l21, 0.0))
    return d * z1 + l11 * e1, d * (ck * z1 + z2) + l21 * e1 + l22 * e2


@kernel
def dryden_step(s, e, VA, h, dt):
    """The filter states (5) after one step of dt from ``s`` with unit normals
    ``e`` (5), time constants at airspeed VA and altitude h: the exact discrete
    equivalent of the white-noise-driven lags for that step."""
    L_uv, _, L_w = scale_lengths_kernel(h)
    inv_v = 1.0 / np.maximum(VA, 1.0)
    T_uv, T_w = L_uv * inv_v, L_w * inv_v
    c = dt / T_uv
    # First-order lag: x' = decay x + sqrt(var) e, var = a/2 (1 - decay^2).
    s0 = np.exp(-c) * s[0] + np.sqrt(-0.5 * (1.0 / T_uv) * np.expm1(-2.0 * c)) * e[0]
    s1, s2 = _cascade(s[1], s[2], e[1], e[2], T_uv, dt)
    s3, s4 = _cascade(s[3], s[4], e[3], e[4], T_w, dt)
    return s0, s1, s2, s3, s4


def spectra(omega, V, h, W20=W20_MODERATE):
    """Power spectral densities of eq. 2.56 in the report's convention.

    Parameters
    ----------
    omega: circular frequency, any shape. [rad/s]
    V: airspeed. [m/s]
    h: altitude. [m]

    Returns
    -------
    (Phi_u, Phi_v, Phi_w). [(m/s)^2 s/rad]
    """
    omega = np.asarray(omega, dtype=float)
    su, sv, sw = intensities(h, W20)
    Lu, Lv, Lw = scale_lengths(h)

    def lateral(sigma, L):
        x = (L * omega / V) ** 2
        return sigma**2 * (L / V) * (1.0 + 3.0 * x) / (1.0 + x) ** 2

    xu = (Lu * omega / V) ** 2
    return su**2 * (2.0 * Lu / V) / (1.0 + xu), lateral(sv, Lv), lateral(sw, Lw)


class DrydenTurbulence:
    """Dryden gusts for a batch of n aircraft.

    Parameters
    ----------
    seeds: one integer seed per aircraft, shape (n,).
    W20: wind speed at 20 ft, scalar or shape (n,); 15.4 m/s is
        'moderate'. [m/s]
    enabled: which aircraft feel turbulence, bool of shape (n,) (default all).
    block: steps of noise drawn at once per aircraft (speed only; the
        sequence does not depend on it).

    Use :meth:`gusts` for the current body-axis gusts (3, n) and
    :meth:`advance` to move the filters one step on.
    """

    def __init__(self, seeds, W20=W20_MODERATE, enabled=None, block: int | None = None):
        seeds = np.atleast_1d(np.asarray(seeds))
        if seeds.ndim != 1 or not np.issubdtype(seeds.dtype, np.integer) or np.any(seeds < 0):
            raise ParameterError(f"turbulence seeds: expected one non-negative integer per aircraft, received {seeds!r}")
        n = seeds.size
        W20 = np.broadcast_to(np.asarray(W20, dtype=float), (n,)).copy()
        if not np.all(np.isfinite(W20)) or np.any(W20 < 0):
            bad = W20[~(np.isfinite(W20) & (W20 >= 0))][0]
            raise ParameterError(
                f"turbulence W20 is {bad:g} m/s: the wind at 20 ft must be zero or positive "
                f"(15.4 m/s is 'moderate')"
            )
        self.n = n
        self.seeds = seeds.astype(np.int64)
        self.W20 = W20
        self.enabled = np.ones(n, dtype=bool) if enabled is None else np.broadcast_to(np.asarray(enabled, bool), (n,)).copy()
        self._rngs = [np.random.default_rng(int(s)) for s in self.seeds]
        self._active = np.flatnonzero(self.enabled)
        self._block = block or int(np.clip(2_000_000 // max(n, 1) // _N_NOISE, 16, 1024))
        self._buffer = np.zeros((self._block, _N_NOISE, n))
        self._next = self._block
        self.state = np.zeros((_N_NOISE, n))
        self._started = False

    def _noise(self):
        """Unit normals (5, n) for the next step, each aircraft from its own stream."""
        if self._next == self._block:
            for i in self._active:
                self._buffer[:, :, i] = self._rngs[i].standard_normal((self._block, _N_NOISE))
            self._next = 0
        e = self._buffer[self._next]
        self._next += 1
        return e

    def noise(self, steps: int) -> np.ndarray:
        """Unit normals (steps, 5, n) for the next ``steps`` steps, each
        aircraft from its own stream (the same sequence whatever ``steps``)."""
        out = np.empty((steps, _N_NOISE, self.n))
        for k in range(steps):
            out[k] = self._noise()
        return out

    def start(self, VA, h):
        """Draw the filter states from their stationary distribution at
        airspeed VA and altitude h (arrays of shape (n,))."""
        L_uv, _, L_w = scale_lengths_kernel(np.asarray(h, dtype=float))
        inv_v = 1.0 / np.maximum(VA, 1.0)
        a_uv, a_w = 1.0 / (L_uv * inv_v), 1.0 / (L_w * inv_v)
        e = self._noise()
        s = self.state
        s[0] = np.sqrt(a_uv / 2.0) * e[0]
        for a, (i1, i2) in ((a_uv, (1, 2)), (a_w, (3, 4))):
            z1 = np.sqrt(a / 2.0) * e[i1]
            s[i1] = z1
            s[i2] = 0.5 * z1 + np.sqrt(a / 8.0) * e[i2]
        s[:, ~self.enabled] = 0.0
        self._started = True

    def gusts(self, VA, h):
        """Body-axis gusts [WxB, WyB, WzB] from the current filter states,
        shape (3, n). [m/s]"""
        if not self._started:
            self.start(VA, h)
        out = np.stack(dryden_gusts(self.state, np.asarray(VA, float), np.asarray(h, float), self.W20))
        out[:, ~self.enabled] = 0.0
        return out

    def advance(self, dt: float, VA, h) -> None:
        """Move the filters on by dt with the time constants at airspeed VA
        and altitude h (shape (n,)) (the kernel :func:`dryden_step`)."""
        if not self._started:
            self.start(VA, h)
        e = self._noise()
        self.state[:] = np.stack(dryden_step(self.state, e, np.asarray(VA, float), np.asarray(h, float), dt))
        self.state[:, ~self.enabled] = 0.0
