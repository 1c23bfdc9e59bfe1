"""The signals a criterion may name, declared once.

Scoring computes them (:func:`rcam_bench.evaluation.evaluate.aircraft_signals`
and :func:`~rcam_bench.evaluation.evaluate.margins`), the criteria loader
accepts exactly these names and checks that a criterion's metric can read
its signal's kind, and the report picks the figure that shows each one.
``tests/evaluation/test_signals.py`` checks that scoring produces every
signal declared here, and nothing undeclared.
"""

from __future__ import annotations

from dataclasses import dataclass

from rcam_bench.controller import INCREMENTS

LOOP_GROUPS = {"elevator": ("dT",), "throttles": ("TH1", "TH2"), "aileron": ("dA",), "rudder": ("dR",)}
"""The margins flight's loop groups: the controller outputs each gain factor scales."""


@dataclass(frozen=True)
class Signal:
    """One signal criteria may name.

    kind: "sample" (a value per recorded sample of an aircraft), "response"
        (a manoeuvre's step response, per sample), "margin" (a number the
        margins flight's grid gives), "run" (the whole flight: completed or
        not), "population" (the Monte-Carlo aircraft).
    unit: the SI unit of the values (criteria convert to their own unit).
    figure: the report's figure that draws it ("errors", "histories",
        "controls", "response", "margins", "track", "distributions").
    """

    name: str
    kind: str
    unit: str
    figure: str
    doc: str


def _declare() -> tuple[Signal, ...]:
    sample = [
        Signal("e_lat", "sample", "m", "errors", "lateral error, positive right of the path"),
        Signal("e_vert", "sample", "m", "errors", "vertical error h - h_ref, positive above the path"),
        Signal("dVA", "sample", "m/s", "histories", "airspeed error VA - VA_ref"),
        Signal("dnz", "sample", "-", "histories", "nz less the coordinated turn's 1/cos(phi_ref) [g]"),
        Signal("ny", "sample", "-", "histories", "lateral load factor [g]"),
        Signal("phi", "sample", "rad", "histories", "bank angle"),
        Signal("beta", "sample", "rad", "histories", "sideslip"),
        Signal("alpha", "sample", "rad", "histories", "angle of attack"),
        Signal("airspeed_over_stall", "sample", "-", "histories", "VA over the stall speed of the aircraft's mass"),
        Signal("rate_limited", "sample", "-", "controls", "true where some surface or engine runs at >= 98 % of its "
                                                          "rate limit"),
        Signal("position_limited", "sample", "-", "controls", "true where some surface or engine is at a position "
                                                              "limit"),
    ]
    sample += [Signal(f"rate_ratio_{c}", "sample", "-", "controls", f"|rate of {c}| over its rate limit "
                      "(NaN for a failed engine)") for c in INCREMENTS]
    response = [Signal(f"{k}_response", "response", unit, "response", f"the {k} step's response")
                for k, unit in (("altitude", "m"), ("airspeed", "m/s"), ("lateral", "m"))]
    margin = [Signal("delay_margin", "margin", "s", "margins", "largest extra delay of the grid still stable")]
    for group in LOOP_GROUPS:
        margin += [Signal(f"gain_{side}_{group}", "margin", "-", "margins",
                          f"{'smallest' if side == 'low' else 'largest'} gain factor on the {group} still stable")
                   for side in ("low", "high")]
    return (*sample, *response, *margin,
            Signal("run", "run", "-", "track", "the flight completed (1) or not (0)"),
            Signal("aircraft", "population", "-", "distributions", "the Monte-Carlo aircraft"))


CONTEXT = ("segment", "s", "failed")
"""Per-sample context scoring computes beside the signals (the window a
criterion selects, the place a value is reached); not nameable by criteria."""

REGISTRY = _declare()
SIGNALS = {s.name: s for s in REGISTRY}
"""Name -> :class:`Signal`."""

KINDS_OF_METRIC = {"completed": ("run",), "margin": ("margin",), "population": ("population",),
                   "rise_time": ("response",), "settling_time": ("response",), "overshoot": ("response",)}
"""The signal kinds a metric reads; every other metric reads samples (or responses)."""


def kinds_for(metric: str) -> tuple[str, ...]:
    return KINDS_OF_METRIC.get(metric, ("sample", "response"))
