"""The scenarios of evaluation.md sections 2, 3 and 5 as batches of aircraft.

Three batched flights make a whole evaluation: every path scenario
together (one aircraft per scenario, 16 corners, N Monte-Carlo aircraft),
the three manoeuvres together, and the robustness margins (a grid of
extra delays and of gain factors per loop group, 47 aircraft).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rcam_bench.environment import DrydenTurbulence, Environment, Windshear
from rcam_bench.errors import RcamBenchError
from rcam_bench.evaluation.criteria import MANOEUVRES, PATH_SCENARIOS
from rcam_bench.evaluation.path import ApproachPath

VA_REF = 80.0
CROSSWIND = (-10.61, -10.61, 0.0)
"""15 m/s from 045 deg in FE (north, east, down). [m/s]"""
TURBULENCE_SEED = 1
W20 = 15.4
SHEAR = {"windshear": 20000.0, "windshear-severe": 30000.0}
SHEAR_AXIS_ALTITUDE = 400.0
FAILURE_INTO_L2 = 1000.0
TIME_FACTOR = 1.3
DELAY_GRID = tuple(np.round(np.arange(0.0, 0.5001, 0.05), 2))
GAIN_GRID = (0.25, 0.35, 0.5, 0.71, 1.0, 1.41, 2.0, 2.83, 4.0)
LOOP_GROUPS = {"elevator": ("dT",), "throttles": ("TH1", "TH2"), "aileron": ("dA",), "rudder": ("dR",)}
MANOEUVRE_STEP_TIME = 10.0
MANOEUVRE_DURATION = 120.0
MARGIN_DURATION = 120.0
MARGIN_OFFSET = 5.0


class ScenarioError(RcamBenchError):
    """An unknown scenario or a bad Monte-Carlo request."""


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


def check_scenarios(names) -> list[str]:
    known = PATH_SCENARIOS + MANOEUVRES + ("margins",)
    for s in names:
        if s not in known:
            import difflib

            close = difflib.get_close_matches(s, known, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ScenarioError(f"unknown scenario {s!r}{hint}; scenarios are {', '.join(known)}")
    return list(dict.fromkeys(names))


def path_batch(scenarios, path: ApproachPath, monte_carlo: int = 0, seed: int = 0) -> list[AircraftSpec]:
    """The aircraft of the path scenarios requested (monte-carlo needs N > 0)."""
    specs: list[AircraftSpec] = []
    fail_at = path.starts[2] + FAILURE_INTO_L2
    for name in scenarios:
        if name == "nominal":
            specs.append(AircraftSpec(name, "nominal"))
        elif name == "crosswind":
            specs.append(AircraftSpec(name, "crosswind 15 m/s from 045", wind=CROSSWIND))
        elif name == "turbulence":
            specs.append(AircraftSpec(name, "crosswind + moderate turbulence", wind=CROSSWIND,
                                      turbulence_seed=TURBULENCE_SEED))
        elif name == "engine-failure":
            specs.append(AircraftSpec(name, "engine 1 fails 1000 m into L2", fail_engine1_progress=fail_at))
        elif name in SHEAR:
            specs.append(AircraftSpec(name, f"downburst, circulation {SHEAR[name]:.0f} m^2/s", shear=SHEAR[name]))
        elif name == "corners":
            for mass in (100000.0, 150000.0):
                for xcg in (0.15, 0.31):
                    for zcg in (0.0, 0.21):
                        for delay in (0.0, 0.1):
                            specs.append(AircraftSpec(
                                name, f"{mass / 1000:.0f} t, xcg {xcg} c, zcg {zcg} c, delay {delay} s",
                                mass=mass, xcg=xcg, zcg=zcg, delay=delay, wind=CROSSWIND))
        elif name == "monte-carlo":
            specs += monte_carlo_batch(monte_carlo, seed)
    return specs


def monte_carlo_batch(n: int, seed: int) -> list[AircraftSpec]:
    """N aircraft: uniform mass, xcg, zcg, delay; wind 10-20 m/s from a uniform
    direction among those leaving at most 5 m/s of tailwind on G1 (course 000)."""
    if n <= 0:
        raise ScenarioError("the monte-carlo scenario needs --monte-carlo N with N > 0")
    rng = np.random.default_rng(seed)
    specs = []
    for i in range(n):
        mass = rng.uniform(100000.0, 150000.0)
        xcg, zcg = rng.uniform(0.15, 0.31), rng.uniform(0.0, 0.21)
        delay = round(float(rng.uniform(0.0, 0.1)), 2)
        speed = rng.uniform(10.0, 20.0)
        while True:
            frm = rng.uniform(0.0, 2 * np.pi)  # direction the wind blows from
            tail = -speed * np.cos(frm)        # wind component along course 000
            if tail <= 5.0:
                break
        wind = (-speed * np.cos(frm), -speed * np.sin(frm), 0.0)
        tseed = int(seed * 100003 + i + 1)
        specs.append(AircraftSpec("monte-carlo", f"MC {i}: {mass / 1000:.1f} t, {speed:.1f} m/s from "
                                  f"{np.degrees(frm):.0f} deg", mass=mass, xcg=xcg, zcg=zcg, delay=delay,
                                  wind=wind, turbulence_seed=tseed))
    return specs


def path_environment(specs, path: ApproachPath) -> Environment:
    n = len(specs)
    steady = np.array([s.wind for s in specs], dtype=float).T
    seeds = np.array([s.turbulence_seed if s.turbulence_seed is not None else 0 for s in specs])
    enabled = np.array([s.turbulence_seed is not None for s in specs])
    turb = DrydenTurbulence(seeds, W20=W20, enabled=enabled) if enabled.any() else None
    circulation = np.array([s.shear for s in specs])
    shear = None
    if (circulation > 0).any():
        st = path.starts
        h_g1, _ = path.altitude(np.array([st[4]]))
        start = np.array([path.final_start[0] + (st[4] - st[2]), path.final_start[1], -h_g1[0]])
        length = (st[5] - st[4]) / np.cos(path.glide)
        shear = Windshear.on_segment(start, 0.0, path.glide, length, axis_altitude=SHEAR_AXIS_ALTITUDE,
                                     circulation=circulation)
    return Environment(n, steady_wind=steady, turbulence=turb, windshear=shear)


def manoeuvre_specs(names) -> list[AircraftSpec]:
    steps = {"altitude-step": {"dh": 30.0}, "airspeed-step": {"dVA": 13.0}, "lateral-step": {"dlateral": 30.0}}
    return [AircraftSpec(name, f"{name} at t = {MANOEUVRE_STEP_TIME:g} s", extra={"step": steps[name]})
            for name in names]


def margin_specs() -> list[AircraftSpec]:
    specs = [AircraftSpec("margins", f"extra delay {d:.2f} s", delay=float(d), extra={"grid": "delay", "value": float(d)})
             for d in DELAY_GRID]
    for group in LOOP_GROUPS:
        specs += [AircraftSpec("margins", f"{group} gain x{k}", extra={"grid": group, "value": float(k)})
                  for k in GAIN_GRID]
    return specs


def gain_matrix(specs) -> np.ndarray:
    from rcam_bench.controller import INCREMENTS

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

