"""The signal registry is what scoring computes and what criteria may name."""

from __future__ import annotations

from pathlib import Path

import pytest

import rcam_bench
from rcam_bench.evaluation.criteria import CriteriaError, parse_criteria
from rcam_bench.evaluation.evaluate import aircraft_view, margins
from rcam_bench.evaluation.signals import CONTEXT, SIGNALS

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def flown():
    # The template: the signals scoring computes do not depend on the controller, and it flies cheaply.
    res = rcam_bench.evaluate(str(REPO / "controllers/template.py"), scenarios=["nominal", "lateral-step", "margins"])
    return {f.name: f for f in res.flights}


def _declared(*kinds):
    return {name for name, s in SIGNALS.items() if s.kind in kinds}


def test_a_path_aircraft_has_every_sample_signal_and_nothing_undeclared(flown):
    f = flown["path"]
    view = aircraft_view(f, 0, f.specs[0])
    assert set(view.signals) - set(CONTEXT) == _declared("sample")


def test_a_manoeuvre_aircraft_adds_the_step_responses(flown):
    f = flown["manoeuvres"]
    view = aircraft_view(f, 0, f.specs[0])
    assert set(view.signals) - set(CONTEXT) == _declared("sample", "response")


def test_the_margins_flight_gives_every_margin_signal(flown):
    f = flown["margins"]
    m = margins({i: aircraft_view(f, i, s) for i, s in enumerate(f.specs)}, f.specs)
    assert _declared("margin") <= set(m)


BASE = """schema = "rcam-bench-criteria/1"
evaluation = "rcam-bench-v2"
description = "one criterion"
[[criterion]]
id = "x"
description = "x"
metric = "{metric}"
signal = "{signal}"
scenarios = ["{scenario}"]
limit = 1.0
unit = "{unit}"
provenance = "test"
"""


@pytest.mark.parametrize("metric, signal, scenario, unit, why", [
    ("max_abs", "delay_margin", "nominal", "s", "metric 'max_abs' cannot read signal 'delay_margin' (a margin signal)"),
    ("margin", "e_lat", "margins", "m", "metric 'margin' cannot read signal 'e_lat' (a sample signal)"),
    ("rise_time", "e_lat", "altitude-step", "s", "metric 'rise_time' cannot read signal 'e_lat'"),
    ("completed", "phi", "nominal", "-", "metric 'completed' cannot read signal 'phi'"),
    ("max_abs", "e_lat", "margins", "m", "the margins scenario is scored with metric \"margin\" only"),
])
def test_a_criterion_whose_metric_cannot_read_its_signal_is_refused_in_one_line(metric, signal, scenario, unit, why):
    with pytest.raises(CriteriaError) as err:
        parse_criteria(BASE.format(metric=metric, signal=signal, scenario=scenario, unit=unit), "c.toml")
    assert why in str(err.value) and "\n" not in str(err.value)
