"""The scenarios of evaluation.md sections 2, 3 and 5 as batches of aircraft.

Three flights make a whole evaluation: every path scenario (one aircraft
per scenario, 16 corners, N Monte-Carlo aircraft), the three manoeuvres,
and the robustness margins (a grid of extra delays and of gain factors per
loop group, 47 aircraft). They fly side by side in one batch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rcam_bench.controller import INCREMENTS
from rcam_bench.environment import DrydenTurbulence, Environment, Windshear
from rcam_bench.errors import RcamBenchError, whole
from rcam_bench.evaluation.criteria import SCENARIOS
from rcam_bench.evaluation.kinds import Scenario
from rcam_bench.evaluation.path import ApproachPath
from rcam_bench.evaluation.signals import LOOP_GROUPS

VA_REF = 80.0
CROSSWIND = (-10.61, -10.61, 0.0)
"""15 m/s from 045 deg in FE (north, east, down). [m/s]"""
TURBULENCE_SEED = 1
W20 = 15.4
SHEAR = {Scenario.WINDSHEAR: 20000.0, Scenario.WINDSHEAR_SEVERE: 30000.0}
SHEAR_AXIS_ALTITUDE = 400.0
FAILURE_INTO_L2 = 1000.0
TIME_FACTOR = 1.3
DELAY_GRID = tuple(np.round(np.arange(0.0, 0.5001, 0.05), 2))
GAIN_GRID = (0.25, 0.35, 0.5, 0.71, 1.0, 1.41, 2.0, 2.83, 4.0)
MANOEUVRE_STEP_TIME = 10.0
MANOEUVRE_DURATION = 120.0
MARGIN_DURATION = 120.0
MARGIN_OFFSET = 5.0


class ScenarioError(RcamBenchError):
    """An unknown scenario or a bad Monte-Carlo request."""


def seed_problem(seed, name: str = "--seed") -> str | None:
    """Why ``seed`` cannot seed the Monte Carlo's draws (a whole number >= 0), or None."""
    if whole(seed) is None or seed < 0:
        return f"{name} {seed!r}: the Monte-Carlo seed must be a whole number >= 0"
    return None


@dataclass
class AircraftSpec:
    """One aircraft of a batch and what makes it differ from calm nominal."""

    scenario: str
    label: str
    mass: float = 120000.0
    xcg: float = 0.23
    zcg: float = 0.0
    delay: float = 0.0
    wind: tuple = (0.0, 0.0, 0.0)
    turbulence_seed: int | None = None
    shear: float = 0.0
    fail_engine1_progress: float = np.inf
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "scenario": self.scenario, "label": self.label, "mass": self.mass, "xcg": self.xcg, "zcg": self.zcg,
            "delay": self.delay, "wind_e": list(self.wind), "turbulence_seed": self.turbulence_seed,
            "windshear_circulation": self.shear,
            "engine1_failure_progress": None if np.isinf(self.fail_engine1_progress) else self.fail_engine1_progress,
            **self.extra,
        }


