"""What an evaluation is made of, as types: its flights, its scenarios and
the scenario groups a criteria file may name (evaluation.md sections 2-4).

Each is a StrEnum whose members are their names in the files (criteria
TOML, results.json, the command line), so a member equals its name and the
files are unchanged; code compares against members, never against strings
spelled out again.
"""

from __future__ import annotations

from enum import StrEnum


class FlightKind(StrEnum):
    """The flights of an evaluation (flown side by side in one batch); scoring
    reads each kind its own way (a path to its gate, steps over a fixed time,
    the margins grid)."""

    PATH = "path"
    MANOEUVRES = "manoeuvres"
    MARGINS = "margins"


class Scenario(StrEnum):
    """The scenarios of evaluation.md sections 2-4, in the order they are reported."""

    NOMINAL = "nominal"
    CROSSWIND = "crosswind"
    TURBULENCE = "turbulence"
    ENGINE_FAILURE = "engine-failure"
    WINDSHEAR = "windshear"
    WINDSHEAR_SEVERE = "windshear-severe"
    CORNERS = "corners"
    MONTE_CARLO = "monte-carlo"
    ALTITUDE_STEP = "altitude-step"
    AIRSPEED_STEP = "airspeed-step"
    LATERAL_STEP = "lateral-step"
    MARGINS = "margins"

    @property
    def flight(self) -> FlightKind:
        """The flight the scenario's aircraft fly in."""
        if self is Scenario.MARGINS:
            return FlightKind.MARGINS
        if self in (Scenario.ALTITUDE_STEP, Scenario.AIRSPEED_STEP, Scenario.LATERAL_STEP):
            return FlightKind.MANOEUVRES
        return FlightKind.PATH


class ScenarioGroup(StrEnum):
    """Names a criteria file may give in ``scenarios`` for several scenarios at once."""

    DETERMINISTIC = "deterministic"
    TURBULENCE_SCENARIOS = "turbulence-scenarios"
    EVERY_SCENARIO = "every-scenario"
    MANOEUVRES = "manoeuvres"

    @property
    def members(self) -> tuple[Scenario, ...]:
        if self is ScenarioGroup.DETERMINISTIC:
            return (Scenario.NOMINAL, Scenario.CROSSWIND, Scenario.ENGINE_FAILURE, Scenario.WINDSHEAR,
                    Scenario.CORNERS)
        if self is ScenarioGroup.TURBULENCE_SCENARIOS:
            return (Scenario.TURBULENCE, Scenario.MONTE_CARLO)
        kind = FlightKind.PATH if self is ScenarioGroup.EVERY_SCENARIO else FlightKind.MANOEUVRES
        return tuple(s for s in Scenario if s.flight is kind)


def of_flight(kind: FlightKind) -> tuple[Scenario, ...]:
    """The scenarios flown in ``kind``, in order."""
    return tuple(s for s in Scenario if s.flight is kind)
