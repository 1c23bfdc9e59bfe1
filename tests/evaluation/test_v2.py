"""Evaluation version 2: the Monte-Carlo population, the flight plan in the
contract, margins that need regulation, and runs scored on what they flew."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import rcam_bench
from rcam_bench.evaluation import scenarios as S
from rcam_bench.evaluation.criteria import CriteriaError, parse_criteria
from rcam_bench.evaluation.evaluate import clopper_pearson_lower
from rcam_bench.evaluation.path import ApproachPath
from rcam_bench.flightplan import BatchPlan, FlightPlan, chain

HERE = Path(__file__).parent
ROOT = HERE.parents[1]
TEMPLATE = str(ROOT / "controllers" / "template.py")
CONTRACT = str(HERE / "contract_controller.py")


@pytest.mark.parametrize("n, failures, bound", [(300, 0, 0.99235), (300, 9, 0.9531), (230, 0, 0.99000)])
def test_clopper_pearson_lower_bound_against_known_values(n, failures, bound):
    assert clopper_pearson_lower(n - failures, n, 0.90) == pytest.approx(bound, abs=5e-5)


def test_clopper_pearson_against_the_beta_quantile():
    """The exact bound is the 10 % quantile of Beta(k, n - k + 1) (an independent formula)."""
    for n, k in ((50, 47), (1000, 995), (17, 3)):
        assert clopper_pearson_lower(k, n, 0.9) == pytest.approx(stats.beta.ppf(0.1, k, n - k + 1), rel=1e-9)
    assert clopper_pearson_lower(300, 300, 0.9) == pytest.approx(0.1 ** (1 / 300), rel=1e-12)


@pytest.mark.parametrize("speed, lo, hi", [(20.0, -14.48, 104.48), (10.0, -30.0, 120.0)])
def test_wind_rule_directions(speed, lo, hi):
    a, b = S.allowed_wind_directions(speed)
    assert math.degrees(a) == pytest.approx(lo, abs=0.005)
    assert math.degrees(b) == pytest.approx(hi, abs=0.005)


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_no_drawn_aircraft_has_more_than_5_mps_of_tailwind_on_any_course_it_flies(seed):
    specs = S.monte_carlo_batch(300, seed)
    wind = np.array([s.wind for s in specs]).T
    courses = np.radians(np.arange(0.0, 90.01, 0.5))
    tail = np.cos(courses)[:, None] * wind[0] + np.sin(courses)[:, None] * wind[1]
    assert tail.max() <= 5.0 + 1e-9
    speeds = np.hypot(wind[0], wind[1])
    assert speeds.min() >= 10.0 and speeds.max() <= 20.0
    d = [s.extra["draws"] for s in specs]
    assert all(100e3 <= x["mass"] <= 150e3 and 0.15 <= x["xcg"] <= 0.31 and 0 <= x["zcg"] <= 0.21 for x in d)
    assert all(0.0 <= x["delay"] <= 0.1 and abs(x["delay"] * 100 - round(x["delay"] * 100)) < 1e-9 for x in d)
    # The drawn directions fill the allowed interval (not just its middle).
    rel = [(math.radians(x["wind_from_deg"] if x["wind_from_deg"] < 180 else x["wind_from_deg"] - 360)
            - S.allowed_wind_directions(x["wind_speed"])[0]) for x in d]
    width = [np.subtract(*S.allowed_wind_directions(x["wind_speed"])[::-1]) for x in d]
    frac = np.array(rel) / np.array(width)
    assert frac.min() < 0.05 and frac.max() > 0.95


def test_draws_do_not_depend_on_the_campaign_size_and_follow_seedsequence_spawn():
    big, small = S.monte_carlo_batch(300, 3), S.monte_carlo_batch(20, 3)
    assert [s.extra["draws"] for s in big[:20]] == [s.extra["draws"] for s in small]
    child = np.random.SeedSequence(3).spawn(300)[17]
    rng = np.random.default_rng(child)
    assert big[17].mass == rng.uniform(100e3, 150e3)
    assert S.monte_carlo_batch(300, 3, only=17)[0].extra == big[17].extra


@pytest.mark.slow
def test_monte_carlo_aircraft_is_reproduced_alone_whatever_the_batch():
    """Aircraft 4 of a 6-aircraft campaign: flown with the campaign and the
    nominal aircraft, in either order, and alone; every value identical."""
    a = rcam_bench.evaluate(TEMPLATE, monte_carlo=6, scenarios=["monte-carlo"])
    b = rcam_bench.evaluate(TEMPLATE, monte_carlo=6, scenarios=["nominal", "monte-carlo"])
    c = rcam_bench.evaluate(TEMPLATE, monte_carlo=6, monte_carlo_aircraft=4)
    va, vb, vc = (r.monte_carlo["aircraft"] for r in (a, b, c))
    assert vc[0]["index"] == 4 and len(vc) == 1
    assert va[4]["values"] == vb[4]["values"] == vc[0]["values"]
    assert va[4]["draws"] == vc[0]["draws"]
    i = [s.extra.get("mc_index") for s in b.flights[0].specs].index(4)
    np.testing.assert_array_equal(a.flights[0].record.states[:, :, 4], b.flights[0].record.states[:, :, i])


def test_one_batch_for_every_flight_equals_each_flight_alone():
    """The path, a manoeuvre and the margins fly in one batch (one controller,
    reset once); each flight's records and values are those it has alone."""
    both = rcam_bench.evaluate(TEMPLATE, scenarios=["nominal", "altitude-step", "margins"])
    alone = {s: rcam_bench.evaluate(TEMPLATE, scenarios=[s]) for s in ("nominal", "altitude-step", "margins")}
    assert [f.name for f in both.flights] == ["path", "manoeuvres", "margins"]
    assert both.flights[0].record.wall_time == both.flights[2].record.wall_time  # one flight of the batch
    for f, scen in zip(both.flights, ("nominal", "altitude-step", "margins")):
        g = alone[scen].flights[0]
        np.testing.assert_array_equal(f.record.end_index, g.record.end_index)
        assert f.record.end_reason == g.record.end_reason
        np.testing.assert_array_equal(f.record.states, g.record.states)
        np.testing.assert_array_equal(f.record.increments, g.record.increments)
        assert [r for r in both.records if r["scenario"] == scen] == alone[scen].records
    # each flight's record ends where its own aircraft end, not at the batch's last
    assert both.flights[2].record.t[-1] == pytest.approx(120.0)
    assert both.flights[0].record.t[-1] == alone["nominal"].flights[0].record.t[-1] < 100.0


