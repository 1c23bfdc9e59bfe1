"""Linear models of the RCAM about a trim point (section B.2.3) and their modes.

The Jacobians of :func:`equations.dynamics` are taken numerically, every
perturbation of the states and inputs flown as one batch of aircraft in a
single call. Two methods:

- ``"central"`` (default): central differences with small steps, an
  accurate linearisation.
- ``"report"``: the report's own one-sided differences with a step of 0.1
  (rad, rad/s, m/s) from trim. It reproduces tables C.3 and 4.1, odd
  entries included (NOTES.md: the gravity terms and the q-dot entries in
  the p and r columns are artefacts of that step).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from rcam_bench.errors import ParameterError, real, shown_text, whole
from rcam_bench.model.equations import check_finite, dynamics
from rcam_bench.model.signals import (
    INPUTS,
    LATERAL_INPUTS,
    LATERAL_OUTPUTS,
    LATERAL_STATES,
    LONGITUDINAL_INPUTS,
    LONGITUDINAL_OUTPUTS,
    LONGITUDINAL_STATES,
    OUTPUTS,
    STATES,
)
from rcam_bench.model.trim import TrimResult

if TYPE_CHECKING:  # imported by LinearModel.ss, the one place that uses it (a second to import)
    import control

METHODS = ("central", "report")
RIGID_BODY_STATES = STATES[:9]
"""The states that act on the dynamics (positions act on nothing)."""


@dataclass(frozen=True)
class Mode:
    """One mode of a linear model.

    Attributes
    ----------
    name: "short period", "phugoid", "dutch roll", "roll", "spiral",
        "heading" (the r -> psi integrator) or a descriptive fallback.
    real, imag: the eigenvalue (imag >= 0; a complex pair is one mode). [rad/s]
    damping: -real/|eigenvalue| (None for a zero eigenvalue). [-]
    frequency: natural frequency |eigenvalue|. [rad/s]
    time_constant: -1/real (None for a zero eigenvalue). [s]
    """

    name: str
    real: float
    imag: float
    damping: float | None
    frequency: float
    time_constant: float | None

    @property
    def eigenvalue(self) -> complex:
        return complex(self.real, self.imag)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "real": self.real,
            "imag": self.imag,
            "damping": self.damping,
            "frequency": self.frequency,
            "time_constant": self.time_constant,
        }


@dataclass(frozen=True)
class LinearModel:
    """x' = A x + B u, y = C x + D u about a trim point, with named signals.

    Attributes
    ----------
    A, B, C, D: the matrices.
    states, inputs, outputs: signal names of their rows and columns.
    trim: the trim point (one aircraft).
    method: "central" or "report".
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    trim: TrimResult
    method: str

    def ss(self, name: str = "rcam") -> control.StateSpace:
        """The model as a python-control state-space system with signal names."""
        import control

        return control.ss(
            self.A, self.B, self.C, self.D,
            states=list(self.states), inputs=list(self.inputs), outputs=list(self.outputs), name=name,
        )

    def select(self, states=None, inputs=None, outputs=None) -> LinearModel:
        """The sub-model on the named states, inputs and outputs (in the order given)."""
        s = self.states if states is None else tuple(states)
        i = self.inputs if inputs is None else tuple(inputs)
        o = self.outputs if outputs is None else tuple(outputs)
        si, ii, oi = (_indices(a, b, kind) for a, b, kind in ((self.states, s, "state"), (self.inputs, i, "input"), (self.outputs, o, "output")))
        return LinearModel(
            A=self.A[np.ix_(si, si)], B=self.B[np.ix_(si, ii)], C=self.C[np.ix_(oi, si)], D=self.D[np.ix_(oi, ii)],
            states=s, inputs=i, outputs=o, trim=self.trim, method=self.method,
        )

    def longitudinal(self) -> LinearModel:
        """States q, theta, u_b, w_b; tailplane, throttles and longitudinal winds."""
        return self.select(LONGITUDINAL_STATES, LONGITUDINAL_INPUTS, LONGITUDINAL_OUTPUTS)

    def lateral(self) -> LinearModel:
        """States p, r, phi, psi, v_b; aileron, rudder, throttles and lateral winds."""
        return self.select(LATERAL_STATES, LATERAL_INPUTS, LATERAL_OUTPUTS)

    def modes(self) -> list[Mode]:
        """Modes of the rigid-body dynamics (position states excluded)."""
        return modes(self)

    def to_dict(self) -> dict:
        return {
            "states": list(self.states),
            "inputs": list(self.inputs),
            "outputs": list(self.outputs),
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "C": self.C.tolist(),
            "D": self.D.tolist(),
            "method": self.method,
        }


