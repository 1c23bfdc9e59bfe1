"""The first seconds of a path scenario, flown as the evaluation flies it,
for the tests of controllers from other toolchains."""

from __future__ import annotations

import numpy as np

from rcam_bench.evaluation import scenarios as S
from rcam_bench.evaluation.evaluate import Flight, flight_setup
from rcam_bench.evaluation.kinds import FlightKind
from rcam_bench.evaluation.path import ApproachPath
from rcam_bench.evaluation.simulator import fly
from rcam_bench.plugins.runner import make_runner


def path_flight(spec, params=None, isolate=False, scenario="nominal", t_final=70.0):
    """(record, runner) of the first t_final seconds of ``scenario`` (70 s: the
    first leg, the turn and the start of the second leg)."""
    path = ApproachPath()
    setup = flight_setup([Flight(FlightKind.PATH, S.path_batch([scenario], path))], path)
    setup["t_final"] = np.minimum(setup["t_final"], t_final)
    runner = make_runner(spec, params, isolate=isolate)
    try:
        rec = fly(controller=runner, **setup)
    finally:
        runner.close()
    assert rec.error is None and rec.end_reason == ["time limit"], (rec.error, rec.end_reason)
    return rec, runner


def increments(spec, **kw):
    """(increments (k, 5) of the one aircraft, runner)."""
    rec, runner = path_flight(spec, **kw)
    return rec.increments[: rec.end_index[0] + 1, :, 0], runner
