"""Trim: equilibria of the RCAM for a batch of aircraft (section 2.4.2, B.2).

The request is airspeed VA, inertial flight-path angle gamma, ground track
chi, a steady wind W_E in FE, a turn rate (heading rate, steady in the air
mass) and optionally a failed engine. The wind geometry of figure B.8 is
solved exactly (no small-angle approximation): the ground speed V along
the required inertial direction e is the positive root of
``|V e - W_E| = VA``, and the air-relative direction ``V e - W_E`` fixes
the air-mass flight-path angle gamma_a and track chi_a that the aircraft
must fly; the crab angle is chi - psi.

The equilibrium itself is found numerically with
:func:`scipy.optimize.least_squares`, aircraft by aircraft (each distinct
request once), on the residuals of :func:`trim_residual`: a kernel that
calls the equations of motion (:func:`equations.rates`), compiled on the
numba backend and run over rows on numpy. Unknowns per aircraft: alpha, beta, phi, theta, psi,
dA, dT, dR and the throttle(s); equations: zero body and angular
accelerations relative to the air mass, the air-relative direction, and
one lateral condition (zero sideslip, zero bank or zero rudder). A solved
aircraft is kept in the user cache by the exact bytes of its solver inputs
(:class:`_TrimCache`): asked again, in this run or a later one, it is read
back, checked to be an equilibrium, and is the solve's result to the bit.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from rcam_bench.errors import ParameterError, TrimInfeasibleError, shown_number
from rcam_bench.model import backend
from rcam_bench.model import parameters as P
from rcam_bench.model.backend import kernel, select
from rcam_bench.model.equations import dynamics, rates, rotate, rotate_back, rotation_from_trig
from rcam_bench.model.signals import CONTROLS, OUTPUTS, STATES, WINDS, X

LATERAL_CONDITIONS = ("zero_sideslip", "zero_bank", "zero_rudder")
_UNKNOWNS = ("alpha", "beta", "phi", "theta", "psi", "dA", "dT", "dR", "TH")
_NZ = len(_UNKNOWNS)
_ALPHA_CL_MAX = 18.0 * P.DEG
WIND_MAX = 340.0
"""Largest steady wind a trim takes [m/s]: the speed of sound at sea level; the wind triangle of a much
larger one overflowed (1e300 m/s ended in scipy's "initial guess is outside of provided bounds")."""
_LIMITS = {a.name: a for a in P.ACTUATORS}


@dataclass(frozen=True)
class TrimResult:
    """Equilibria of a batch of n aircraft.

    Attributes
    ----------
    state: aircraft states, shape (12, n) (``signals.STATES``).
    controls: trim controls [dA, dT, dR, TH1, TH2], shape (5, n). [rad]
    wind: wind inputs [W_E, W_B] at trim, shape (6, n). [m/s]
    outputs: outputs of table 2.6, shape (21, n).
    aircraft: the batch's parameters.
    ground_speed: inertial speed V, shape (n,). [m/s]
    crab_angle: track minus heading, chi - psi, shape (n,). [rad]
    gamma_air, track_air: flight-path angle and track relative to the air
        mass, shape (n,). [rad]
    turn_rate: heading rate, shape (n,). [rad/s]
    failed_engine: 0 (none), 1 or 2, shape (n,).
    residual: largest equation residual per aircraft, shape (n,).
    feasible: within every limit, shape (n,) (always all True unless
        ``trim(..., strict=False)``).
    problems: per aircraft, the limits exceeded ("" when none).
    """

    state: np.ndarray
    controls: np.ndarray
    wind: np.ndarray
    outputs: np.ndarray
    aircraft: P.Aircraft
    ground_speed: np.ndarray
    crab_angle: np.ndarray
    gamma_air: np.ndarray
    track_air: np.ndarray
    turn_rate: np.ndarray
    failed_engine: np.ndarray
    residual: np.ndarray
    feasible: np.ndarray | None = None
    problems: list | None = None

    @property
    def n(self) -> int:
        return self.state.shape[1]

    def output(self, name: str) -> np.ndarray:
        """One output of table 2.6 by name, shape (n,)."""
        return self.outputs[OUTPUTS.index(name)]

    def take(self, index) -> TrimResult:
        """The trim points at ``index`` (int, slice or index array)."""
        idx = np.atleast_1d(np.arange(self.n)[index])
        return TrimResult(**{f.name: _take_field(getattr(self, f.name), idx) for f in fields(self)})

    @classmethod
    def concatenate(cls, points) -> TrimResult:
        """One batch of trim points made of several, in order."""
        points = list(points)
        return cls(**{f.name: _join_field([getattr(p, f.name) for p in points]) for f in fields(cls)})

    def to_dict(self, i: int = 0) -> dict:
        """Aircraft i as plain floats, SI units and radians."""
        return {
            "state": {k: float(v) for k, v in zip(STATES, self.state[:, i])},
            "controls": {k: float(v) for k, v in zip(CONTROLS, self.controls[:, i])},
            "outputs": {k: float(v) for k, v in zip(OUTPUTS, self.outputs[:, i])},
            "wind": {k: float(v) for k, v in zip(WINDS, self.wind[:, i])},
            "ground_speed": float(self.ground_speed[i]),
            "crab_angle": float(self.crab_angle[i]),
            "gamma_air": float(self.gamma_air[i]),
            "track_air": float(self.track_air[i]),
            "turn_rate": float(self.turn_rate[i]),
            "failed_engine": int(self.failed_engine[i]),
            "aircraft": {
                "mass": float(self.aircraft.mass[i]),
                "cg_chord": [float(v) for v in self.aircraft.cg_chord[:, i]],
            },
            "residual": float(self.residual[i]),
        }



def _take_field(value, idx):
    """One TrimResult field at aircraft ``idx``: arrays along their last (aircraft) axis."""
    if value is None:
        return None
    if isinstance(value, P.Aircraft):
        return value.take(idx)
    if isinstance(value, list):
        return [value[i] for i in idx]
    return value[..., idx]


def _join_field(values):
    """One TrimResult field of several batches joined, in order (None if any lacks it)."""
    if any(v is None for v in values):
        return None
    if isinstance(values[0], P.Aircraft):
        return P.Aircraft.concatenate(values)
    if isinstance(values[0], list):
        return [x for v in values for x in v]
    return np.concatenate(values, axis=-1)

def trim(
    VA=70.0,
    gamma=0.0,
    *,
    aircraft: P.Aircraft | None = None,
    mass=P.NOMINAL_MASS,
    xcg=P.NOMINAL_CG[0],
    ycg=P.NOMINAL_CG[1],
    zcg=P.NOMINAL_CG[2],
    track=0.0,
    wind_e=(0.0, 0.0, 0.0),
    turn_rate=0.0,
    altitude=1000.0,
    x_e=0.0,
    y_e=0.0,
    failed_engine=0,
    lateral: str = "zero_sideslip",
    throttle=None,
    strict: bool = True,
) -> TrimResult:
    """Trim a batch of aircraft.

    Every numeric argument may be a scalar or an array of shape (n,);
    the batch size is the largest.

    Parameters
    ----------
    VA: airspeed. [m/s]
    gamma: inertial flight-path angle, positive climbing. [rad]
    aircraft: the batch's parameters; if None, built from mass and cg with
        :meth:`Aircraft.from_chord` (mass [kg], cg [fraction of c]).
    track: ground track chi, from north. [rad]
    wind_e: steady wind in FE, shape (3,) or (3, n). [m/s]
    turn_rate: heading rate, positive to the right; the turn is steady
        relative to the air mass. [rad/s]
    altitude, x_e, y_e: position. [m]
    failed_engine: 0 (none), 1 (left) or 2 (right); a failed engine sits at
        its decayed throttle, 0.5 deg.
    lateral: the extra condition that fixes the lateral equilibrium:
        "zero_sideslip" (beta = 0), "zero_bank" (phi = 0) or
        "zero_rudder" (dR = 0).
    throttle: instead of gamma, the throttle of the working engine(s) [rad]:
        the equilibrium then finds the flight-path angle this thrust holds
        (calm air only; ``gamma`` is ignored).
    strict: raise on a limit; with False, return every solution with
        ``feasible`` False and the reason in ``problems`` where a limit is
        exceeded (for curves across the envelope).

    Returns
    -------
    :class:`TrimResult`.

    Raises
    ------
    TrimInfeasibleError: no equilibrium within the lift, thrust or control
        limits; the message names the limit.
    ParameterError: mass or cg outside table 2.1, or a non-physical request.
    """
    if lateral not in LATERAL_CONDITIONS:
        raise ParameterError(f"lateral: expected one of {LATERAL_CONDITIONS}, received {lateral!r}")
    if aircraft is None:
        aircraft = P.Aircraft.from_chord(mass, xcg, ycg, zcg)
    elif not isinstance(aircraft, P.Aircraft):
        raise ParameterError(f"trim: aircraft must be an rcam_bench Aircraft (Aircraft.from_chord(mass, xcg, ...)) "
                             f"or None, received {type(aircraft).__name__}")
    wind_e = P.real_array("trim: wind_e", wind_e, ndim=2)
    if wind_e.ndim == 0 or wind_e.shape[0] != 3:
        raise ParameterError(f"trim: wind_e: expected 3 components (north, east, down), received shape "
                             f"{wind_e.shape}")
    scalars = {
        "VA": VA, "gamma": gamma, "track": track, "turn_rate": turn_rate,
        "altitude": altitude, "x_e": x_e, "y_e": y_e, "failed_engine": failed_engine,
    }
    arrays = {k: np.atleast_1d(P.real_array(f"trim: {k}", v)) for k, v in scalars.items()}
    sizes = {a.size for a in arrays.values()} | {aircraft.n, wind_e.reshape(3, -1).shape[1]}
    n = max(sizes)
    if not sizes <= {1, n}:
        raise ParameterError(f"trim: batch arguments disagree on the number of aircraft: sizes {sorted(sizes)}")
    c = {k: np.broadcast_to(v, (n,)).astype(float) for k, v in arrays.items()}
    wind = np.broadcast_to(wind_e.reshape(3, -1), (3, n)).astype(float)
    if aircraft.n == 1 and n > 1:
        aircraft = aircraft.take(np.zeros(n, dtype=int))
    # Each message names the first aircraft at fault and its value (a batch's whole array had been printed).
    for k, v in c.items():
        P.first_bad(f"trim: {k}", v)
    if not np.all(np.isfinite(wind)):
        bad = int(np.flatnonzero(~np.isfinite(wind).all(axis=0))[0])
        raise ParameterError(f"trim: wind_e of aircraft {bad} is {wind[:, bad].tolist()} m/s; it must be finite")
    if np.any(c["VA"] <= 0):
        bad = int(np.flatnonzero(c["VA"] <= 0)[0])
        raise ParameterError(f"trim: VA of aircraft {bad} is {c['VA'][bad]:g} m/s; give a positive airspeed")
    # A track is an angle: one beyond +-180 deg is its equivalent inside (a track of 1e308 deg had trimmed with
    # sines and cosines of an argument with no digits left below 2 pi: a crab angle of 84 deg in calm air).
    c["track"] = np.where(np.abs(c["track"]) > np.pi, _wrap(c["track"]), c["track"])
    speed = np.hypot(np.hypot(wind[0], wind[1]), wind[2])  # hypot: no overflow on the way
    if np.any(speed > WIND_MAX):
        raise ParameterError(f"trim: a steady wind of {np.max(speed):.3g} m/s is beyond {WIND_MAX:g} m/s (the speed "
                             "of sound at sea level); give a wind below it")
    if np.any(np.abs(c["gamma"]) >= np.pi / 2):
        raise ParameterError("trim: |gamma| must be below 90 deg")
    failed = c["failed_engine"].astype(int)
    if not np.all(np.isin(failed, (0, 1, 2))):
        bad = int(np.flatnonzero(~np.isin(failed, (0, 1, 2)))[0])
        raise ParameterError(f"trim: failed_engine of aircraft {bad} is {failed[bad]}; it must be 0 (none), 1 or 2")
    _check_thrust_on_any_path(c["VA"], failed, aircraft)

    th_fixed = None
    if throttle is not None:
        if np.any(wind != 0):
            raise ParameterError("trim with a given throttle is for calm air: pass wind_e=(0, 0, 0)")
        th_fixed = np.atleast_1d(P.real_array("trim: throttle", throttle))
        if th_fixed.size not in (1, n):
            raise ParameterError(f"trim: throttle has {th_fixed.size} values for {n} aircraft; give one, or one per "
                                 "aircraft")
        th_fixed = np.broadcast_to(th_fixed, (n,)).copy()
        P.first_bad("trim: throttle", th_fixed, " rad")  # NaN had ended in least_squares' "initial guess" error
        c["gamma"] = np.zeros(n)
    V, gamma_a, chi_a = _wind_triangle(c["VA"], c["gamma"], c["track"], wind)
    _check_lift(c["VA"], gamma_a, c["turn_rate"], aircraft)

    args = (c["VA"], gamma_a, chi_a, c["turn_rate"], wind, failed, lateral, aircraft, th_fixed)
    z, res = _solved(_initial_guess(*args), args)
    if th_fixed is None and np.any(res > 1e-8):
        # No equilibrium: where even the least drag beats full thrust, say so
        # (the solver alone can only report its residual).
        _check_thrust(c["VA"], gamma_a, failed, aircraft)
    state, controls = _state_and_controls(z, c["VA"], c["turn_rate"], wind, failed)
    state[X["x_e"]], state[X["y_e"]], state[X["z_e"]] = c["x_e"], c["y_e"], -c["altitude"]
    problems = _check_limits(z, controls, res, c, failed, lateral, strict)
    wind6 = np.concatenate((wind, np.zeros((3, n))))
    _, y = dynamics(state, np.concatenate((controls, wind6)), aircraft, outputs=True)
    if th_fixed is not None:
        gamma_a = y[OUTPUTS.index("gamma")].copy()
        V = y[OUTPUTS.index("V")].copy()
    return TrimResult(
        state=state,
        controls=controls,
        wind=wind6,
        outputs=y,
        aircraft=aircraft,
        ground_speed=V,
        crab_angle=_wrap(c["track"] - state[5]),
        gamma_air=gamma_a,
        track_air=chi_a,
        turn_rate=c["turn_rate"],
        failed_engine=failed,
        residual=res,
        feasible=np.array([not p for p in problems]),
        problems=problems,
    )


def _solved(z0, args):
    """(z, residual): every aircraft's unknowns at equilibrium and the largest
    of its residuals, from the trim cache where an earlier run solved the same
    inputs, else solved (and kept there).

    A cached aircraft is used only when its residual, computed again here on
    numpy, is below :data:`_CHECK`: an entry that is not an equilibrium is
    solved again, whatever wrote it. Its unknowns are the bytes the solve
    gave, so a trim from the cache equals the solve bit for bit."""
    n = z0.shape[1]
    compiled = backend.default_backend() == "numba"
    keys = [_TRIMS.entry_key(_key(z0[:, i:i + 1], _take(args, i)), compiled) for i in range(n)]
    known = _TRIMS.get(keys)
    z, res = np.empty_like(z0), np.empty(n)
    hit = [i for i in range(n) if known[i] is not None]
    if hit:
        z_hit = np.column_stack([known[i][0] for i in hit])
        check = np.abs(_residual(z_hit, *_take(args, hit), compiled=False)).max(axis=0)
        for j, i in enumerate(hit):
            if check[j] <= _CHECK:
                z[:, i], res[i] = z_hit[:, j], known[i][1]
            else:
                known[i] = None
    miss = [i for i in range(n) if known[i] is None]
    if miss:
        sub = _take(args, miss)
        z_miss = z0[:, miss]
        if sub[6] != "zero_sideslip":
            # Continuation: the zero-sideslip equilibrium is a good start for
            # the others (a zero-rudder engine-out trim needs large sideslip).
            z_miss = _solve(z_miss, sub[:6] + ("zero_sideslip",) + sub[7:])
        z_miss = _solve(z_miss, sub)
        z[:, miss], res[miss] = z_miss, np.abs(_residual(z_miss, *sub)).max(axis=0)
        _TRIMS.add([(keys[i], z[:, i], float(res[i])) for i in miss if res[i] <= _STORE])
    return z, res


_CHECK = 1e-9
"""The largest residual a cached trim may show when checked (a trim is infeasible above 1e-8)."""
_STORE = 1e-10
"""The largest residual of a solve that is kept (a sound one is near 1e-16)."""


class _TrimCache:
    """Solved trims kept between runs: one document of the user cache
    (:mod:`rcam_bench.cache`) per source of the model and version of numpy,
    scipy and Python, mapping a hash of an aircraft's exact solver inputs
    (:func:`_key`, and the backend its residuals ran on) to the bytes of its
    solution and its residual. Read once per process; written when a trim
    solved something new, merged with what other processes wrote."""

    KIND = "trim"
    LIMIT = 20_000
    """Entries kept per document (the default evaluation solves about 300): the oldest go first."""

    def __init__(self):
        self.entries: dict | None = None
        self._doc = None

    def doc_key(self) -> str:
        if self._doc is None:
            import platform

            from rcam_bench import cache

            digest = hashlib.sha256(f"{cache.schema(self.KIND)} {cache.versions('numpy', 'scipy')} "
                                    f"{platform.machine()}".encode())
            cache.source_digest(sorted(Path(__file__).resolve().parent.glob("*.py")), digest)
            self._doc = digest.hexdigest()[:32]
        return self._doc

    @staticmethod
    def entry_key(solver_inputs: bytes, compiled: bool) -> str:
        return hashlib.sha256(solver_inputs + (b"numba" if compiled else b"numpy")).hexdigest()[:40]

    def _read(self) -> dict:
        from rcam_bench import cache

        payload = cache.load(self.KIND, self.doc_key())
        return payload if isinstance(payload, dict) else {}

    def get(self, keys) -> list:
        """For each key, (unknowns (9,), residual) or None."""
        if self.entries is None:
            self.entries = self._read()
        out = []
        for key in keys:
            value = self.entries.get(key)
            try:
                z, r = np.frombuffer(bytes.fromhex(value[0]), dtype="<f8"), float(value[1])
                sound = z.shape == (_NZ,) and np.isfinite(z).all() and 0.0 <= r <= _STORE
                out.append((z, r) if sound else None)
            except (TypeError, ValueError, IndexError, KeyError):  # not an entry this code wrote
                out.append(None)
        return out

    def add(self, new) -> None:
        """Keep ``new`` [(key, unknowns, residual)] with what the cache holds now."""
        if not new:
            return
        from rcam_bench import cache

        merged = self._read()
        merged.update(self.entries or {})
        for key, z, r in new:
            merged.pop(key, None)
            merged[key] = [np.ascontiguousarray(z, dtype="<f8").tobytes().hex(), r]
        for key in list(merged)[:max(0, len(merged) - self.LIMIT)]:
            del merged[key]
        self.entries = merged
        cache.store(self.KIND, self.doc_key(), merged)


_TRIMS = _TrimCache()


def _solve(z0, args):
    """Least-squares solve of each aircraft on its own.

    One solve per aircraft, never one of the whole batch: a batched solve
    shares its trust region and its iterations across aircraft, so an
    aircraft's trim would change in its last bits with the batch it is in,
    and every flight after it with that. Aircraft by aircraft, a trim (and
    so an evaluation) is bit-identical whatever the batch. Aircraft asked
    the same (the same guess and every argument the same, to the bit) are
    solved once: the solve is deterministic, so no bit changes (the
    evaluation's 47 margin aircraft are one solve).
    """
    n = z0.shape[1]
    if n > 1:
        solved: dict[bytes, np.ndarray] = {}
        columns = []
        for i in range(n):
            one = _take(args, i)
            key = _key(z0[:, i:i + 1], one)
            if key not in solved:
                solved[key] = _solve(z0[:, i:i + 1], one)[:, 0]
            columns.append(solved[key])
        return np.column_stack(columns)
    import scipy.optimize  # here: a run whose trims all come from the cache never imports it (0.3-0.5 s)

    compiled = backend.default_backend() == "numba"  # asked once per solve, not at each of its ~50 residuals
    sol = scipy.optimize.least_squares(
        lambda z: _residual(z.reshape(1, _NZ).T, *args, compiled=compiled).T.ravel(),
        z0.T.ravel(),
        method="trf",
        xtol=1e-15,
        ftol=1e-15,
        gtol=1e-15,
        max_nfev=200,
    )
    return sol.x.reshape(1, _NZ).T


def _key(z0, args) -> bytes:
    """The exact bytes of one aircraft's solver inputs: equal keys, equal solves."""
    parts = [z0.tobytes()]
    for a in args:
        if isinstance(a, P.Aircraft):
            parts += [getattr(a, f.name).tobytes() for f in fields(a)]
        elif isinstance(a, np.ndarray):
            parts.append(a.dtype.str.encode() + a.tobytes())
        else:
            parts.append(repr(a).encode())
    return b"".join(len(p).to_bytes(8, "little") + p for p in parts)


def _take(args, i):
    """The solver arguments of aircraft i alone (an int), or of the aircraft of a list of indices."""
    out = []
    for a in args:
        if isinstance(a, P.Aircraft):
            out.append(a.take([i] if isinstance(i, int) else i))
        elif isinstance(a, np.ndarray):
            out.append(a[..., i:i + 1] if isinstance(i, int) else a[..., i])
        else:
            out.append(a)
    return tuple(out)


def _wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _wind_triangle(VA, gamma, track, wind):
    """Exact solution of figure B.8: ground speed and air-relative direction."""
    e = np.stack((np.cos(gamma) * np.cos(track), np.cos(gamma) * np.sin(track), -np.sin(gamma)))
    ew = np.sum(e * wind, axis=0)
    disc = ew**2 - np.sum(wind * wind, axis=0) + VA**2
    V = ew + np.sqrt(np.maximum(disc, 0.0))
    bad = (disc < 0) | (V <= 0)
    if bad.any():
        # Where VA**2 underflowed (VA below 1e-154 m/s, in a calm the ground speed is VA, which had
        # been refused as a wind too strong), the same triangle in units of its largest speed.
        scale = np.maximum(np.maximum(np.abs(ew), np.sqrt(np.sum(wind * wind, axis=0))), VA)[bad]
        d = (ew[bad] / scale) ** 2 - np.sum((wind[:, bad] / scale) ** 2, axis=0) + (VA[bad] / scale) ** 2
        V[bad] = ew[bad] + scale * np.sqrt(np.maximum(d, 0.0))
        bad[bad] = (d < 0) | (V[bad] <= 0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise TrimInfeasibleError(
            f"aircraft {i}: the wind {np.linalg.norm(wind[:, i]):.3g} m/s is too strong for VA {VA[i]:.3g} m/s "
            "to hold the requested ground track: raise VA or reduce the wind",
            ("wind",),
        )
    va_e = V * e - wind
    return V, np.arcsin(np.clip(-va_e[2] / VA, -1, 1)), np.arctan2(va_e[1], va_e[0])


def _check_lift(VA, gamma_a, turn_rate, aircraft):
    """Reject requests whose lift exceeds CLmax before solving."""
    load = np.cos(gamma_a) * np.hypot(1.0, VA * turn_rate / P.G)  # sqrt(1 + x^2) that does not overflow
    with np.errstate(divide="ignore", over="ignore"):  # a vanishing airspeed needs an infinite CL: refused below
        cl_req = aircraft.mass * P.G * load / (0.5 * P.RHO * VA**2 * P.S_WING)
    bad = cl_req > P.CL_MAX
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        v_stall = stall_speed(aircraft.mass[i], load[i])
        raise TrimInfeasibleError(
            f"aircraft {i}: lift limit: VA {shown_number(VA[i], 1)} m/s needs CL {shown_number(cl_req[i], 2)} > CLmax {P.CL_MAX}; "
            f"the stall speed for {aircraft.mass[i]:.0f} kg at this load factor is {shown_number(v_stall, 1)} m/s",
            ("CLmax",),
        )


def _full_thrust(failed):
    """Full thrust of the working engines [N], and a throttle's upper limit [rad]."""
    th_max = next(a.max for a in P.ACTUATORS if a.name == "TH1")
    return np.where(failed > 0, 1.0, 2.0) * th_max * P.THRUST_PER_RAD, th_max


def _check_thrust_on_any_path(VA, failed, aircraft):
    """Reject, before anything is computed from it, an airspeed that full thrust
    cannot hold on any flight path: drag at its least (CD0) beyond full thrust
    plus the whole weight (a vertical dive). Compared as airspeeds, which
    cannot overflow where the drag of an absurd airspeed would."""
    thrust, _ = _full_thrust(failed)
    v_any = np.sqrt((thrust + aircraft.mass * P.G) / (0.5 * P.RHO * P.S_WING * P.CD0))
    bad = VA > v_any
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise TrimInfeasibleError(
            f"aircraft {i}: thrust limit: VA {VA[i]:.6g} m/s is beyond what full thrust holds on any flight path "
            f"(at most {v_any[i]:.0f} m/s even diving vertically, with the drag at CD0 {P.CD0} alone); give an "
            "airspeed it can fly (the approach flies 70-90 m/s)",
            ("TH1 max", "TH2 max"),
        )


def _check_thrust(VA, gamma_a, failed, aircraft):
    """Reject requests whose drag at its least (CD0) exceeds full thrust,
    once the solver found no equilibrium (it can only report a residual)."""
    thrust, th_max = _full_thrust(failed)
    need = 0.5 * P.RHO * VA**2 * P.S_WING * P.CD0 + aircraft.mass * P.G * np.sin(gamma_a)
    bad = need > thrust
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        v_max = np.sqrt(max(thrust[i] - aircraft.mass[i] * P.G * np.sin(gamma_a[i]), 0.0)
                        / (0.5 * P.RHO * P.S_WING * P.CD0))
        raise TrimInfeasibleError(
            f"aircraft {i}: thrust limit: VA {VA[i]:.1f} m/s needs at least {need[i] / 1e3:.0f} kN (drag at CD0 "
            f"{P.CD0} alone) > full thrust {thrust[i] / 1e3:.0f} kN (TH1 and TH2 max "
            f"{np.degrees(th_max):.0f} deg): beyond what full thrust can hold; at this flight-path angle it holds "
            f"at most about {v_max:.0f} m/s",
            ("TH1 max", "TH2 max"),
        )


def _initial_guess(VA, gamma_a, chi_a, turn_rate, wind, failed, lateral, aircraft, th_fixed=None):
    n = VA.size
    phi = np.arctan(VA * turn_rate / P.G)
    qbar_s = 0.5 * P.RHO * VA**2 * P.S_WING
    cl = aircraft.mass * P.G * np.cos(gamma_a) / np.cos(phi) / qbar_s
    alpha = np.minimum(P.ALPHA0 + (cl + 0.3) / P.CL_ALPHA_WB, 14.0 * P.DEG)
    drag = qbar_s * 0.2 + aircraft.mass * P.G * np.sin(gamma_a)
    th = np.clip(drag / P.THRUST_PER_RAD / np.where(failed > 0, 1.0, 2.0), 0.6 * P.DEG, 12 * P.DEG)
    z = np.zeros((_NZ, n))
    z[0], z[2], z[3], z[4] = alpha, phi, gamma_a + alpha, chi_a
    z[6], z[8] = -8.0 * P.DEG, th if th_fixed is None else th_fixed
    return z


@kernel
def trim_state(z, VA, turn_rate, wind, failed, x, c):
    """The state ``x`` (12) and controls ``c`` (5) of the trim unknowns ``z``
    (9) at airspeed VA, heading rate ``turn_rate``, wind (3) in FE and failed
    engine (0, 1, 2); returns R_BV (nine entries), the air velocity and the
    wind in FB. Per aircraft compiled, over rows with numpy."""
    alpha, beta, phi, theta, psi = z[0], z[1], z[2], z[3], z[4]
    cph, sph, cth, sth = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    va0, va1, va2 = VA * (np.cos(alpha) * np.cos(beta)), VA * np.sin(beta), VA * (np.sin(alpha) * np.cos(beta))
    R = rotation_from_trig(cph, sph, cth, sth, np.cos(psi), np.sin(psi))
    wb0, wb1, wb2 = rotate(R, wind[0], wind[1], wind[2])
    x[0], x[1], x[2] = turn_rate * -sth, turn_rate * (sph * cth), turn_rate * (cph * cth)
    x[3], x[4], x[5] = phi, theta, psi
    x[6], x[7], x[8] = va0 + wb0, va1 + wb1, va2 + wb2
    x[9], x[10], x[11] = 0.0, 0.0, 0.0
    c[0], c[1], c[2] = z[5], z[6], z[7]
    c[3] = select(failed == 1, P.ENGINE_FAILURE_THROTTLE, z[8])
    c[4] = select(failed == 2, P.ENGINE_FAILURE_THROTTLE, z[8])
    return R, (va0, va1, va2), (wb0, wb1, wb2)


@kernel
def trim_residual(z, VA, gamma_a, chi_a, turn_rate, wind, failed, lateral, fixed, th_fixed, prm, x, c, w, xdot, res):
    """The trim equations' residuals ``res`` (9) at unknowns ``z`` (9): zero
    body and angular accelerations relative to the air mass, the air-relative
    direction (or, with a given throttle ``th_fixed`` where ``fixed``, that
    throttle), and the lateral condition ``lateral`` (0 zero sideslip, 1
    zero bank, 2 zero rudder). ``x``, ``c``, ``w``, ``xdot``: working memory."""
    R, va_b, wb = trim_state(z, VA, turn_rate, wind, failed, x, c)
    w[0], w[1], w[2] = wind[0], wind[1], wind[2]
    w[3], w[4], w[5] = 0.0, 0.0, 0.0
    rates(x, c, w, prm, xdot, xdot, False)
    p, q, r = x[0], x[1], x[2]
    # Air-relative acceleration in FB: d(va_B)/dt = dV_B/dt + omega x (R_BV W_E).
    res[0], res[1], res[2] = xdot[0] * 10.0, xdot[1] * 10.0, xdot[2] * 10.0
    res[3] = xdot[6] + (q * wb[2] - r * wb[1])
    res[4] = xdot[7] + (r * wb[0] - p * wb[2])
    res[5] = xdot[8] + (p * wb[1] - q * wb[0])
    ve0, ve1, ve2 = rotate_back(R, va_b[0], va_b[1], va_b[2])  # the air velocity in FE
    # The flight-path angle is given, or (with a given throttle) free.
    res[6] = select(fixed, z[8] - th_fixed, -ve2 / VA - np.sin(gamma_a))
    res[7] = (ve1 * np.cos(chi_a) - ve0 * np.sin(chi_a)) / VA
    res[8] = select(lateral == 0, z[1], select(lateral == 1, z[2], z[7]))


@kernel
def trim_residual_columns(z, VA, gamma_a, chi_a, turn_rate, wind, failed, lateral, fixed, th_fixed, prm, res):
    """:func:`trim_residual` aircraft by aircraft (what numba compiles)."""
    x, c, w, xdot = np.empty(12), np.empty(5), np.empty(6), np.empty(12)
    for a in range(z.shape[1]):
        trim_residual(z[:, a], VA[a], gamma_a[a], chi_a[a], turn_rate[a], wind[:, a], failed[a], lateral, fixed,
                      th_fixed[a], prm[:, a], x, c, w, xdot, res[:, a])


def _state_and_controls(z, VA, turn_rate, wind, failed):
    n = VA.size
    state, controls = np.empty((len(STATES), n)), np.empty((len(CONTROLS), n))
    trim_state(z, VA, turn_rate, wind, failed, state, controls)
    return state, controls


def _residual(z, VA, gamma_a, chi_a, turn_rate, wind, failed, lateral, aircraft, th_fixed=None, compiled=None):
    """The residuals (9, n) of unknowns z (9, n), compiled or on numpy (None: the default backend's)."""
    n = VA.size
    z = np.ascontiguousarray(z, dtype=float)
    wind = backend.kernel_input(wind)
    prm = aircraft.packed_for(n)
    fixed, th = th_fixed is not None, np.zeros(n) if th_fixed is None else np.ascontiguousarray(th_fixed, float)
    code = LATERAL_CONDITIONS.index(lateral)
    res = np.empty((_NZ, n))
    if backend.default_backend() == "numba" if compiled is None else compiled:
        backend.compiled("trim_residual_columns")(z, VA, gamma_a, chi_a, turn_rate, wind, failed, code, fixed, th, prm,
                                                  res)
    else:
        x, c, w, xdot = np.empty((12, n)), np.empty((5, n)), np.empty((6, n)), np.empty((12, n))
        trim_residual(z, VA, gamma_a, chi_a, turn_rate, wind, failed, code, fixed, th, prm, x, c, w, xdot, res)
    return res


def _check_limits(z, controls, res, c, failed, lateral, strict=True):
    problems = []
    per_aircraft = [""] * z.shape[1]
    n = z.shape[1]
    for i in range(n):
        first = len(problems)
        where = f"aircraft {i} (VA {c['VA'][i]:.1f} m/s, gamma {np.degrees(c['gamma'][i]):.2f} deg)"
        if res[i] > 1e-8:
            message = (
                f"{where}: no equilibrium found: the best point the solver reached leaves a residual of "
                f"{res[i]:.2e}; for a '{lateral}' trim there may be none (try another lateral condition)"
            )
            problems.append((message, "no equilibrium"))
            per_aircraft[i] = message
            continue
        if z[0, i] > _ALPHA_CL_MAX:
            problems.append((f"{where}: lift limit: alpha {np.degrees(z[0, i]):.1f} deg is past CLmax at 18 deg", "CLmax"))
        for j, name in enumerate(CONTROLS):
            if name in ("TH1", "TH2") and failed[i] == j - 2:
                continue
            lim = _LIMITS[name]
            val = controls[j, i]
            if val > lim.max + 1e-9:
                what = "thrust limit" if name.startswith("TH") else f"{name} limit"
                hint = "; the flight-path angle is beyond what full thrust can hold" if name.startswith("TH") else ""
                problems.append(
                    (f"{where}: {what}: needs {name} {np.degrees(val):.2f} deg > max {np.degrees(lim.max):.1f} deg{hint}",
                     f"{name} max")
                )
            elif val < lim.min - 1e-9:
                what = "idle thrust limit" if name.startswith("TH") else f"{name} limit"
                hint = "; the descent is steeper than idle thrust allows" if name.startswith("TH") else ""
                problems.append(
                    (f"{where}: {what}: needs {name} {np.degrees(val):.2f} deg < min {np.degrees(lim.min):.1f} deg{hint}",
                     f"{name} min")
                )
        per_aircraft[i] = "; ".join(p for p, _ in problems[first:])
    if problems and strict:
        shown = "; ".join(p for p, _ in problems[:3])
        more = f"; and {len(problems) - 3} more" if len(problems) > 3 else ""
        raise TrimInfeasibleError(f"trim infeasible: {shown}{more}", tuple(k for _, k in problems))
    return per_aircraft


def stall_speed(mass, load_factor=1.0):
    """Airspeed at which the lift needed at ``load_factor`` equals CLmax (2.75,
    figure 2.8). [m/s]"""
    return np.sqrt(np.asarray(mass) * P.G * load_factor / (0.5 * P.RHO * P.S_WING * P.CL_MAX))
