"""The closed-loop simulator: hold, delay, adapter, per-aircraft ends, recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rcam_bench.controller import BaseController, PerAircraft
from rcam_bench.errors import StateError
from rcam_bench.evaluation.references import StraightLine
from rcam_bench.evaluation.simulator import fly
from rcam_bench.model.trim import trim
from rcam_bench.plugins.loader import load_controller

REPO = Path(__file__).resolve().parents[2]
"""The repository: tests name its files from here, whatever the working folder."""


@pytest.fixture(scope="module")
def batch():
    return trim(np.full(3, 80.0), 0.0, mass=np.array([100000.0, 125000.0, 150000.0]),
                xcg=np.array([0.15, 0.23, 0.31]), zcg=np.array([0.0, 0.1, 0.21]))


class Gains(BaseController):
    """A linear batch controller: wings level, speed and height hold."""

    name = "gains"

    def reset(self, n, info):
        super().reset(n, info)
        self.integral = np.zeros(n)

    def step(self, t, m, r):
        self.integral += r["e_vert"] * self.info.sample_time
        inc = np.zeros((5, m.n))
        inc[0] = 1.0 * m["phi"] + 0.5 * m["p"]
        inc[1] = 0.5 * m["q"] + 0.002 * r["e_vert"] + 0.0002 * self.integral
        inc[2] = 1.0 * m["r"]
        inc[3] = inc[4] = 0.01 * (r["VA_ref"] - m["VA"])
        return inc


class OneAircraft:
    """The same law for one aircraft, with dicts of floats."""

    def reset(self, info):
        self.integral = 0.0
        self.ts = info.sample_time

    def step(self, t, m, r):
        self.integral += r["e_vert"] * self.ts
        th = 0.01 * (r["VA_ref"] - m["VA"])
        return [1.0 * m["phi"] + 0.5 * m["p"], 0.5 * m["q"] + 0.002 * r["e_vert"] + 0.0002 * self.integral,
                1.0 * m["r"], th, th]


def test_scalar_adapter_flies_like_the_batch_controller(batch):
    a = fly(batch, Gains(), 20.0, references=StraightLine(step_time=5.0, dh=20.0))
    b = fly(batch, PerAircraft(OneAircraft), 20.0, references=StraightLine(step_time=5.0, dh=20.0))
    np.testing.assert_allclose(a.states, b.states, rtol=0, atol=1e-12)
    assert np.ptp(a["z_e"]) > 1.0  # the step did something


class Step(BaseController):
    """Increment of 1 deg on dA (and 0.5 deg on TH1) from t = 1 s."""

    sample_time = 0.02

    def step(self, t, m, r):
        inc = np.zeros((5, m.n))
        if t >= 1.0:
            inc[0] = np.radians(1.0)
            inc[3] = np.radians(0.5)
        return inc


def test_zero_order_hold_and_delay_are_exact(batch):
    delays = np.array([0.0, 0.1, 0.5])
    rec = fly(batch, Step(), 3.0, delays=delays)
    dA_cmd = rec["dA_cmd"] - batch.controls[0]
    for i, d in enumerate(delays):
        arrive = np.flatnonzero(dA_cmd[:, i] > 0)[0]
        assert rec.t[arrive] == pytest.approx(1.0 + d, abs=1e-9)
        assert dA_cmd[arrive, i] == pytest.approx(np.radians(1.0))
    # The held increment itself changes only at sample times.
    changes = np.flatnonzero(np.diff(rec["dA_inc"][:, 0]) != 0) + 1
    assert changes.size >= 1  # the step is held: an empty selection would pass the check below
    assert np.allclose(rec.t[changes] % 0.02, 0.0, atol=1e-9) or np.allclose((rec.t[changes] % 0.02) - 0.02, 0.0, atol=1e-9)


class SlowStep(Step):
    sample_time = 0.1


def test_hold_between_slow_samples(batch):
    rec = fly(batch, SlowStep(), 2.0)
    inc = rec["dA_inc"][:, 0]
    first = np.flatnonzero(inc > 0)[0]
    assert rec.t[first] == pytest.approx(1.0)
    # Sampled at 0.1 s, a command at 0.95 s would have waited for 1.0 s.
    assert np.all(inc[(rec.t > 0.9) & (rec.t < 1.0 - 1e-9)] == 0)


@pytest.mark.parametrize("t_final", [float("inf"), 1e300, [1.0, 1e300, 1.0]])
def test_a_flight_time_with_no_step_count_is_one_line(batch, t_final):
    """inf or 1e300 s made numpy's cast warn and the step count overflow (a
    traceback out of `check --duration 1e300`)."""
    with pytest.raises(StateError, match=r"t_final must be a finite time in seconds, received"):
        fly(batch, Step(), t_final)


def test_bad_delay_and_sample_time(batch):
    with pytest.raises(StateError, match=r"delays must lie in 0 to 0.5 s and be multiples of the plant step 0.01 s"):
        fly(batch, Step(), 1.0, delays=[0.0, 0.015, 0.0])
    with pytest.raises(StateError, match=r"delays must lie in 0 to 0.5 s"):
        fly(batch, Step(), 1.0, delays=0.6)

    class Odd(Step):
        sample_time = 0.015

    with pytest.raises(StateError, match=r"sample_time 0.015 s is not a positive multiple of the plant step 0.01 s"):
        fly(batch, Odd(), 1.0)


def test_engine_failure_event_and_per_aircraft_time_limits(batch):
    fail = np.array([[2.0, np.inf, np.inf], [np.inf, np.inf, 3.0]])
    rec = fly(batch, Gains(), np.array([5.0, 4.0, 6.0]), engine_failure_time=fail, references=StraightLine())
    kinds = [(e.kind, e.aircraft, e.detail, round(e.t, 2)) for e in rec.events if e.kind == "engine failure"]
    assert kinds == [("engine failure", 0, "engine 1", 2.0), ("engine failure", 2, "engine 2", 3.0)]
    assert [rec.time(i)[-1] for i in range(3)] == pytest.approx([5.0, 4.0, 6.0])
    assert rec.end_reason == ["time limit"] * 3
    assert rec["TH1_pos"][-1, 0] < rec["TH1_pos"][0, 0] - np.radians(1.0)
    assert rec.failed[-1, 0, 0] and not rec.failed[-1, 1, 0]


def test_a_diverging_aircraft_ends_alone(batch):
    class Roll(BaseController):
        def step(self, t, m, r):
            inc = np.zeros((5, m.n))
            inc[0, 1] = -np.radians(25.0)  # aircraft 1 rolls right until past 90 deg
            inc[0, [0, 2]] = 1.0 * m["phi"][[0, 2]] + 0.5 * m["p"][[0, 2]]
            return inc

    rec = fly(batch, Roll(), 20.0)
    assert rec.end_reason[1].startswith("diverged: |phi| > 90 deg at t = ")
    assert rec.end_reason[0] == rec.end_reason[2] == "time limit"
    assert np.abs(rec.channel("phi", 1)).max() <= np.pi / 2
    assert rec.time(0)[-1] == pytest.approx(20.0)


def test_template_holds_wings_level(batch):
    controller, _ = load_controller(str(REPO / "controllers/template.py"))
    disturbed = batch.state.copy()
    disturbed[3] += np.radians(10.0)  # start banked 10 deg
    rec = fly(batch, controller, 30.0, state=disturbed)
    assert rec.error is None and rec.completed.all()
    assert np.abs(rec["phi"][-1]).max() < np.radians(0.5)


def test_recorded_channels(batch):
    rec = fly(batch, Gains(), 1.0, references=StraightLine(), record_every=2)
    assert rec.t[1] == pytest.approx(0.02)
    for name in ("VA", "nz", "u_b", "dT_pos", "dT_cmd", "dT_inc", "e_lat", "VA_ref", "WxE"):
        assert rec[name].shape == (len(rec.t), 3)
    assert rec["VA_ref"][0] == pytest.approx(80.0)
    with pytest.raises(KeyError, match="unknown channel 'VAref'"):
        rec["VAref"]


_MULTIPLE = "s is not a positive multiple of the plant step 0.01 s"


@pytest.mark.parametrize("isolate", [False, True])
@pytest.mark.parametrize("ts, said", [
    ("float('inf')", f"inf {_MULTIPLE}"), ("10**400", f"inf {_MULTIPLE}"), ("float('nan')", f"nan {_MULTIPLE}"),
    ("0.015", f"0.015 {_MULTIPLE}"),
    # Rounds to no plant step at all: a flight that never advanced (it hung at t = 0).
    ("1e-300", f"1e-300 {_MULTIPLE}"), ("0.004", f"0.004 {_MULTIPLE}"),
    ("1e300", "1e+300 s is more plant steps than a flight can count"),
    # A bool is no number of seconds (True had flown as 1 s); numpy's numbers are numbers.
    ("True", "True is not a number of seconds"), ("'0.02'", "'0.02' is not a number of seconds"),
    ("np.float32(0.02)", f"0.019999999552965164 {_MULTIPLE}"),
])
def test_an_impossible_sample_time_is_one_line_before_any_flight(tmp_path, ts, said, isolate):
    from typer.testing import CliRunner

    from rcam_bench.cli import app

    path = tmp_path / "odd_time.py"
    path.write_text("import numpy as np\nclass C:\n    sample_time = " + ts + "\n"
                    "    def reset(self, n, info): self.n = n\n"
                    "    def step(self, t, m, r): return np.zeros((5, self.n))\n")
    args = ["--isolate"] if isolate else []
    res = CliRunner().invoke(app, ["evaluate", str(path), "--scenario", "nominal", "--no-report", "--no-rerun",
                                   "--out", str(tmp_path / "o"), *args])
    assert res.exit_code == 2, res.output
    assert res.output.splitlines()[0].startswith(f"error: controller sample_time {said}"), res.output
    res = CliRunner().invoke(app, ["check", str(path), *args])
    assert res.exit_code == 1 and f"PROBLEM: controller sample_time {said}" in res.output


def test_a_numpy_sample_time_flies_as_its_float(batch):
    """np.int64(1) and np.float64(0.04) are sample times like 1.0 and 0.04 s; at 0.04 s the
    controller is asked every fourth plant step."""
    from rcam_bench.controller import claimed_sample_time
    from rcam_bench.evaluation.simulator import ClosedLoop, sample_time_problem

    assert claimed_sample_time(np.int64(1)) == 1.0 and type(claimed_sample_time(np.int64(1))) is float
    assert sample_time_problem(np.float64(0.04)) is None and sample_time_problem(np.int64(1)) is None
    assert ClosedLoop(batch, np.int64(1), 2.0).ratio == 100
    assert ClosedLoop(batch, np.float64(0.04), 2.0).ratio == 4


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_the_plant_refuses_steps_past_its_records(batch, backend):
    """The compiled loop checks no index: asked for steps beyond the last, it
    would write past the records' end (the heap corrupted, the process
    aborted by the allocator). The batch refuses instead, and flies on."""
    from rcam_bench.evaluation.simulator import ClosedLoop

    loop = ClosedLoop(batch, 0.02, 1.0, backend=backend)
    plant = loop.plant
    hold = np.zeros((1, 5, batch.aircraft.n))
    plant.advance(hold, plant.steps + 1)  # every step there is, records 0 to 100
    with pytest.raises(ValueError, match="cannot advance 1 plant steps from step 101: the last is step 100"):
        plant.advance(hold, 1)
    plant.advance(hold, 0)  # measuring the state still works
    assert plant.records == plant.k_max


@pytest.mark.parametrize("kw, says", [
    (dict(t_final=float("nan")), "t_final must be a positive, finite time in seconds, received nan"),
    (dict(t_final="1"), "t_final must be a positive, finite time in seconds, received '1'"),
    (dict(t_final=1.0, dt=10.0), "t_final 1 s is shorter than half a plant step (dt = 10 s)"),
    (dict(t_final=1.0, dt=1e-300), "t_final 1 s is 1e+300 steps of dt = 1e-300 s"),
    (dict(t_final=1.0, record_every=0), "record_every: give a whole number of plant steps >= 1, received 0"),
    (dict(t_final=1.0, record_every=2.5), "record_every: give a whole number of plant steps >= 1, received 2.5"),
    (dict(t_final=1.0, wind=np.zeros(3)), "wind: expected the wind and gust inputs, or an environment, an array "
                                          "of shape (6, 3)"),
    (dict(t_final=1.0, engine_failure_time=np.zeros(5)), "engine_failure_time: expected when engines 1 and 2 fail"),
    (dict(t_final=1.0, engine_failure_time=np.full((2, 3), np.nan)), "or inf for an engine that never fails"),
    # Complex had flown with its imaginary part dropped (a warning only), text ended in numpy's or Python's errors.
    (dict(t_final=1.0, dt="0.01"), "dt must be a positive step in seconds, received '0.01'"),
    (dict(t_final=1.0, wind=np.zeros(6) + 1j), "wind: expected an array of real numbers; received an array of "
                                               "complex128, shape (6,)"),
    (dict(t_final=1.0, increments="zero"), "increments: expected an array of real numbers; received 'zero' (<U4)"),
    (dict(t_final=1.0, engine_failure_time="later"), "engine_failure_time: expected an array of real numbers"),
])
def test_simulate_refuses_what_it_cannot_fly_in_one_line(batch, kw, says):
    """NaN had ended in round()'s ValueError, record_every=0 in a ZeroDivisionError, a wind of the wrong shape
    in numpy's broadcasting error, dt longer than the flight in 't_final must be positive, received 0.0'."""
    from rcam_bench.evaluation.simulator import simulate

    with pytest.raises(StateError) as caught:
        simulate(batch.state, batch.controls, batch.aircraft, **kw)
    assert says in str(caught.value)


