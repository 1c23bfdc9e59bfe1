"""Names of the RCAM's states, inputs and outputs, defined once.

The order is the report's (tables 2.4, 2.5 and 2.6); every array in
rcam-bench that carries these signals is laid out as (signals, n) in this
order, and code elsewhere looks indices up here instead of using numbers.
"""

from __future__ import annotations

STATES = ("p", "q", "r", "phi", "theta", "psi", "u_b", "v_b", "w_b", "x_e", "y_e", "z_e")
"""Table 2.4: body rates [rad/s], Euler angles [rad], inertial velocity in
FB [m/s], position of the cg in FE [m]."""

STATE_DESCRIPTIONS = {
    "p": "roll rate (in FB) [rad/s]",
    "q": "pitch rate (in FB) [rad/s]",
    "r": "yaw rate (in FB) [rad/s]",
    "phi": "roll angle (Euler) [rad]",
    "theta": "pitch angle (Euler) [rad]",
    "psi": "heading angle (Euler) [rad]",
    "u_b": "x component of inertial velocity in FB [m/s]",
    "v_b": "y component of inertial velocity in FB [m/s]",
    "w_b": "z component of inertial velocity in FB [m/s]",
    "x_e": "x (north) position of the cg in FE [m]",
    "y_e": "y (east) position of the cg in FE [m]",
    "z_e": "z (down) position of the cg in FE [m]",
}

CONTROLS = ("dA", "dT", "dR", "TH1", "TH2")
"""Table 2.5: aileron, tailplane, rudder, throttles 1 (left) and 2 (right). [rad]"""

WINDS = ("WxE", "WyE", "WzE", "WxB", "WyB", "WzB")
"""Table 2.5: wind in FE (steady wind, windshear) and in FB (gusts). [m/s]"""

INPUTS = CONTROLS + WINDS

OUTPUTS = (
    "q", "nx", "nz", "wV", "z", "VA", "V", "beta", "p", "r", "phi",
    "uV", "vV", "y", "chi",
    "psi", "theta", "alpha", "gamma", "x", "ny",
)
"""Table 2.6, in its order: the first 15 are measured, the last 6 are for
evaluation only."""

MEASURED_OUTPUTS = OUTPUTS[:15]
"""Outputs a controller may see (table 2.6, 'measured')."""

OUTPUT_DESCRIPTIONS = {
    "q": "pitch rate (in FB) [rad/s]",
    "nx": "longitudinal load factor (FxA + FxT)/(m g) (in FB) [-]",
    "nz": "vertical load factor -FzA/(m g) (in FB) [-]",
    "wV": "z (down) component of inertial velocity in FV [m/s]",
    "z": "z (down) position of the cg in FE [m]",
    "VA": "airspeed [m/s]",
    "V": "inertial speed [m/s]",
    "beta": "angle of sideslip [rad]",
    "p": "roll rate (in FB) [rad/s]",
    "r": "yaw rate (in FB) [rad/s]",
    "phi": "roll angle (Euler) [rad]",
    "uV": "x (north) component of inertial velocity in FV [m/s]",
    "vV": "y (east) component of inertial velocity in FV [m/s]",
    "y": "y (east) position of the cg in FE [m]",
    "chi": "inertial track angle [rad]",
    "psi": "heading angle (Euler) [rad]",
    "theta": "pitch angle (Euler) [rad]",
    "alpha": "angle of attack [rad]",
    "gamma": "inertial flight-path angle [rad]",
    "x": "x (north) position of the cg in FE [m]",
    "ny": "lateral load factor FyA/(m g) (in FB) [-]",
}

ANGLE_OUTPUTS = frozenset({"beta", "phi", "chi", "psi", "theta", "alpha", "gamma"})
"""Outputs that are angles (shown in degrees at the edges)."""

LONGITUDINAL_STATES = ("q", "theta", "u_b", "w_b")
LATERAL_STATES = ("p", "r", "phi", "psi", "v_b")
LONGITUDINAL_INPUTS = ("dT", "TH1", "TH2", "WxE", "WzE", "WxB", "WzB")
LATERAL_INPUTS = ("dA", "dR", "TH1", "TH2", "WyE", "WyB")
LONGITUDINAL_OUTPUTS = ("q", "nx", "nz", "wV", "z", "VA", "V", "uV", "theta", "alpha", "gamma", "x")
LATERAL_OUTPUTS = ("beta", "p", "r", "phi", "vV", "y", "chi", "psi", "ny")
"""Sub-model signals for flight along north (the report's table C.3 layout)."""


def index(names: tuple[str, ...]) -> dict[str, int]:
    """Map each name to its row."""
    return {name: i for i, name in enumerate(names)}


Y = index(OUTPUTS)
"""Row of each output in a (21, n) output array."""
X = index(STATES)
"""Row of each aircraft state in a (12, n) state or (17, n) plant-state array."""
POSITION = slice(X["x_e"], X["z_e"] + 1)
"""Rows of the position in FE (x north, y east, z down)."""