def _indices(have, want, kind):
    missing = [w for w in want if w not in have]
    if missing:
        raise ParameterError(f"unknown {kind}(s) {missing}: this model has {list(have)}")
    return [have.index(w) for w in want]


def linearize(trim: TrimResult, index: int = 0, method: str = "central", step: float | None = None) -> LinearModel:
    """Linearise the RCAM about one trim point.

    Parameters
    ----------
    trim: a :class:`TrimResult`.
    index: which aircraft of the trim batch.
    method: "central" (accurate) or "report" (one-sided, step 0.1, as the
        RCAM report's tables).
    step: perturbation; default 1e-6 scaled per signal for "central",
        0.1 for "report".

    Returns
    -------
    :class:`LinearModel` with the 12 states, 11 inputs and 21 outputs.
    """
    if method not in METHODS:
        raise ParameterError(f"method: expected one of {METHODS}, received {method!r}")
    if not isinstance(trim, TrimResult):  # None had ended in "'NoneType' object has no attribute 'take'"
        raise ParameterError(f"linearize: give a trim point (rcam_bench.trim(...)), received {type(trim).__name__}")
    i = whole(index)
    if i is None or not -trim.n <= i < trim.n:
        raise ParameterError(f"linearize: index {shown_text(index)[:40]} is not one of the trim batch's aircraft, "
                             f"0 to {trim.n - 1}")
    h_given = None if step is None else real(step)
    if step is not None and not (h_given is not None and 0.0 < h_given < np.inf):
        # 0 had divided by zero into a model of NaN, NaN given one, inf warned
        raise ParameterError(f"linearize: step {shown_text(step)[:40]} is not a perturbation; give a positive, "
                             "finite number (or None for the method's own)")
    point = trim.take(i)
    x0 = point.state[:, 0]
    u0 = np.concatenate((point.controls[:, 0], point.wind[:, 0]))
    check_finite("trim state", x0[:, None], STATES)
    nx, nu = x0.size, u0.size
    if method == "report":
        h = np.full(nx + nu, 0.1 if step is None else step)
        signs = (1.0,)
    else:
        base = 1e-6 if step is None else step
        scale = np.concatenate((np.maximum(np.abs(x0), 1.0), np.maximum(np.abs(u0), 1.0)))
        h = base * scale
        signs = (1.0, -1.0)
    # One batch: the trim point, then every perturbation of every signal.
    cols = [np.concatenate((x0, u0))[:, None]]
    for sgn in signs:
        cols.append(np.concatenate((x0, u0))[:, None] + sgn * np.diag(h))
    z = np.hstack(cols)
    xdot, y = dynamics(z[:nx], z[nx:], point.aircraft, outputs=True)
    f = np.vstack((xdot, y))
    m = nx + nu
    if method == "report":
        J = (f[:, 1 : 1 + m] - f[:, [0]]) / h
    else:
        J = (f[:, 1 : 1 + m] - f[:, 1 + m : 1 + 2 * m]) / (2 * h)
    return LinearModel(
        A=J[:nx, :nx], B=J[:nx, nx:], C=J[nx:, :nx], D=J[nx:, nx:],
        states=STATES, inputs=INPUTS, outputs=OUTPUTS, trim=point, method=method,
    )