@pytest.mark.slow
def test_a_reference_controller_reproduces_a_monte_carlo_aircraft_alone_bit_for_bit():
    """lqi.py closes its loops through per-aircraft matrix products: aircraft 4
    flown in its campaign and alone gives every value to the last bit."""
    lqi = str(ROOT / "controllers" / "lqi.py")
    a = rcam_bench.evaluate(lqi, monte_carlo=5, scenarios=["monte-carlo"])
    c = rcam_bench.evaluate(lqi, monte_carlo=5, monte_carlo_aircraft=4)
    assert a.monte_carlo["aircraft"][4]["values"] == c.monte_carlo["aircraft"][0]["values"]
    ra, rc = a.flights[0].record, c.flights[0].record
    k = rc.end_index[0] + 1
    assert ra.end_index[4] + 1 == k
    np.testing.assert_array_equal(ra.states[:k, :, 4], rc.states[:k, :, 0])


_SAFETY = ('[[criterion]]\nid = "safety.phi"\ndescription = "d"\nmetric = "max_abs"\nsignal = "phi"\n'
           'scenarios = ["monte-carlo"]\nlimit = 35.0\nunit = "deg"\nprovenance = "p"\n')


def test_the_fewest_aircraft_a_population_limit_needs_is_the_exact_bound_s():
    """With no aircraft failing, the one-sided Clopper-Pearson bound is (1 - confidence)^(1/N): 0.99 at 90 %
    needs N = 230 (0.1^(1/230) = 0.990039, 0.1^(1/229) = 0.989995)."""
    from rcam_bench.evaluation.evaluate import aircraft_needed, clopper_pearson_lower

    assert aircraft_needed(0.99, 0.90, 6) == 230 and aircraft_needed(0.99, 0.90, 229) == 230
    assert aircraft_needed(0.99, 0.90, 230) is None and aircraft_needed(0.99, 0.90, 300) is None
    assert clopper_pearson_lower(230, 230, 0.90) == pytest.approx(0.1 ** (1 / 230), rel=1e-12)
    assert clopper_pearson_lower(229, 229, 0.90) == pytest.approx(0.1 ** (1 / 229), rel=1e-12)
    assert 0.1 ** (1 / 230) >= 0.99 > 0.1 ** (1 / 229)
    n95 = aircraft_needed(0.95, 0.90, 10)
    assert 0.1 ** (1 / n95) >= 0.95 > 0.1 ** (1 / (n95 - 1)) and n95 == 45


