"""Control design against rcam-bench's own linear models.

A controller designer's view of the plant: the RCAM linearised about a
trim point (:func:`rcam_bench.model.linearize.linearize`, the same
equations of motion the evaluation flies), with the actuator and engine
lags of table 2.3 in series, both throttles driven together, and the path
errors of the evaluation as outputs. Everything here returns
python-control systems with named signals, so a design is ordinary
python-control work: ``control.lqr``, ``control.feedback``,
``control.stability_margins``, Bode plots.

Conventions: the plant is linearised on a northbound track (course 000),
so the lateral path error ``e_lat`` is the east position y and the
vertical error ``e_vert`` is minus the down position z. Every signal is a
deviation from the trim point, in SI units and radians. Inputs are the
controller's increments [dA, dT, dR, TH], TH being the common increment
of both throttles (the evaluation's throttle loop group).

Example::

    from rcam_bench import design
    P = design.plant(design.linear_model(VA=80.0))
    K = ...                       # a controller from P's outputs to its inputs
    design.loop_margins(P, K)     # gain, phase and delay margin per loop group
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rcam_bench.evaluation.scenarios import LOOP_GROUPS as EVALUATION_GROUPS
from rcam_bench.model import parameters as P_
from rcam_bench.model.backend import clamp
from rcam_bench.model.linearize import LinearModel, linearize
from rcam_bench.model.trim import trim

if TYPE_CHECKING:  # python-control is imported where a design uses it: a flight needs only the helpers below
    import control

INPUTS = ("dA", "dT", "dR", "TH")
"""Plant inputs: aileron, tailplane, rudder, both throttles together. [rad]"""

OUTPUTS = ("q", "nz", "VA", "V", "beta", "p", "r", "phi", "chi", "gamma", "e_lat", "e_vert")
"""Plant outputs: the measured signals a design needs (gamma = -asin(wV/V)),
and the path errors (positive right of and above the path). SI, radians."""

RIGID_STATES = ("p", "q", "r", "phi", "theta", "psi", "u_b", "v_b", "w_b", "y_e", "z_e")
"""Rigid-body states kept (the along-track position x_e does not feed back)."""

FREQUENCY_POINTS = 4000
"""Frequencies on which loop margins are computed (log-spaced from 1e-3 rad/s)."""

LOOP_GROUPS = {group: channels[0] if len(channels) == 1 else "TH" for group, channels in EVALUATION_GROUPS.items()}
"""The evaluation's gain-margin loop groups and the plant input each scales
("TH": both throttles together)."""


def linear_model(VA: float = 80.0, gamma: float = 0.0, mass: float = P_.NOMINAL_MASS,
                 xcg: float = P_.NOMINAL_CG[0], turn_rate: float = 0.0, altitude: float = 1000.0) -> LinearModel:
    """The RCAM linearised (central differences) about a northbound trim."""
    point = trim(VA, gamma, mass=mass, xcg=xcg, track=0.0, turn_rate=turn_rate, altitude=altitude)
    return linearize(point)


def plant(model: LinearModel, actuators: bool = True) -> control.StateSpace:
    """The design plant: rigid body, actuator and engine lags, path errors.

    Parameters
    ----------
    model: a :class:`LinearModel` from :func:`linear_model` (northbound).
    actuators: put the first-order actuator and engine lags of table 2.3
        in series with the rigid body (rate and position limits are not
        linear and are left to simulation).

    Returns
    -------
    A python-control state-space system, inputs :data:`INPUTS`, outputs
    :data:`OUTPUTS`.
    """
    rigid = model.select(states=RIGID_STATES, inputs=("dA", "dT", "dR", "TH1", "TH2"))
    # Both throttles together: one input that drives TH1 and TH2 alike.
    to_four = np.zeros((5, 4))
    to_four[0, 0] = to_four[1, 1] = to_four[2, 2] = to_four[3, 3] = to_four[4, 3] = 1.0
    A, B = rigid.A, rigid.B @ to_four
    out = model.select(states=RIGID_STATES, inputs=("dA", "dT", "dR", "TH1", "TH2"),
                       outputs=("q", "nz", "VA", "V", "beta", "p", "r", "phi", "chi", "gamma"))
    C = np.vstack((out.C, np.eye(len(RIGID_STATES))[[RIGID_STATES.index("y_e")]],
                   -np.eye(len(RIGID_STATES))[[RIGID_STATES.index("z_e")]]))
    D = np.vstack((out.D @ to_four, np.zeros((2, 4))))
    states = list(RIGID_STATES)
    if actuators:
        tau = np.array([P_.ACTUATORS[i].tau for i in (0, 1, 2, 3)])
        na = tau.size
        # x_a' = (u - x_a) / tau; the rigid body is driven by x_a.
        A = np.block([[A, B], [np.zeros((na, A.shape[0])), -np.diag(1.0 / tau)]])
        B = np.vstack((np.zeros((len(RIGID_STATES), na)), np.diag(1.0 / tau)))
        C = np.hstack((C, D))
        D = np.zeros((C.shape[0], na))
        states += [f"{u}_act" for u in INPUTS]
    import control

    return control.ss(A, B, C, D, states=states, inputs=list(INPUTS), outputs=list(OUTPUTS), name="rcam-design")


def static(matrix, inputs=None, outputs=None) -> control.StateSpace:
    """A static gain matrix as a state-space system (no states)."""
    import control

    matrix = np.atleast_2d(np.asarray(matrix, dtype=float))
    return control.ss(np.zeros((0, 0)), np.zeros((0, matrix.shape[1])), np.zeros((matrix.shape[0], 0)), matrix,
                      inputs=inputs, outputs=outputs)


def rows(names, of) -> np.ndarray:
    """Selection matrix picking the named signals out of the tuple ``of``."""
    sel = np.zeros((len(names), len(of)))
    for i, n in enumerate(names):
        sel[i, of.index(n)] = 1.0
    return sel


@dataclass(frozen=True)
class LoopMargins:
    """Stability margins of one loop broken at a plant input, the others closed.

    gain_low/gain_high: the gain factors (below and above 1) at which the
    loop loses stability (0 and inf when none); phase: the smallest phase
    margin [deg] and its crossover [rad/s]; delay: the smallest delay
    margin, phase margin over crossover frequency [s].
    """

    loop: str
    gain_low: float
    gain_high: float
    phase: float
    crossover: float
    delay: float

    def to_dict(self) -> dict:
        return {"loop": self.loop, "gain_low": self.gain_low, "gain_high": self.gain_high,
                "phase_deg": self.phase, "crossover": self.crossover, "delay": self.delay}


def closed_loop(plant_sys: control.StateSpace, controller: control.StateSpace) -> control.StateSpace:
    """u = u_ext + K y around the plant (positive feedback: K carries its own signs)."""
    import control

    return control.feedback(plant_sys, controller, sign=+1)


def broken_loop(plant_sys: control.StateSpace, controller: control.StateSpace, channel: str) -> control.StateSpace:
    """Loop transfer L(s) at plant input ``channel`` with every other loop closed,
    in the negative-feedback convention of :func:`control.stability_margins`."""
    j = INPUTS.index(channel)
    cut = np.eye(len(INPUTS))
    cut[j, j] = 0.0
    others = static(cut) * controller
    cl = closed_loop(plant_sys, others)
    return -(controller[j, :] * cl[:, j])


def loop_margins(plant_sys: control.StateSpace, controller: control.StateSpace, groups=None) -> list[LoopMargins]:
    """Gain, phase and delay margins of each loop group (default :data:`LOOP_GROUPS`)."""
    import control

    found = []
    for loop, channel in (groups or LOOP_GROUPS).items():
        L = broken_loop(plant_sys, controller, channel)
        # On a dense frequency grid (to the Nyquist frequency of a sampled
        # loop): python-control's polynomial margins lose accuracy on loops
        # of some 50 states, its frequency-response ones do not.
        top = np.pi / L.dt * 0.999 if L.isdtime(strict=True) else 1e3
        F = control.frd(L, np.logspace(-3, np.log10(top), FREQUENCY_POINTS))
        with np.errstate(all="ignore"):
            gm, pm, _sm, _wpc, wgc, _wms = control.stability_margins(F, returnall=True)
        gm = np.atleast_1d(gm)
        gm = gm[np.isfinite(gm) & (gm < 1e6)]  # larger: numerically infinite
        low = float(gm[gm < 1.0].max()) if np.any(gm < 1.0) else 0.0
        high = float(gm[gm > 1.0].min()) if np.any(gm > 1.0) else float("inf")
        pm, wgc = np.atleast_1d(pm), np.atleast_1d(wgc)
        if pm.size:
            pm_wrapped = np.mod(pm + 180.0, 360.0) - 180.0
            k = int(np.argmin(pm_wrapped))
            delays = np.where(wgc > 0, np.radians(np.maximum(pm_wrapped, 0.0)) / np.maximum(wgc, 1e-12), np.inf)
            found.append(LoopMargins(loop, low, high, float(pm_wrapped[k]), float(wgc[k]), float(delays.min())))
        else:
            found.append(LoopMargins(loop, low, high, float("inf"), 0.0, float("inf")))
    return found


def crossover_gain(loop_unit: control.StateSpace, frequency: float) -> float:
    """The gain that puts the crossover of ``loop_unit`` (the loop at unit
    gain) at ``frequency`` [rad/s]: 1/|L(j w)|."""
    return 1.0 / float(np.abs(loop_unit(1j * frequency)).squeeze())


def is_stable(sys: control.StateSpace, tolerance: float = 1e-9) -> bool:
    """All poles in the open left half-plane, or inside the unit circle for a
    sampled system (beyond ``tolerance``)."""
    if sys.isdtime(strict=True):
        return bool(np.all(np.abs(sys.poles()) < 1.0 - tolerance))
    return bool(np.all(np.real(sys.poles()) < -tolerance))


clip = clamp
"""``clip(x, lo, hi)``: the kernels' :func:`~rcam_bench.model.backend.clamp`,
``np.minimum(np.maximum(x, lo), hi)``. It gives np.clip's values for floats,
NaN kept (only a zero equal to a zero bound of the other sign may keep its
own sign), without np.clip's Python-level dispatch, which costs twice the
arithmetic on the few-aircraft arrays of a controller step."""


def cached_design(source, compute, name: str = "design") -> dict:
    """A controller's design numbers, computed once per source and installation.

    A design (gains, feed-forwards, filter matrices) is a constant of its
    controller file and of the model it was designed on, but computing it
    means importing python-control (about a second) and a second or so of
    trims and loop closures, at every reset of every run. This keeps
    ``compute()``'s result (a JSON document: dicts, lists, floats) in the
    user cache (:mod:`rcam_bench.cache`, kind "design"), keyed by the bytes
    of the file ``source`` (a controller passes ``__file__``), of every
    source file of rcam-bench, and the versions of Python, numpy, scipy and
    python-control. A stale, corrupt or unreadable entry is recomputed;
    where the cache cannot be written every reset computes. An isolated
    controller reads the scorer's cache and writes only its private folder
    (:data:`rcam_bench.cache.READ_ONLY`). A computed design is returned
    through JSON, as a cached one is, so both give a flight the same floats.
    """
    from rcam_bench import cache

    digest = cache.source_digest([Path(source)])
    digest.update(f"{name} {cache.versions('numpy', 'scipy', 'control')}".encode())
    cache.source_digest(sorted(cache.PACKAGE.rglob("*.py")), digest)
    return cache.cached("design", digest.hexdigest()[:32], compute)[0]


def ground_speed(m) -> np.ndarray:
    """Horizontal inertial speed from the measurements uV and vV. [m/s]"""
    return np.hypot(m["uV"], m["vV"])


def flight_path_angle(m) -> np.ndarray:
    """Inertial flight-path angle from the measurements wV and V, positive up. [rad]"""
    return -np.arcsin(clip(m["wV"] / np.maximum(m["V"], 1.0), -1.0, 1.0))


class PathPreview:
    """The path ahead of each aircraft, from its flight plan.

    A thin convenience over the contract: ``info.flight_plan.at(r["s"] + d)``
    is the path ``d`` metres ahead (rcam_bench.flightplan), and this turns a
    look-ahead time into that distance at the current ground speed and reads
    the curvatures there (``info.flight_plan.curvature``). A
    controller may anticipate the turn and the pitch-over this way, as a
    flight-management system anticipates the turns of its flight plan.

    Parameters
    ----------
    flight_plan: ``info.flight_plan`` (a BatchPlan), or None for a flight
        without a path (every rate ahead is then the current reference's).
    """

    def __init__(self, flight_plan=None):
        self.plan = flight_plan
        self._radius = np.array([np.inf]) if flight_plan is None else np.array(
            [next((seg.radius for seg in p.segments if seg.kind == "turn"), np.inf) for p in flight_plan.plans])

    @property
    def turn_radius(self) -> np.ndarray:
        """Radius of the first turn in each aircraft's plan (inf without one). [m]"""
        return self._radius.copy()

    def ahead(self, m, r, lead, v_ground=None) -> tuple[np.ndarray, np.ndarray]:
        """(chi_dot, gamma_dot) of the path ``lead`` seconds ahead at the
        current ground speed (``v_ground``, :func:`ground_speed` of ``m``
        unless a step that has it already passes it). [rad/s]"""
        if self.plan is None:
            return r["chi_dot_ref"], r["gamma_dot_ref"]
        v_ground = ground_speed(m) if v_ground is None else v_ground
        curvature_h, curvature_v = self.plan.curvature(r["s"] + v_ground * lead)
        return curvature_h * v_ground, curvature_v * v_ground / np.cos(r["gamma_ref"])


class ShearSpeedTarget:
    """An airspeed target that lets a windshear's fast wind changes through on the descent.

    On the descent (gamma_ref < 0) the target follows a band-pass of the
    along-track wind (tailwind = ground speed - VA cos(gamma), filtered
    between ``fast`` and ``slow`` seconds) by the fraction ``fraction``,
    so an autothrottle does not buy the energy a dying tailwind will give
    back, nor throw away what a dying headwind takes (the idea of
    "ground speed mini" autothrottles). A steady wind passes the filter
    and the target returns to VA_ref; elsewhere the target is VA_ref.
    """

    def __init__(self, fraction: float = 0.8, fast: float = 3.0, slow: float = 60.0):
        self.fraction, self.fast, self.slow = fraction, fast, slow
        self._w_fast = self._w_slow = None

    def reset(self, n: int) -> None:
        self._w_fast = self._w_slow = None

    def __call__(self, m, r, dt: float, v_ground=None, gamma=None) -> np.ndarray:
        """The target now; ``v_ground`` and ``gamma`` are :func:`ground_speed` and
        :func:`flight_path_angle` of ``m``, computed here unless passed. [m/s]"""
        v_ground = ground_speed(m) if v_ground is None else v_ground
        gamma = flight_path_angle(m) if gamma is None else gamma
        w_tail = v_ground - m["VA"] * np.cos(gamma)
        if self._w_fast is None:
            self._w_fast, self._w_slow = w_tail.copy(), w_tail.copy()
        self._w_fast = self._w_fast + (w_tail - self._w_fast) * (dt / self.fast)
        self._w_slow = self._w_slow + (w_tail - self._w_slow) * (dt / self.slow)
        descent = r["gamma_ref"] < 0.0
        return r["VA_ref"] - np.where(descent, self.fraction * (self._w_fast - self._w_slow), 0.0)