def check_scenarios(names) -> list[Scenario]:
    """The scenarios named, each once, in the order given (ScenarioError for an unknown name). One name
    alone may be given as a string: ``scenarios="nominal"`` from Python had been read letter by letter."""
    given = names
    if isinstance(names, str):
        names = [names]
    try:
        names = list(names)
    except TypeError:
        names = None
    if names is None or not all(isinstance(s, str) for s in names):  # scenarios=123 or [None] had been a TypeError
        raise ScenarioError(f"scenarios: give scenario names, a list of strings or one string, received "
                            f"{str(given)[:80]!r}")
    known = tuple(s.value for s in SCENARIOS)
    for s in names:
        if s not in known:
            import difflib

            close = difflib.get_close_matches(s, known, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            parts = [p.strip() for p in str(s).split(",")]
            if len(parts) > 1 and all(p in known for p in parts):  # a list in one name: say how to give several
                hint = f"; give each scenario its own --scenario: {' '.join('--scenario ' + p for p in parts)}"
            raise ScenarioError(f"unknown scenario {s!r}{hint}; scenarios are {', '.join(known)}")
    return list(dict.fromkeys(Scenario(s) for s in names))


def path_batch(scenarios, path: ApproachPath, monte_carlo: int = 0, seed: int = 0,
               monte_carlo_aircraft: int | None = None) -> list[AircraftSpec]:
    """The aircraft of the path scenarios requested (monte-carlo needs N > 0)."""
    specs: list[AircraftSpec] = []
    fail_at = path.starts[2] + FAILURE_INTO_L2
    for name in scenarios:
        if name == Scenario.NOMINAL:
            specs.append(AircraftSpec(name, "nominal"))
        elif name == Scenario.CROSSWIND:
            specs.append(AircraftSpec(name, "crosswind 15 m/s from 045", wind=CROSSWIND))
        elif name == Scenario.TURBULENCE:
            specs.append(AircraftSpec(name, "crosswind + moderate turbulence", wind=CROSSWIND,
                                      turbulence_seed=TURBULENCE_SEED))
        elif name == Scenario.ENGINE_FAILURE:
            specs.append(AircraftSpec(name, "engine 1 fails 1000 m into L2", fail_engine1_progress=fail_at))
        elif name in SHEAR:
            specs.append(AircraftSpec(name, f"downburst, circulation {SHEAR[name]:.0f} m^2/s", shear=SHEAR[name]))
        elif name == Scenario.CORNERS:
            for mass in (100000.0, 150000.0):
                for xcg in (0.15, 0.31):
                    for zcg in (0.0, 0.21):
                        for delay in (0.0, 0.1):
                            specs.append(AircraftSpec(
                                name, f"{mass / 1000:.0f} t, xcg {xcg} c, zcg {zcg} c, delay {delay} s",
                                mass=mass, xcg=xcg, zcg=zcg, delay=delay, wind=CROSSWIND))
        elif name == Scenario.MONTE_CARLO:
            specs += monte_carlo_batch(monte_carlo, seed, only=monte_carlo_aircraft)
    return specs


MONTE_CARLO_N = 300
"""Monte-Carlo aircraft in the default evaluation (evaluation.md section 2)."""
MC_TAILWIND_MAX = 5.0
"""Most tailwind a Monte-Carlo wind may give on any course the path flies. [m/s]"""
MC_COURSES = (0.0, np.pi / 2)
"""The courses the path flies lie between these (000 to 090, the turn included). [rad]"""
MC_WIND_SPEED = (10.0, 20.0)
MC_MASS = (100000.0, 150000.0)
MC_XCG = (0.15, 0.31)
MC_ZCG = (0.0, 0.21)
MC_DELAY = (0.0, 0.1)


def allowed_wind_directions(speed: float) -> tuple[float, float]:
    """(lowest, highest) direction a wind of ``speed`` may blow from so that
    its tailwind on every course from 000 to 090 is at most 5 m/s. [rad]

    The tailwind of a wind from direction d on course c is -W cos(d - c);
    it stays at most T on every c in [c0, c1] when cos(d - c) >= -T/W there,
    i.e. d in [c1 - a, c0 + a] with a = acos(-T/W).
    """
    if speed <= MC_TAILWIND_MAX:
        return -np.pi, np.pi
    a = float(np.arccos(-MC_TAILWIND_MAX / speed))
    return MC_COURSES[1] - a, MC_COURSES[0] + a


def monte_carlo_draws(seed: int, index: int) -> dict:
    """The draws of Monte-Carlo aircraft ``index`` of the campaign ``seed``.

    Each aircraft has its own generator, ``SeedSequence(seed).spawn(N)[index]``
    (built directly from its spawn key, so it does not depend on N), drawn
    in a fixed order: mass, xcg, zcg, delay, wind speed, wind direction,
    turbulence seed. Its draws are thus the same whatever the size of the
    campaign or the batch it flies in.
    """
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))
    mass = float(rng.uniform(*MC_MASS))
    xcg = float(rng.uniform(*MC_XCG))
    zcg = float(rng.uniform(*MC_ZCG))
    delay = round(float(rng.uniform(*MC_DELAY)), 2)  # the plant step: delays are multiples of 0.01 s
    speed = float(rng.uniform(*MC_WIND_SPEED))
    lo, hi = allowed_wind_directions(speed)
    frm = float(rng.uniform(lo, hi))
    tseed = int(rng.integers(0, 2**62))
    return {"mass": mass, "xcg": xcg, "zcg": zcg, "delay": delay, "wind_speed": speed,
            "wind_from_deg": float(np.degrees(frm)) % 360.0, "turbulence_seed": tseed,
            "wind_e": (-speed * np.cos(frm), -speed * np.sin(frm), 0.0)}