def test_population_records_and_percentiles():
    res = rcam_bench.evaluate(TEMPLATE, monte_carlo=6, scenarios=["monte-carlo"])
    recs = {r["criterion"]: r for r in res.records}
    # Six aircraft cannot pass 0.99 at 90 % whatever they fly: the note says how many could.
    assert recs["mc.safety"]["note"].endswith("; 6 aircraft cannot pass: with none failing the bound is 0.68129, "
                                              "and 0.99 needs 230 aircraft or more (--monte-carlo)")
    assert set(recs) == {"mc.safety", "mc.tracking"}  # the members give no records of their own
    mc = res.monte_carlo
    assert mc["N"] == 6 and mc["populations"]["mc.safety"]["failures"] == 6
    assert recs["mc.safety"]["value"] == 0.0 and not recs["mc.safety"]["passed"]
    phi = mc["criteria"]["safety.phi"]
    values = np.array([x["values"]["safety.phi"] for x in mc["aircraft"]])
    assert phi["worst"] == values.max() and phi["p50"] == pytest.approx(np.median(values))
    assert phi["worst_aircraft"]["index"] == int(np.argmax(values))
    stall = mc["criteria"]["safety.airspeed"]  # a lower bound: its worst side is the low one
    low = np.array([x["values"]["safety.airspeed"] for x in mc["aircraft"]])
    assert stall["worst"] == low.min() and stall["p95"] == pytest.approx(np.percentile(low, 5))


@pytest.fixture(scope="module")
def template_run():
    return rcam_bench.evaluate(TEMPLATE, scenarios=["nominal", "margins"])


def test_template_fails_every_margin_criterion_with_the_regulation_note(template_run):
    margins = [r for r in template_run.records if r["scenario"] == "margins"]
    assert len(margins) == 9
    for r in margins:
        assert r["passed"] is False and r["margin"] is None
        assert "does not regulate the 5 m start offsets" in r["note"]


def test_a_run_diverging_in_T1_is_scored_on_what_it_flew(template_run):
    """The template flies L1 cleanly and diverges in the turn."""
    rec = {r["criterion"]: r for r in template_run.records if r["scenario"] == "nominal"}
    straight = rec["track.e_lat.straight"]
    assert straight["value"] is not None and straight["value"] < 0.1  # L1's e_lat
    assert "not reached: L2, D1, G1" in straight["note"] and not straight["passed"]
    assert rec["track.e_lat.turn"]["value"] == pytest.approx(500.0, abs=1.0)
    for gate in ("gate.e_lat", "gate.e_vert", "gate.dVA"):
        assert rec[gate]["value"] is None and "not reached" in rec[gate]["note"]
    assert rec["safety.completes"]["value"] == 0.0 and not rec["safety.completes"]["passed"]


def test_smallest_margin_skips_pass_fail_only_criteria():
    res = rcam_bench.evaluate(str(ROOT / "controllers" / "cascade.py"), scenarios=["nominal"])
    sm = res.summary()["smallest_margin"]
    assert sm["criterion"] != "safety.completes"
    graded = [r["margin"] for r in res.records if r["graded"] and r["margin"] is not None]
    assert sm["margin"] == min(graded)


