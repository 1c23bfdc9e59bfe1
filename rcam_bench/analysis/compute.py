"""Open-loop analysis of the RCAM (the subjects of the report's chapters 3
and 4), computed from the one model: trim, linearisation and the
environment. Every function returns plain data (dicts of floats and lists,
SI units and radians); plotting is in :mod:`rcam_bench.analysis.plots`.
"""

from __future__ import annotations

import control
import numpy as np
import scipy.optimize

from rcam_bench.environment.windshear import f_factor, still_air_pass
from rcam_bench.errors import TrimInfeasibleError
from rcam_bench.evaluation.path import ApproachPath
from rcam_bench.evaluation.scenarios import SHEAR, glide_segment, shear_on_glide_path
from rcam_bench.model import parameters as P
from rcam_bench.model.equations import drag_coefficient
from rcam_bench.model.linearize import linearize
from rcam_bench.model.signals import INPUTS, OUTPUTS
from rcam_bench.model.trim import stall_speed, trim

MASSES = (100000.0, 120000.0, 150000.0)
XCGS = (0.15, 0.23, 0.31)
T_MAX_TOTAL = 2 * P.ACTUATORS[3].max * P.THRUST_PER_RAD
"""Full thrust of both engines (throttles at 10 deg). [N]"""
NZ_TURN = 1.15
BODE_PAIRS = (
    ("dT", "q"), ("dT", "alpha"), ("dT", "VA"), ("TH", "VA"), ("TH", "gamma"),
    ("dA", "p"), ("dA", "phi"), ("dR", "r"), ("dR", "beta"),
    ("WxB", "VA"), ("WzB", "alpha"), ("WzB", "gamma"), ("WyB", "beta"), ("WyB", "p"),
)
"""(input, output) pairs of the frequency responses; TH is both throttles together."""


def _tolist(a):
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, dtype=float).ravel()]


def trim_point(va, mass, xcg=0.23, zcg=0.0):
    point = trim(va, 0.0, mass=mass, xcg=xcg, zcg=zcg)
    return point.to_dict()


def trim_curves(speeds=None):
    """Tailplane and throttle against airspeed for the three masses (cg 0.23 c)
    and the three cg positions (120 t); NaN where no equilibrium is in limits."""
    speeds = np.arange(50.0, 130.01, 2.5) if speeds is None else np.asarray(speeds, float)
    out = {"VA": speeds.tolist(), "by_mass": {}, "by_xcg": {}}
    for key, cases in (("by_mass", [(m, 0.23) for m in MASSES]), ("by_xcg", [(120000.0, x) for x in XCGS])):
        for mass, xcg in cases:
            ok = speeds > 1.01 * stall_speed(mass)
            dT = np.full(speeds.size, np.nan)
            th = np.full(speeds.size, np.nan)
            if ok.any():
                pt = trim(speeds[ok], 0.0, mass=mass, xcg=xcg, strict=False)
                good = pt.feasible
                dT[np.flatnonzero(ok)[good]] = pt.controls[1, good]
                th[np.flatnonzero(ok)[good]] = pt.controls[3, good]
            label = f"{mass / 1000:.0f} t" if key == "by_mass" else f"xcg {xcg} c"
            out[key][label] = {"dT": _tolist(dT), "TH": _tolist(th)}
    return out


def modes_table(va):
    """Modes at the nominal point and across VA, mass, xcg and zcg (one at a time)."""
    cases = [("nominal 70 m/s", dict(VA=70.0))]
    cases += [(f"VA {v:g} m/s", dict(VA=v)) for v in (60.0, 70.0, 80.0, 90.0)]
    cases += [(f"mass {m / 1000:.0f} t, {va:g} m/s", dict(VA=va, mass=m)) for m in MASSES]
    cases += [(f"xcg {x} c, {va:g} m/s", dict(VA=va, xcg=x)) for x in (0.15, 0.23, 0.30)]
    cases += [(f"zcg 0.21 c, {va:g} m/s", dict(VA=va, zcg=0.21))]
    out = []
    for label, kw in cases:
        try:
            point = trim(kw.pop("VA"), 0.0, **kw)
        except TrimInfeasibleError as exc:
            # The heaviest aircraft stalls at an airspeed the requested one still flies (150 t at 55 m/s): that
            # case has no modes, and says why; the analysis of the aircraft asked for goes on.
            out.append({"case": label, "modes": [], "no_equilibrium": str(exc).removeprefix("aircraft 0: ")})
            continue
        out.append({"case": label, "modes": [m.to_dict() for m in linearize(point).modes()]})
    return out


def linear_model(va, mass):
    model = linearize(trim(va, 0.0, mass=mass))
    return {"VA": va, "mass": mass, "states": list(model.states), "inputs": list(model.inputs),
            "A": model.A.tolist(), "B": model.B.tolist()}


