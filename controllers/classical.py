"""A classical cascaded autopilot and autothrottle, designed on rcam-bench's own models.

Structure (deviation signals; positive dA rolls left, positive dT pitches
the nose down, positive dR yaws the nose left):

- lateral: cross-track error e_lat (PI) -> track-angle error -> bank
  command, plus the coordinated bank of the path's turn rate
  (chi_dot_ref) -> aileron, with a roll-rate damper;
- directional: a yaw damper on the yaw rate left over after that of a
  coordinated turn at the current bank (r - g sin(phi)/V), a sideslip
  PI that trims out an engine failure, and an aileron-rudder interconnect
  that cancels the adverse yaw of a roll;
- vertical: vertical path error e_vert -> flight-path command around the
  path's gamma_ref -> flight-path PI -> tailplane, with a pitch-rate
  damper and feed-forwards of the path's pitch-over (gamma_dot_ref) and
  of a turn's extra lift;
- speed: airspeed PI on both throttles, with a total-energy feed-forward:
  the throttle a change of flight path needs to hold the speed, so the
  elevator changes the path and the throttles pay for it.

Pitch attitude and heading are not measured; the loops use q, nz, wV, V,
VA, chi, phi, beta, p, r and the path's references only.

Design (``design()``, read at reset from the user cache, computed once per
version of this file and of rcam-bench): trim and linearise the RCAM at
80 m/s and 120 t with :mod:`rcam_bench.design` (actuator and engine lags
in series), then close the loops one at a time, inner to outer. The yaw
damper gain gives the Dutch roll a damping of 0.6; every other gain puts
its loop's crossover, with every loop inside it closed, at a chosen
frequency (CROSSOVER), with each integrator's zero at a quarter of its
loop's crossover; the cross-track loop is kinematic guidance (a track
command of -(w/V) e_lat, w = 0.12 rad/s, integrator zero at w/10). The
feed-forwards come from trims of the same model (turn, glide path) and
the aileron-rudder interconnect from the linear model's sideslip
responses. ``design()`` refuses an unstable closed loop. Its margins at
each of the evaluation's loop groups (elevator, throttles, aileron,
rudder), from python-control, are computed when asked (``Design.margins``,
a few seconds of frequency responses that the gains do not depend on, so
a reset does not pay them); the tests check that none has less than
6 dB, 35 deg or 0.25 s (``Design.missed()``). Run
``python controllers/classical.py`` to print the gains and margins.

Around the linear design, what large signals need:

- the path is anticipated (``design.PathPreview``) and the turn's bank
  rolled in at ROLL_RATE, looking ahead half the roll-in time plus
  LEAD_LAG, so the roll is centred on the turn's start and end;
- bank commands stay within BANK_MAX (more only where a tailwind in the
  turn asks for it), flight-path corrections within GAMMA_AUTHORITY, and
  the flight-path command reaches the elevator at most at GAMMA_RATE so
  the engines keep up with the energy it asks;
- throttles are commanded inside TH_MIN..TH_MAX (never onto the stops),
  integrators do not wind up (conditional integration), and at idle an
  overspeed is traded for height on the elevator;
- on the descent the airspeed target lets a windshear's fast wind changes
  through (``design.ShearSpeedTarget``), so the autothrottle neither buys
  energy a dying tailwind gives back nor loses what a dying headwind takes.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from rcam_bench import design as D
from rcam_bench.controller import BaseController
from rcam_bench.evaluation.path import coordinated_bank
from rcam_bench.model.parameters import G
from rcam_bench.model.trim import trim

if TYPE_CHECKING:  # imported by the design, which a reset reads from the cache (D.cached_design)
    import control

VA_DESIGN = 80.0
MASS_DESIGN = 120e3

# Loop crossover targets [rad/s], inner to outer, and each PI zero as a
# fraction of its crossover. The bank loop's 0.85 rad/s (1.0 until
# evaluation v2): at 1.0, a heavy aircraft with 70 ms of input delay in
# turbulence fell into a limit cycle in the turn, the aileron on its
# position and rate limits, and banked 37.7 deg (Monte-Carlo aircraft 221).
CROSSOVER = {
    "roll_rate": 2.5, "bank": 0.85, "track": 0.4, "cross_track": 0.12, "sideslip": 1.0,
    "pitch_rate": 3.0, "flight_path": 0.6, "altitude": 0.3, "airspeed": 0.3,
}
PI_ZERO = 0.25
BANK_MAX = np.radians(28.0)   # largest bank command, calm rate-one turn [rad]
BANK_MARGIN = np.radians(4.5)  # bank kept beyond the path's bank, up to BANK_LIMIT [rad]
BANK_LIMIT = np.radians(34.0)  # largest bank command ever [rad]
ROLL_RATE = np.radians(5.0)   # roll rate of the turn feed-forward [rad/s]
LEAD_LAG = 0.69               # turn anticipation beyond half the roll-in [s] (3.0 s in all at 80 m/s)
GAMMA_AUTHORITY = np.radians(1.6)  # largest flight-path correction [rad]
GAMMA_RATE = np.radians(1.0)  # fastest flight-path command to the elevator [rad/s]
K_SPEED_ON_ELEVATOR = 0.004   # flight path per m/s of overspeed at idle [rad/(m/s)]
C_WIND = 0.8                  # windshear: fraction of a fast wind change the airspeed may follow
TH_MIN, TH_MAX = np.radians(0.55), np.radians(9.8)  # throttle authority used [rad]
DUTCH_ROLL_DAMPING = 0.6
REQUIRED = {"gain": 2.0, "phase": 35.0, "delay": 0.25}


@dataclass
class Design:
    gains: dict
    feedforward: dict
    loop_phase_margins: dict = field(default_factory=dict)
    controller: control.StateSpace | None = None
    plant: control.StateSpace | None = None

    @functools.cached_property
    def margins(self) -> list:
        """Gain, phase and delay margins of each loop group (:func:`rcam_bench.design.loop_margins`).

        Computed when asked, not at every reset: the design is a constant of
        this file, and its margins (2-4 s of frequency responses) do not
        change its gains. tests/controllers checks them against REQUIRED.
        """
        return D.loop_margins(self.plant, self.controller)

    def missed(self) -> list[str]:
        """The loop groups whose margins fall short of REQUIRED."""
        return [m.loop for m in self.margins if m.gain_high < REQUIRED["gain"] or m.gain_low > 1.0 / REQUIRED["gain"]
                or m.phase < REQUIRED["phase"] or m.delay < REQUIRED["delay"]]

    def table(self) -> str:
        lines = [f"{k:12s} {v: .5g}" for k, v in self.gains.items()]
        lines += [f"ff {k:9s} {v: .5g}" for k, v in self.feedforward.items()]
        lines += [f"{k:12s} closed with {v:5.1f} deg of phase margin" for k, v in self.loop_phase_margins.items()]
        for m in self.margins:
            lines.append(f"{m.loop:10s} gain x{m.gain_low:.3f} .. x{m.gain_high:.3f}  phase {m.phase:5.1f} deg at "
                         f"{m.crossover:.3f} rad/s  delay {m.delay:.3f} s")
        return "\n".join(lines)


def _term(gain, inputs, channels, pi_zero=None):
    """gain * [b] * PI * [c]: a controller term from signal combination c to plant inputs b.

    inputs: {plant input: factor}; channels: {output: factor}."""
    import control

    b = np.zeros((len(D.INPUTS), 1))
    for k, v in inputs.items():
        b[D.INPUTS.index(k), 0] = v
    c = np.zeros((1, len(D.OUTPUTS)))
    for k, v in channels.items():
        c[0, D.OUTPUTS.index(k)] = v
    filt = control.ss([], [], [], 1.0) if pi_zero is None else control.ss(0.0, 1.0, pi_zero, 1.0)  # (s + z)/s
    return D.static(b * gain) * filt * D.static(c)


@functools.cache
def design(VA: float = VA_DESIGN, mass: float = MASS_DESIGN) -> Design:
    """Gains by successive loop closure on the linear model at (VA, mass)."""
    import control

    plant = D.plant(D.linear_model(VA=VA, mass=mass))
    terms = {}  # name -> (gain, inputs, channels, pi zero): the controller, term by term

    def build(names=None):
        """The controller of the terms so far (or of the named ones)."""
        K = D.static(np.zeros((len(D.INPUTS), len(D.OUTPUTS))))
        for name in terms if names is None else names:
            K = K + _term(*terms[name])
        return K

    K = build()
    gains = {}
    steps = {}

    def close(name, inputs, channels, frequency, pi=False):
        """Add gain * inputs * channels with its crossover at ``frequency``."""
        nonlocal K
        z = PI_ZERO * frequency if pi else None
        unit = _term(1.0, inputs, channels, z)
        # Loop at this gain: inject at the plant inputs b, read c, others closed.
        cl = D.closed_loop(plant, K)
        loop = unit * cl
        j = D.INPUTS.index(next(iter(inputs)))
        k = D.crossover_gain(loop[j, j], frequency)
        gains[name] = k
        with np.errstate(all="ignore"):
            _gm, pm, _sm, _wpc, _wgc, _wms = control.stability_margins(-k * loop[j, j])
        steps[name] = float(pm)
        if pi:
            gains[name + "_i"] = k * z
        terms[name] = (k, inputs, channels, z)
        K = build()
        return k

    # Yaw damper first: the gain that gives the Dutch roll the damping asked.
    g_over_v = G / VA
    best = None
    for k_r in np.linspace(0.05, 4.0, 80):
        trial = K + _term(k_r, {"dR": 1.0}, {"r": 1.0, "phi": -g_over_v})
        lam = D.closed_loop(plant, trial).poles()
        osc = lam[(np.abs(lam.imag) > 0.2) & (np.abs(lam.imag) < 1.0)]
        zeta = float(np.min(-osc.real / np.abs(osc))) if osc.size else 1.0
        if best is None or abs(zeta - DUTCH_ROLL_DAMPING) < best[1]:
            best = (k_r, abs(zeta - DUTCH_ROLL_DAMPING), zeta)
    gains["k_r"] = best[0]
    terms["k_r"] = (best[0], {"dR": 1.0}, {"r": 1.0, "phi": -g_over_v}, None)
    K = build()

    close("k_p", {"dA": 1.0}, {"p": 1.0}, CROSSOVER["roll_rate"])
    k_phi = close("k_phi", {"dA": 1.0}, {"phi": 1.0}, CROSSOVER["bank"])
    # Outer lateral loops act through the bank command: dA = k_phi (phi - phi_c).
    k_chi = close("k_chi", {"dA": k_phi}, {"chi": 1.0}, CROSSOVER["track"])
    # Cross track: kinematic guidance, a track command of -(w / V) e_lat
    # with the track loop closed, so the path error decays at w; its PI
    # zero a tenth of that.
    w_y = CROSSOVER["cross_track"]
    gains["k_y"] = k_chi * w_y / VA
    gains["k_y_i"] = gains["k_y"] * 0.1 * w_y
    terms["k_y"] = (gains["k_y"], {"dA": k_phi}, {"e_lat": 1.0}, 0.1 * w_y)
    K = build()
    close("k_beta", {"dR": -1.0}, {"beta": 1.0}, CROSSOVER["sideslip"], pi=True)

    close("k_q", {"dT": 1.0}, {"q": 1.0}, CROSSOVER["pitch_rate"])
    k_g = close("k_gamma", {"dT": 1.0}, {"gamma": 1.0}, CROSSOVER["flight_path"], pi=True)
    # Feed-forwards from trims of the same model: throttle and tailplane per
    # radian of flight path, and per unit of extra load factor in a turn.
    level = trim(VA, 0.0, mass=mass)
    glide = trim(VA, np.radians(-6.0), mass=mass)
    turn = trim(VA, 0.0, mass=mass, turn_rate=np.radians(3.0))
    d_gamma = np.radians(-6.0)
    extra_nz = float(turn.output("nz")[0] - level.output("nz")[0])
    ff = {
        "th_per_gamma": float(glide.controls[3, 0] - level.controls[3, 0]) / d_gamma,
        "dT_per_gamma": float(glide.controls[1, 0] - level.controls[1, 0]) / d_gamma,
        "th_per_nz": float(turn.controls[3, 0] - level.controls[3, 0]) / extra_nz,
        "dT_per_nz": float(turn.controls[1, 0] - level.controls[1, 0]) / extra_nz,
        "dA_per_phi": float(turn.controls[0, 0] - level.controls[0, 0]) / float(turn.output("phi")[0]),
        "dR_per_phi": float(turn.controls[2, 0] - level.controls[2, 0]) / float(turn.output("phi")[0]),
    }
    # Aileron-rudder interconnect: the rudder per aileron that cancels the
    # sideslip of a roll at the bank loop's crossover (yaw damper closed).
    lam = 1j * CROSSOVER["bank"]
    with_damper = D.closed_loop(plant, build(["k_r"]))
    beta = D.OUTPUTS.index("beta")
    ff["ari"] = float(np.real(-with_damper[beta, 0](lam) / with_damper[beta, 2](lam)))
    interconnect = np.eye(len(D.INPUTS))
    interconnect[D.INPUTS.index("dR"), D.INPUTS.index("dA")] = ff["ari"]
    # Altitude: gamma_c = -k_h e_vert, through the flight-path PI (one
    # integrator on gamma - gamma_c), and the throttle's energy
    # feed-forward of that command.
    zg = PI_ZERO * CROSSOVER["flight_path"]
    unit = _term(k_g, {"dT": 1.0}, {"e_vert": 1.0}, zg) + _term(-ff["th_per_gamma"], {"TH": 1.0}, {"e_vert": 1.0})
    loop = unit * D.closed_loop(plant, K)
    # Both paths act on one signal: the loop is the trace of the 4 x 4 return.
    k_h = D.crossover_gain(loop[1, 1] + loop[3, 3], CROSSOVER["altitude"])
    gains["k_h"] = k_h
    terms["k_gamma"] = (k_g, {"dT": 1.0}, {"gamma": 1.0, "e_vert": k_h}, zg)
    terms["k_h"] = (-ff["th_per_gamma"] * k_h, {"TH": 1.0}, {"e_vert": 1.0}, None)
    K = build()
    close("k_v", {"TH": -1.0}, {"VA": 1.0}, CROSSOVER["airspeed"], pi=True)

    K = D.static(interconnect) * K
    result = Design(gains=gains, feedforward=ff, loop_phase_margins=steps, controller=K, plant=plant)
    if not D.is_stable(D.closed_loop(plant, K)):
        raise RuntimeError("classical design: the closed loop is unstable\n" + result.table())
    return result


def flight_gains() -> tuple[dict, dict]:
    """design()'s gains and feed-forwards, what a flight reads, kept in the
    user cache for this file and this installation (D.cached_design): a
    reset then imports no python-control and closes no loop."""
    doc = D.cached_design(__file__, lambda: {"gains": design().gains, "feedforward": design().feedforward})
    return doc["gains"], doc["feedforward"]


class Classical(BaseController):
    name = "classical"
    version = "1.0"
    sample_time = 0.02

    def reset(self, n, info):
        super().reset(n, info)
        self.gains, self.ff = flight_gains()
        self.trim_th = info.trim_controls[3].copy()
        self.i_beta = np.zeros(n)
        self.i_y = np.zeros(n)
        self.i_gamma = np.zeros(n)
        self.i_v = np.zeros(n)
        self.preview = D.PathPreview(info.flight_plan)
        self.phi_ff = np.zeros(n)
        self.gamma_e = np.zeros(n)
        self.idle_fast = np.zeros(n, dtype=bool)
        self.speed_target = D.ShearSpeedTarget(C_WIND)

    def step(self, t, m, r):
        k, ff, dt = self.gains, self.ff, self.info.sample_time
        VA = np.maximum(m["VA"], 1.0)
        ground = D.ground_speed(m)
        v_ground = np.maximum(ground, 1.0)
        gamma = D.flight_path_angle(m)
        phi, beta, gamma_ref = m["phi"], m["beta"], r["gamma_ref"]

        # The roll into (or out of) the turn takes bank / ROLL_RATE: look ahead
        # half of it, plus the roll's lag, so the roll is centred on the turn.
        turn_bank = coordinated_bank(v_ground / self.preview.turn_radius, v_ground)
        lead = LEAD_LAG + 0.5 * turn_bank / ROLL_RATE
        chi_dot_ahead, gamma_dot_ahead = self.preview.ahead(m, r, lead, ground)
        # Lateral: cross track (PI) -> track -> bank -> aileron.
        e_y = r["e_lat"]
        # Integrate the cross-track error on straight legs and near the path
        # only: it trims out a steady side force (an engine failure), and
        # must not wind up in a turn's transient.
        straight = (chi_dot_ahead == 0.0) & (r["chi_dot_ref"] == 0.0) & (np.abs(e_y) < 8.0)
        self.i_y = D.clip(self.i_y + np.where(straight, e_y, 0.0) * dt, -300.0, 300.0)
        chi_err = np.angle(np.exp(1j * (m["chi"] - r["chi_ref"])))
        # Turn anticipation: the path's turn rate ahead (above), its bank
        # rolled in at ROLL_RATE so that the roll is centred on the turn's start.
        target = coordinated_bank(chi_dot_ahead, v_ground)
        self.phi_ff = self.phi_ff + D.clip(target - self.phi_ff, -ROLL_RATE * dt, ROLL_RATE * dt)
        phi_ff = self.phi_ff
        correction = -k["k_chi"] * chi_err - k["k_y"] * e_y - k["k_y_i"] * self.i_y
        # The path's bank plus a correction, within BANK_MAX, or BANK_MARGIN
        # beyond the path's bank where a strong tailwind in the turn asks
        # for more (never over BANK_LIMIT).
        bank_max = D.clip(np.abs(phi_ff) + BANK_MARGIN, BANK_MAX, BANK_LIMIT)
        phi_c = D.clip(phi_ff + correction, -bank_max, bank_max)
        dA = k["k_p"] * m["p"] + k["k_phi"] * (phi - phi_c) + ff["dA_per_phi"] * phi_ff
        # Directional: turn-compensated yaw damper, sideslip PI.
        self.i_beta = D.clip(self.i_beta + beta * dt, -2.0, 2.0)
        dR = k["k_r"] * (m["r"] - G * np.sin(phi) / VA) - k["k_beta"] * beta - k["k_beta_i"] * self.i_beta \
            + ff["dR_per_phi"] * phi_ff + ff["ari"] * (dA - ff["dA_per_phi"] * phi_ff)

        # Vertical: e_vert -> gamma command -> flight-path PI -> tailplane.
        gamma_c = gamma_ref - k["k_h"] * r["e_vert"]
        gamma_c = D.clip(gamma_c, gamma_ref - GAMMA_AUTHORITY, gamma_ref + GAMMA_AUTHORITY)
        # The elevator and the throttles' energy feed-forward follow gamma_c
        # at most GAMMA_RATE, so the engines (1.5 s lag, 1.6 deg/s) keep up
        # with the thrust a path change needs. With the throttles at idle and
        # the aircraft fast, the elevator trades the excess speed for
        # height (the energy has nowhere else to go).
        # Windshear on the approach: on the descent the autothrottle lets the
        # airspeed follow a fast change of the along-track wind (see
        # design.ShearSpeedTarget), so it does not pay for energy a dying
        # tailwind will give back.
        VA_target = self.speed_target(m, r, dt, ground, gamma)
        e_v = VA_target - VA
        target = gamma_c - np.where(self.idle_fast & (e_v < 0.0), K_SPEED_ON_ELEVATOR * e_v, 0.0)
        change = D.clip(target - self.gamma_e, -GAMMA_RATE * dt, GAMMA_RATE * dt)
        self.gamma_e = self.gamma_e + change
        # Speed: airspeed PI with the total-energy feed-forward; the
        # throttles inside their authority, with margin to the stops.
        extra_nz = 1.0 / np.cos(D.clip(phi, -1.2, 1.2)) - 1.0
        th = (k["k_v"] * e_v + k["k_v_i"] * self.i_v + ff["th_per_gamma"] * self.gamma_e + ff["th_per_nz"] * extra_nz)
        lo, hi = TH_MIN - self.trim_th, TH_MAX - self.trim_th
        th_c = D.clip(th, lo, hi)
        self.idle_fast = th < lo
        # Integrate only while the throttle is inside its authority (no windup).
        free = (th == th_c) | (np.sign(e_v) != np.sign(th - th_c))
        self.i_v = D.clip(self.i_v + np.where(free, e_v, 0.0) * dt, -100.0, 100.0)
        e_g = gamma - self.gamma_e
        self.i_gamma = D.clip(self.i_gamma + e_g * dt, -0.3, 0.3)
        dT = (k["k_q"] * m["q"] + k["k_gamma"] * e_g + k["k_gamma_i"] * self.i_gamma
              + ff["dT_per_nz"] * extra_nz + ff["dT_per_gamma"] * gamma_ref
              - 2.0 * gamma_dot_ahead)
        inc = np.empty((5, m.n))
        inc[0], inc[1], inc[2], inc[3], inc[4] = dA, dT, dR, th_c, th_c
        return inc


if __name__ == "__main__":
    print(design().table())