def test_flight_plan_is_the_path_and_survives_json():
    path = ApproachPath()
    plan = path.plan
    assert plan.ids == ("L1", "T1", "L2", "D1", "G1")
    np.testing.assert_allclose([seg.s_start for seg in plan.segments] + [plan.length], path.starts, rtol=1e-12)
    # Independent geometry: the turn is a quarter circle around (R, l1); D1 a circle of radius 13 km.
    s = np.linspace(path.starts[1], path.starts[2], 7)
    at = plan.at(s)
    np.testing.assert_allclose(np.hypot(at["x"] - path.turn_radius, at["y"] - path.l1), path.turn_radius, rtol=1e-12)
    np.testing.assert_allclose(at["curvature_h"][:-1], -1 / path.turn_radius)  # the end point is L2's
    g1 = plan.at(path.starts[4] + 100.0)
    assert g1["gamma"] == pytest.approx(math.radians(-6)) and plan.at(path.gate)["h"] == pytest.approx(50.0)
    u = 1000.0
    d1 = plan.at(path.starts[3] + u)
    assert d1["h"] == pytest.approx(1000.0 - (13000.0 - math.sqrt(13000.0**2 - u**2)), abs=1e-9)
    batch = BatchPlan([plan, plan])
    again = BatchPlan.from_dict(json.loads(json.dumps(batch.to_dict())))
    assert again[0] == plan and isinstance(again[1], FlightPlan)


def test_curvature_alone_is_at_s_curvatures_on_every_segment_and_mixed_batches():
    path = ApproachPath()
    plan = path.plan
    line = chain([{"id": "L1", "kind": "straight", "length": 3000.0}], start=(0.0, 0.0, 300.0), course=1.0)
    rng = np.random.default_rng(3)
    s = np.concatenate((rng.uniform(-500.0, path.gate + 500.0, 400), path.starts, [np.nan]))
    h, v = plan.curvature(s)
    at = plan.at(s)
    np.testing.assert_array_equal(h, at["curvature_h"])
    np.testing.assert_array_equal(v, at["curvature_v"])
    # Independent geometry: -1/R inside the (left) turn T1, -1/13 km inside the pitch-over D1, 0 on the lines.
    inside_turn = (s > path.starts[1]) & (s < path.starts[2])
    inside_d1 = (s > path.starts[3]) & (s < path.starts[4])
    np.testing.assert_allclose(h[inside_turn], -1.0 / path.turn_radius, rtol=1e-12)
    np.testing.assert_allclose(v[inside_d1], -1.0 / 13000.0, rtol=1e-12)
    assert np.all(h[~inside_turn & np.isfinite(s) & ~np.isin(s, path.starts)] == 0.0)
    assert np.all(v[~inside_d1 & np.isfinite(s) & ~np.isin(s, path.starts)] == 0.0)
    # A batch of several plans: each aircraft's own plan, the same numbers as at().
    batch = BatchPlan([plan, line, plan, line] * 101 + [line, plan, line])
    bh, bv = batch.curvature(s)
    bat = batch.at(s)
    np.testing.assert_array_equal(bh, bat["curvature_h"])
    np.testing.assert_array_equal(bv, bat["curvature_v"])
    assert np.all(bh[1::2][:-1] == 0.0) and np.all(bv[1::2][:-1] == 0.0)


