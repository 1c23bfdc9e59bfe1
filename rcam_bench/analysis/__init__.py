"""Open-loop analysis of the RCAM: ``analyze()`` returns every section as data.

Sections (the subjects of the RCAM report's chapters 3 and 4): trim point
and trim curves, linear model, modes across the envelope, frequency
responses, steady-flight performance, turning performance, engine failure
and the minimum control speed, the windshear along the glide path, and the
back side of the power curve. All SI units and radians; the JSON written
by ``rcam-bench analyze --json`` is :meth:`Analysis.to_dict`, whose
``speeds`` entry holds {"stall", "min_drag", "min_power", "vmc"} in m/s.
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass

SECTIONS = ("trim", "trim_curves", "linear_model", "modes", "frequency_responses", "performance",
            "performance_by_mass", "turning", "engine_failure", "windshear", "backside")


@dataclass
class Analysis:
    """The open-loop analysis at one condition (airspeed VA, mass)."""

    VA: float
    mass: float
    sections: dict

    @property
    def speeds(self) -> dict:
        perf = self.sections["performance"]
        return {"stall": perf["stall_speed"], "min_drag": perf["min_drag_speed"],
                "min_power": perf["min_power_speed"], "vmc": self.sections["engine_failure"]["vmc"]}

    def to_dict(self) -> dict:
        return {"schema": "rcam-bench-analysis/1", "condition": {"VA": self.VA, "mass": self.mass},
                "speeds": self.speeds, **self.sections}


def analyze(VA: float = 80.0, mass: float = 120000.0) -> Analysis:
    """Compute every section at airspeed VA [m/s] and mass [kg] (cg 0.23 c)."""
    # Here, not at the top: a report reads the analysis from the cache, and the
    # computation's python-control takes a second to import.
    from rcam_bench.analysis import compute as C

    sections = {
        "trim": C.trim_point(VA, mass),
        "linear_model": C.linear_model(VA, mass),
        "modes": C.modes_table(VA),
        "frequency_responses": C.frequency_responses(VA, mass),
        "turning": C.turning(mass, VA),
        "engine_failure": C.engine_failure(mass, VA),
        "windshear": C.windshear_profile(VA),
        **copy.deepcopy(_by_mass(mass)),
    }
    return Analysis(VA, mass, {name: sections[name] for name in SECTIONS})


@functools.lru_cache(maxsize=4)
def _by_mass(mass: float) -> dict:
    """The sections that do not depend on the airspeed, computed once per mass in a
    process (the report analyses two airspeeds); the same calls give the same numbers."""
    from rcam_bench.analysis import compute as C

    performance = {m: C.performance(m) for m in dict.fromkeys((*C.MASSES, mass))}
    return {"trim_curves": C.trim_curves(), "performance": performance[mass],
            "performance_by_mass": [performance[m] for m in C.MASSES], "backside": C.backside(mass)}


__all__ = ["SECTIONS", "Analysis", "analyze"]