def frequency_responses(va, mass, omega=None):
    """Bode magnitude [dB] and phase [deg] of BODE_PAIRS at the trim point."""
    omega = np.logspace(-3, 1.5, 300) if omega is None else omega
    model = linearize(trim(va, 0.0, mass=mass))
    rigid = list(range(9))  # positions act on nothing: leave their integrators out
    A = model.A[np.ix_(rigid, rigid)]
    out = {"omega": omega.tolist(), "pairs": []}
    for inp, outp in BODE_PAIRS:
        if inp == "TH":
            b = model.B[rigid, INPUTS.index("TH1")] + model.B[rigid, INPUTS.index("TH2")]
            d = model.D[OUTPUTS.index(outp), INPUTS.index("TH1")] + model.D[OUTPUTS.index(outp), INPUTS.index("TH2")]
        else:
            b = model.B[rigid, INPUTS.index(inp)]
            d = model.D[OUTPUTS.index(outp), INPUTS.index(inp)]
        c = model.C[OUTPUTS.index(outp), rigid]
        sys = control.ss(A, b[:, None], c[None, :], [[d]])
        resp = control.frequency_response(sys, omega)
        mag = np.abs(resp.complex).ravel()
        phase = np.degrees(np.unwrap(np.angle(resp.complex).ravel()))
        out["pairs"].append({"input": inp, "output": outp, "mag_db": _tolist(20 * np.log10(np.maximum(mag, 1e-300))),
                             "phase_deg": _tolist(phase)})
    return out


def _level_thrust(speeds, mass):
    pt = trim(speeds, 0.0, mass=mass, strict=False)
    thrust = pt.controls[3:5].sum(axis=0) * P.THRUST_PER_RAD
    alpha = pt.output("alpha")
    drag = 0.5 * P.RHO * speeds**2 * P.S_WING * drag_coefficient(alpha)
    return thrust, drag, pt.feasible


def performance(mass, speeds=None):
    """Steady flight: drag, thrust and power against airspeed, the speeds of
    minimum drag and power, flight-path limits and the best climb."""
    vs = float(stall_speed(mass))
    speeds = np.arange(np.ceil(vs * 1.02), 130.01, 1.0) if speeds is None else np.asarray(speeds, float)
    thrust, drag, ok = _level_thrust(speeds, mass)

    def required(v):
        return float(_level_thrust(np.array([v]), mass)[0][0])

    lo, hi = vs * 1.02, 130.0
    v_md = scipy.optimize.minimize_scalar(required, bounds=(lo, hi), method="bounded",
                                          options={"xatol": 1e-3}).x
    v_mp = scipy.optimize.minimize_scalar(lambda v: required(v) * v, bounds=(lo, hi), method="bounded",
                                          options={"xatol": 1e-3}).x
    g_max = trim(speeds, mass=mass, throttle=P.ACTUATORS[3].max, strict=False)
    g_min = trim(speeds, mass=mass, throttle=P.ACTUATORS[3].min, strict=False)
    gmax, gmin = g_max.output("gamma"), g_min.output("gamma")
    roc = speeds * np.sin(gmax)
    i = int(np.nanargmax(roc))
    return {
        "mass": mass, "VA": speeds.tolist(), "thrust_required": _tolist(thrust), "drag": _tolist(drag),
        "thrust_available": T_MAX_TOTAL, "power_required": _tolist(thrust * speeds),
        "power_available": _tolist(T_MAX_TOTAL * speeds), "gamma_max": _tolist(gmax), "gamma_min": _tolist(gmin),
        "rate_of_climb_max": _tolist(roc), "stall_speed": vs, "min_drag_speed": float(v_md),
        "min_power_speed": float(v_mp), "best_climb": {"VA": float(speeds[i]), "rate_of_climb": float(roc[i]),
                                                        "gamma": float(gmax[i])},
    }