def test_the_compiled_curvature_is_at_s_bit_for_bit_and_a_flight_hands_it_to_a_controller_in_process():
    """A controller in process looks ahead on the flight's backend; an isolated one on numpy: the
    two must be the same numbers to the bit, or isolation would change a controller's commands."""
    pytest.importorskip("numba")
    from rcam_bench.evaluation.path import PathReferences
    from rcam_bench.evaluation.simulator import fly
    from rcam_bench.model.trim import trim

    path = ApproachPath()
    plan = path.plan
    line = chain([{"id": "L1", "kind": "straight", "length": 3000.0}], start=(0.0, 0.0, 300.0), course=1.0)
    rng = np.random.default_rng(4)
    starts = [seg.s_start for seg in plan.segments] + [seg.s_end for seg in plan.segments]
    s = np.concatenate((rng.uniform(-500.0, path.gate + 500.0, 300), starts, np.nextafter(starts, np.inf),
                        np.nextafter(starts, -np.inf), [np.nan, np.inf, -np.inf, 0.0, -0.0, 3000.0]))
    for plans in ([plan] * len(s), ([plan, line] * len(s))[:len(s)]):
        batch = BatchPlan(plans)
        with np.errstate(invalid="ignore"):  # at() of an infinite distance: the point's x and y are NaN
            at = batch.at(s)
        batch.use_backend("numba")
        for given in (s, list(s)):
            h, v = batch.curvature(given)
            assert h.tobytes() == at["curvature_h"].tobytes() and v.tobytes() == at["curvature_v"].tobytes()
    one = BatchPlan([plan] * 3)
    one.use_backend("numba")
    h, v = one.curvature(path.starts[1] + 10.0)  # a scalar: every aircraft at the same distance
    assert np.all(h == -1.0 / path.turn_radius) and np.all(v == 0.0)

    class Looks:
        sample_time = 0.02

        def reset(self, n, info):
            self.plan = info.flight_plan

        def step(self, t, m, r):
            return np.zeros((5, len(m["VA"])))

    for name in ("numpy", "numba"):
        looks = Looks()
        fly(trim(np.full(2, 80.0), 0.0), looks, 0.1, references=PathReferences(path), backend=name)
        assert looks.plan.backend == name and looks.plan.plans[0] == plan


def test_the_compiled_look_ahead_is_ready_before_the_controller_runs_or_stays_on_numpy(monkeypatch):
    """Compiled in a controller's first step, on an empty cache, it had counted against that step's 2 s."""
    pytest.importorskip("numba")
    from rcam_bench import flightplan
    from rcam_bench.errors import ParameterError

    calls = []
    real = flightplan.compiled
    monkeypatch.setattr(flightplan, "compiled", lambda name: calls.append(name) or real(name))
    plan = ApproachPath().plan
    batch = BatchPlan([plan, plan])
    batch.use_backend("numba")
    assert calls == ["batch_curvature"] and batch.backend == "numba"

    def broken(name):
        raise ParameterError("the numba backend is unavailable: (a test); use --backend numpy")

    monkeypatch.setattr(flightplan, "compiled", broken)
    other = BatchPlan([plan, plan])
    other.use_backend("numba")  # numba cannot compile it: the same numbers on numpy
    assert other.backend == "numpy"
    s = np.array([100.0, ApproachPath().starts[1] + 5.0])
    assert other.curvature(s)[0].tobytes() == plan.curvature(s)[0].tobytes()


@pytest.mark.slow
def test_contract_only_controller_anticipates_the_turn_with_the_flight_plan():
    """Written from docs/evaluation.md and the contract alone; within 20 m in
    T1 with the plan's look-ahead, far outside without it."""
    on = rcam_bench.evaluate(CONTRACT, scenarios=["nominal"])
    off = rcam_bench.evaluate(CONTRACT, scenarios=["nominal"], params={"anticipate": False})
    turn = {r["criterion"]: r for r in on.records}["track.e_lat.turn"]
    assert turn["value"] <= 20.0 and turn["passed"]
    assert {r["criterion"]: r for r in off.records}["track.e_lat.turn"]["value"] > 40.0


def test_references_carry_s_and_the_plan_reaches_the_controller_isolated():
    from rcam_bench.evaluation.references import StraightLine
    from rcam_bench.evaluation.simulator import fly
    from rcam_bench.model.trim import trim
    from rcam_bench.plugins.runner import make_runner

    point = trim(np.full(2, 80.0), 0.0)
    for isolate in (False, True):
        runner = make_runner(CONTRACT, isolate=isolate)
        try:
            rec = fly(point, runner, 3.0, references=StraightLine(step_time=10.0, dh=[30.0, 0.0]))
        finally:
            runner.close()
        s = rec.references[:, rcam_bench.controller.REFERENCES.index("s"), 0]
        assert s[-1] == pytest.approx(3.0 * 80.0, rel=0.01)
        assert rec.error is None