def monte_carlo_batch(n: int, seed: int, only: int | None = None, indices=None) -> list[AircraftSpec]:
    """The N aircraft of a campaign (or only aircraft ``only`` of it): uniform
    mass, xcg, zcg and delay in table 2.1's ranges, a steady wind of 10-20 m/s
    from a uniform direction among those that leave at most 5 m/s of
    tailwind on every course the path flies, Dryden turbulence with the
    aircraft's own seed. ``indices``: only these aircraft of the campaign
    (a chunk of it), each with the draws it has in the whole campaign."""
    if n <= 0:
        raise ScenarioError("the monte-carlo scenario needs --monte-carlo N with N > 0")
    if only is not None and not 0 <= only < n:
        raise ScenarioError(f"--monte-carlo-aircraft {only}: the campaign has aircraft 0 to {n - 1}; "
                            "give an index in that range")
    from rcam_bench.campaign import size_problem

    problem = size_problem(n if only is None and indices is None else 1 if indices is None else len(indices))
    if problem:  # before drawing: what cannot be held is refused, not drawn until the kernel kills the process
        raise ScenarioError(problem)
    specs = []
    for i in (range(n) if only is None else (only,)) if indices is None else indices:
        d = monte_carlo_draws(seed, i)
        specs.append(AircraftSpec(
            Scenario.MONTE_CARLO, f"MC {i}: {d['mass'] / 1000:.1f} t, xcg {d['xcg']:.3f}, zcg {d['zcg']:.3f}, "
            f"delay {d['delay']:.2f} s, {d['wind_speed']:.1f} m/s from {d['wind_from_deg']:03.0f}",
            mass=d["mass"], xcg=d["xcg"], zcg=d["zcg"], delay=d["delay"], wind=d["wind_e"],
            turbulence_seed=d["turbulence_seed"],
            extra={"mc_index": i, "draws": {k: v for k, v in d.items() if k != "wind_e"}}))
    return specs


def shear_zone(path: ApproachPath) -> tuple[float, float]:
    """Progress s from the first vortex line of the windshear to the second
    (the axis, where G1 passes SHEAR_AXIS_ALTITUDE, +- the vortex spacing). [m]"""
    field = shear_on_glide_path(path, 1.0)
    start, _ = glide_segment(path)
    axis = path.starts[4] + float(field.x_axis[0] - start[0])  # G1 runs north: progress grows with x
    return axis - float(field.spacing[0]), axis + float(field.spacing[0])


def path_environment(specs, path: ApproachPath) -> Environment:
    n = len(specs)
    steady = np.array([s.wind for s in specs], dtype=float).T
    seeds = np.array([s.turbulence_seed if s.turbulence_seed is not None else 0 for s in specs])
    enabled = np.array([s.turbulence_seed is not None for s in specs])
    turb = DrydenTurbulence(seeds, W20=W20, enabled=enabled) if enabled.any() else None
    circulation = np.array([s.shear for s in specs])
    shear = shear_on_glide_path(path, circulation) if (circulation > 0).any() else None
    return Environment(n, steady_wind=steady, turbulence=turb, windshear=shear)


def glide_segment(path: ApproachPath) -> tuple[np.ndarray, float]:
    """(start in FE, length along the slope) of the glide path G1. [m]"""
    st = path.starts
    h_g1, _ = path.altitude(np.array([st[4]]))
    start = np.array([path.final_start[0] + (st[4] - st[2]), path.final_start[1], -h_g1[0]])
    return start, float((st[5] - st[4]) / np.cos(path.glide))


def shear_on_glide_path(path: ApproachPath, circulation) -> Windshear:
    """The windshear vortices of the windshear scenarios, their axis where G1
    passes SHEAR_AXIS_ALTITUDE (:func:`shear_axis_progress`)."""
    start, length = glide_segment(path)
    return Windshear.on_segment(start, 0.0, path.glide, length, axis_altitude=SHEAR_AXIS_ALTITUDE,
                                circulation=circulation)


def manoeuvre_specs(names) -> list[AircraftSpec]:
    steps = {Scenario.ALTITUDE_STEP: {"dh": 30.0}, Scenario.AIRSPEED_STEP: {"dVA": 13.0},
             Scenario.LATERAL_STEP: {"dlateral": 30.0}}
    return [AircraftSpec(name, f"{name} at t = {MANOEUVRE_STEP_TIME:g} s", extra={"step": steps[name]})
            for name in names]


def margin_specs() -> list[AircraftSpec]:
    specs = [AircraftSpec(Scenario.MARGINS, f"extra delay {d:.2f} s", delay=float(d), extra={"grid": "delay", "value": float(d)})
             for d in DELAY_GRID]
    for group in LOOP_GROUPS:
        specs += [AircraftSpec(Scenario.MARGINS, f"{group} gain x{k}", extra={"grid": group, "value": float(k)})
                  for k in GAIN_GRID]
    return specs


def gain_matrix(specs) -> np.ndarray:
    g = np.ones((len(INCREMENTS), len(specs)))
    for i, s in enumerate(specs):
        group = s.extra.get("grid")
        if group in LOOP_GROUPS:
            for ctl in LOOP_GROUPS[group]:
                g[INCREMENTS.index(ctl), i] = s.extra["value"]
    return g


def nominal_duration(path: ApproachPath) -> float:
    """The path's length over VA_ref. [s]"""
    return path.length_3d() / VA_REF