def turning(mass, va, speeds=None):
    """Minimum radius and maximum turn rate for nz <= 1.15 and CLmax, and the
    controls in a steady rate-one turn at va."""
    speeds = np.arange(50.0, 130.01, 1.0) if speeds is None else np.asarray(speeds, float)
    n_lift = (speeds / stall_speed(mass)) ** 2  # the load factor CLmax allows
    n = np.minimum(NZ_TURN, n_lift)
    k = np.sqrt(np.clip(n**2 - 1.0, 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        radius = np.where(k > 0, speeds**2 / (P.G * k), np.nan)
        rate = np.where(k > 0, P.G * k / speeds, np.nan)
        radius_nz = speeds**2 / (P.G * np.sqrt(NZ_TURN**2 - 1))
        kl = np.sqrt(np.clip(n_lift**2 - 1, 0, None))
        radius_lift = np.where(kl > 0, speeds**2 / (P.G * kl), np.nan)
    rate_one = 3.0 * P.DEG
    try:
        d = trim(va, 0.0, mass=mass, turn_rate=rate_one).to_dict()
        turn = {"VA": va, "turn_rate": rate_one, "controls": d["controls"], "phi": d["state"]["phi"],
                "beta": d["outputs"]["beta"], "nz": d["outputs"]["nz"]}
    except TrimInfeasibleError as exc:  # just above the stall speed a turn's load factor is beyond CLmax
        turn = {"VA": va, "turn_rate": rate_one, "no_equilibrium": str(exc).removeprefix("aircraft 0: ")}
    return {
        "mass": mass, "VA": speeds.tolist(), "min_radius": _tolist(radius), "max_turn_rate": _tolist(rate),
        "radius_nz_limited": _tolist(radius_nz), "radius_lift_limited": _tolist(radius_lift),
        "crossing_speed": float(stall_speed(mass, NZ_TURN)), "rate_one_turn": turn,
    }


def engine_failure(mass, va):
    """Engine 1 out at va: zero-sideslip, zero-bank and zero-rudder equilibria,
    and the minimum control speed at full thrust and full rudder."""
    cases = {}
    for lateral in ("zero_sideslip", "zero_bank", "zero_rudder"):
        pt = trim(va, 0.0, mass=mass, failed_engine=1, lateral=lateral, strict=False)
        d = pt.to_dict()
        found = pt.residual[0] <= 1e-8  # an equilibrium exists (perhaps beyond a limit)
        pick = (lambda v: v) if found else (lambda v: None)
        cases[lateral] = {"feasible": bool(pt.feasible[0]), "problem": pt.problems[0], "dR": pick(d["controls"]["dR"]),
                          "dA": pick(d["controls"]["dA"]), "TH2": pick(d["controls"]["TH2"]),
                          "phi": pick(d["state"]["phi"]), "beta": pick(d["outputs"]["beta"])}
    rudder_max = P.ACTUATORS[2].max

    def rudder(v):
        pt = trim(v, mass=mass, failed_engine=1, throttle=P.ACTUATORS[4].max, strict=False)
        return float(pt.controls[2, 0])

    lo, hi = float(stall_speed(mass)) * 1.05, 130.0
    vmc = None
    if rudder(lo) < -rudder_max < rudder(hi):
        vmc = float(scipy.optimize.brentq(lambda v: rudder(v) + rudder_max, lo, hi, xtol=1e-6))
    return {"mass": mass, "VA": va, "equilibria": cases, "vmc": vmc,
            "vmc_condition": "engine 1 out, engine 2 at full thrust (10 deg), zero sideslip, rudder at -30 deg"}


def windshear_profile(va=80.0):
    """Winds and F-factor met along the evaluation's glide path on a still-air pass."""
    path = ApproachPath()
    start, length = glide_segment(path)
    pos, t = still_air_pass(start, 0.0, path.glide, length, va, dt=0.1)
    out = {"altitude": _tolist(-pos[2]), "cases": []}
    for name, circ in SHEAR.items():
        shear = shear_on_glide_path(path, circ)
        w = shear.wind_e(pos[:, None, :])[:, 0]
        F = f_factor(w, t, va, path.glide, 0.0)
        out["cases"].append({"scenario": name, "circulation": circ, "along_track": _tolist(w[0]),
                             "down": _tolist(w[2]), "f_factor": _tolist(F), "peak_headwind": float(-w[0].min()),
                             "peak_downdraft": float(w[2].max()), "peak_tailwind": float(w[0].max()),
                             "peak_f_factor": float(F.max())})
    return out


def backside(mass, speeds=None):
    """The zeros of the tailplane-to-flight-path transfer function against
    airspeed: the slow one moves into the right half-plane on the back side
    of the drag curve (gamma first goes the wrong way at constant thrust)."""
    speeds = np.arange(55.0, 130.01, 2.5) if speeds is None else np.asarray(speeds, float)
    vs = float(stall_speed(mass))
    speeds = speeds[speeds > 1.02 * vs]
    slow = []
    for v in speeds:
        lon = linearize(trim(v, 0.0, mass=mass)).longitudinal()
        g = lon.select(outputs=["gamma"], inputs=["dT"])
        zeros = control.zeros(g.ss())
        real = zeros[np.abs(zeros.imag) < 1e-9].real
        slow.append(float(real[np.argmin(np.abs(real))]) if real.size else np.nan)
    slow = np.array(slow)
    crossing = None
    sign = np.sign(slow)
    idx = np.flatnonzero(np.diff(sign) != 0)
    if idx.size:
        i = idx[0]
        crossing = float(speeds[i] + (0.0 - slow[i]) * (speeds[i + 1] - speeds[i]) / (slow[i + 1] - slow[i]))
    return {"mass": mass, "VA": speeds.tolist(), "zero": _tolist(slow), "crossing_speed": crossing}