def test_simulate_and_fly_refuse_a_batch_or_controller_they_cannot_fly_in_one_line(batch):
    from rcam_bench.errors import ParameterError
    from rcam_bench.evaluation.simulator import fly, simulate

    with pytest.raises(StateError, match=r"^initial state: expected an array of real numbers; received an array of "
                                         r"complex128, shape \(12, 3\)$"):
        simulate(batch.state + 0j, batch.controls, batch.aircraft, 1.0)
    with pytest.raises(StateError, match=r"^initial controls: expected an array of real numbers; received None"):
        simulate(batch.state, None, batch.aircraft, 1.0)
    with pytest.raises(StateError, match=r"^aircraft: expected an rcam_bench Aircraft .*, received NoneType$"):
        simulate(batch.state, batch.controls, None, 1.0)
    with pytest.raises(StateError, match=r"^trim: expected a trim point \(rcam_bench.trim\(...\)\), received dict$"):
        fly({"state": batch.state}, Gains(), 1.0)

    class NoStep:
        sample_time = 0.02

        def reset(self, n, info):
            pass

    # Each had ended in an AttributeError: None's at the flight's reset, NoStep's at its first step.
    for controller, lacks in ((None, r"NoneType has no reset\(\) and no step\(\)"), (NoStep(), r"NoStep has no step")):
        with pytest.raises(ParameterError, match=r"^controller: expected an object with reset\(n, info\) and step"
                                                 r"\(t, measurements, references\) .*; " + lacks):
            fly(batch, controller, 1.0)


def test_a_wind_or_failure_time_of_one_column_is_every_aircraft_s(batch):
    """(2,) engine-failure times are engines 1 and 2 for every aircraft (at n = 2 numpy had broadcast them per
    aircraft); (6,) a wind for every aircraft (it had been refused by numpy unless n = 6)."""
    from rcam_bench.evaluation.simulator import simulate

    n = batch.n
    one = simulate(batch.state, batch.controls, batch.aircraft, 2.0, engine_failure_time=np.array([1.0, np.inf]),
                   wind=np.array([3.0, -2.0, 0.0, 0.0, 0.0, 0.0]))
    every = simulate(batch.state, batch.controls, batch.aircraft, 2.0,
                     engine_failure_time=np.array([[1.0] * n, [np.inf] * n]),
                     wind=np.tile([[3.0], [-2.0], [0.0], [0.0], [0.0], [0.0]], n))
    np.testing.assert_array_equal(one.states, every.states)
    assert one.failed[-1, 0].all() and not one.failed[-1, 1].any()