def modes(model: LinearModel) -> list[Mode]:
    """Eigenvalues of the rigid-body dynamics, named.

    Longitudinal and lateral modes are told apart by where each
    eigenvector lives (velocities scaled by the airspeed, so every state
    is an angle or a rate). Of the longitudinal oscillations the faster is
    the short period and the slower the phugoid; the lateral oscillation
    with most sideslip is the Dutch roll; of the lateral real roots the
    zero one is the heading integrator, the fastest the roll, the next the
    spiral. For the report's method the longitudinal and lateral blocks
    are taken separately, as the report did (its coarse step couples
    them spuriously).
    """
    rigid = [s for s in RIGID_BODY_STATES if s in model.states]
    if model.method == "report":
        groups = [[s for s in LONGITUDINAL_STATES if s in rigid], [s for s in LATERAL_STATES if s in rigid]]
    else:
        groups = [rigid]
    va = float(model.trim.output("VA")[0])
    found = []
    for group in groups:
        if not group:
            continue
        idx = [model.states.index(s) for s in group]
        lam, vec = np.linalg.eig(model.A[np.ix_(idx, idx)])
        scale = np.array([1.0 / va if s in ("u_b", "v_b", "w_b") else 1.0 for s in group])
        for k in range(lam.size):
            if lam[k].imag < -1e-12:
                continue
            v = np.abs(vec[:, k] * scale) ** 2
            lon = sum(v[j] for j, s in enumerate(group) if s in LONGITUDINAL_STATES)
            lat = sum(v[j] for j, s in enumerate(group) if s in LATERAL_STATES)
            beta = v[group.index("v_b")] if "v_b" in group else 0.0
            found.append((lam[k], "lon" if lon >= lat else "lat", beta / max(lat, 1e-300)))
    return _name_modes(found)


def _name_modes(found) -> list[Mode]:
    out = []
    zero_tol = 1e-7
    lon_osc = sorted([f for f in found if f[1] == "lon" and abs(f[0].imag) > 1e-12], key=lambda f: -abs(f[0]))
    lon_real = sorted([f for f in found if f[1] == "lon" and abs(f[0].imag) <= 1e-12], key=lambda f: -abs(f[0]))
    lat_osc = sorted([f for f in found if f[1] == "lat" and abs(f[0].imag) > 1e-12], key=lambda f: -f[2])
    lat_real = sorted([f for f in found if f[1] == "lat" and abs(f[0].imag) <= 1e-12], key=lambda f: -abs(f[0]))
    names = ["short period", "phugoid"]
    if len(lon_osc) == 1:
        names = ["short period"] if abs(lon_osc[0][0]) > 0.5 else ["phugoid"]
    for f, name in zip(lon_osc, names + ["longitudinal oscillation"] * 4):
        out.append(_mode(name, f[0]))
    # With one oscillation left, the other pair has split into real roots:
    # the phugoid (slow, two roots) or, rarely, the short period (fast).
    split = "phugoid (aperiodic)" if names == ["short period"] else "short period (aperiodic)"
    for f in lon_real:
        if abs(f[0]) < zero_tol:
            out.append(_mode("altitude (neutral)", f[0]))
        else:
            out.append(_mode(split if len(lon_osc) == 1 else "longitudinal aperiodic", f[0]))
    for j, f in enumerate(lat_osc):
        out.append(_mode("dutch roll" if j == 0 else "roll-spiral oscillation", f[0]))
    nonzero = [f for f in lat_real if abs(f[0]) >= zero_tol]
    for f in lat_real:
        if abs(f[0]) < zero_tol:
            out.append(_mode("heading", f[0]))
    for j, f in enumerate(nonzero):
        out.append(_mode(("roll", "spiral")[j] if j < 2 else "lateral aperiodic", f[0]))
    return out


def _mode(name, lam) -> Mode:
    lam = complex(lam)
    mag = abs(lam)
    return Mode(
        name=name,
        real=lam.real,
        imag=abs(lam.imag),
        damping=(-lam.real / mag) if mag > 0 else None,
        frequency=mag,
        time_constant=(-1.0 / lam.real) if lam.real != 0 else None,
    )