def test_criteria_file_for_another_version_is_refused():
    text = (ROOT / "criteria" / "default.toml").read_text().replace('evaluation = "rcam-bench-v2"',
                                                                    'evaluation = "rcam-bench-v1"')
    with pytest.raises(CriteriaError, match="written for evaluation 'rcam-bench-v1', but this is 'rcam-bench-v2'"):
        parse_criteria(text, "old.toml")


def test_population_criterion_needs_members_that_exist():
    base = 'schema = "rcam-bench-criteria/1"\nevaluation = "rcam-bench-v2"\n'
    crit = ('[[criterion]]\nid = "mc.x"\ndescription = "d"\nmetric = "population"\nsignal = "aircraft"\n'
            'members = ["nothing.*"]\nconfidence = 0.9\nscenarios = ["monte-carlo"]\nbound = "lower"\n'
            'limit = 0.99\nunit = "-"\nprovenance = "p"\n')
    with pytest.raises(CriteriaError, match=r"line 8 \(criterion 'mc.x'\): members \['nothing.\*'\] match no"):
        parse_criteria(base + crit, "c.toml")
    with pytest.raises(CriteriaError, match="confidence must be a number between 0 and 1"):
        parse_criteria(base + crit.replace("confidence = 0.9", "confidence = 90"), "c.toml")
    # Its bound is a fraction, scored against the limit as it is: 99 "%" would have been compared with 0.99.
    with pytest.raises(CriteriaError, match=r"unit '%' cannot measure metric 'population'; give '-'$"):
        parse_criteria(base + crit.replace('unit = "-"', 'unit = "%"').replace('"nothing.*"', '"safety.*"')
                       + _SAFETY, "c.toml")


def test_compare_refuses_mixed_versions(tmp_path):
    from typer.testing import CliRunner

    from rcam_bench.cli import app

    res = rcam_bench.evaluate(TEMPLATE, scenarios=["altitude-step"])
    from rcam_bench.evaluation.output import write_results

    a, b = tmp_path / "a", tmp_path / "b"
    write_results(res, a)
    write_results(res, b)
    data = json.loads((b / "results.json").read_text())
    data["evaluation_version"] = "rcam-bench-v1"
    (b / "results.json").write_text(json.dumps(data))
    out = CliRunner().invoke(app, ["compare", str(a), str(b), "--out", str(tmp_path / "cmp")])
    assert out.exit_code == 2
    assert "cannot rank runs of different evaluation versions" in out.output


class _NotFiniteFirst:
    """Ends every aircraft at its first sample: non-finite increments at t = 0."""

    def reset(self, n, info):
        self.n = n

    def step(self, t, m, r):
        return np.full((5, self.n), np.nan)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_an_aircraft_ended_at_its_first_sample_is_scored_on_its_trim_in_its_wind(backend):
    """Its one record is the trimmed state in the crosswind it was trimmed for, as the controller measured it.
    It had been recorded in calm air: the crosswind aircraft scored dVA -11.3 m/s and a sideslip of 7.6 deg
    at t = 0."""
    res = rcam_bench.evaluate(_NotFiniteFirst(), scenarios=["crosswind"], backend=backend)
    rec = {r["criterion"]: r for r in res.records}
    assert all(not r["passed"] for r in res.records if r["criterion"] == "safety.completes")
    assert rec["track.dVA"]["value"] == pytest.approx(0.0, abs=1e-9)
    assert rec["comfort.beta"]["value"] == pytest.approx(0.0, abs=1e-9)
    assert rec["track.e_lat.straight"]["value"] == pytest.approx(0.0, abs=1e-9)
    assert rec["track.dVA"]["where"]["t"] == 0.0
