"""End to end: rcam-bench evaluate on real plugins, results.json and junit.xml."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from importlib import resources
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from typer.testing import CliRunner

import rcam_bench
from rcam_bench.cli import app

REPO = Path(__file__).resolve().parents[2]
"""The repository: tests name its files from here, whatever the working folder."""

runner = CliRunner()
HOSTILE = Path(__file__).parents[1] / "plugins" / "hostile"


def schema():
    return json.loads(resources.files("rcam_bench.evaluation").joinpath("results.schema.json").read_text())


@pytest.fixture(scope="module")
def template_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("template")
    res = runner.invoke(app, ["evaluate", str(REPO / "controllers/template.py"), "--out", str(out), "--quiet", "--no-report",
                              "--no-rerun", "--monte-carlo", "8"])
    return res, out, json.loads((out / "results.json").read_text())


def test_template_runs_the_whole_evaluation_and_fails(template_run):
    res, out, data = template_run
    assert res.exit_code == 1, res.output
    jsonschema.validate(data, schema())
    assert data["summary"]["complete"] and not data["summary"]["passed"]
    assert set(data["scenarios"]) == {"nominal", "crosswind", "turbulence", "engine-failure", "windshear",
                                      "windshear-severe", "corners", "altitude-step", "airspeed-step",
                                      "lateral-step", "margins", "monte-carlo"}
    worst = data["summary"]["worst_by_criterion"]
    # It holds the wings level: it cannot turn, nor follow a step.
    assert not worst["track.e_lat.turn"]["passed"]
    for cid in ("step.altitude.rise", "step.airspeed.rise", "step.lateral.settling"):
        assert not worst[cid]["passed"], cid
    assert not worst["safety.completes"]["passed"]
    path = next(f for f in data["flights"] if f["name"] == "path")
    assert len(path["aircraft"]) == 6 + 16  # the campaign's aircraft are in monte_carlo
    mc = data["monte_carlo"]["aircraft"]
    assert [a["index"] for a in mc] == list(range(8))
    assert all(a["end_reason"].startswith("diverged: |e_lat| > 500 m") for a in path["aircraft"] + mc)
    assert data["controller"]["name"] == "template-wings-level" and len(data["controller"]["sha256"]) == 64
    assert data["criteria"]["count"] == 63 and len(data["criteria"]["sha256"]) == 64
    assert data["evaluation_version"] == "rcam-bench-v2" and data["monte_carlo"]["N"] == 8
    assert data["seeds"]["turbulence"] == 1
    assert data["command_line"].startswith(f"rcam-bench evaluate {REPO / 'controllers/template.py'}")
    # A record without a value says why, even where the flight was flown to its end (a step the
    # template never follows: its note had ended in "altitude-step at t = 10 s: " and nothing).
    for r in data["records"]:
        if r["value"] is None:
            assert r["note"] and not r["note"].rstrip().endswith(":"), r
    rise = next(r for r in data["records"] if r["criterion"] == "step.altitude.rise")
    assert rise["note"] == "altitude-step at t = 10 s: the response never went from 10 % to 90 % of the step"


def test_a_value_is_shown_to_four_digits_and_rounding_noise_as_zero():
    from rcam_bench.evaluation.output import value_text

    assert value_text(0.14571, 0.15) == "0.1457" and value_text(11.2749, 20.0) == "11.27"
    assert value_text(1e-30, 30.0) == "0" and value_text(-3e-12, 0.05) == "0"  # a wings-level bank, a zero nz
    assert value_text(499.5946, 1e308) == "499.6"  # had been shown as 0 against a huge limit
    assert value_text(None, 1.0) == "-"


def test_the_quiet_lines_give_each_failure_its_value_limit_and_unit(template_run):
    """What --quiet prints of a failing record: value and limit in its unit; a ratio with no unit (its
    '-' read as a minus sign); a record with no value says so."""
    from rcam_bench.evaluation.output import value_text, verdict_lines

    _, _, data = template_run
    lines = verdict_lines(data)
    failing = [r for r in data["records"] if not r["passed"]]
    assert len(lines) == len(failing) + 2 and lines[-1].startswith("FAILED: ")
    for r, line in zip(failing, lines[1:-1]):
        op = "<=" if r["bound"] == "upper" else ">="
        unit = "" if r["unit"] == "-" else f" {r['unit']}"
        value = "no value" if r["value"] is None else value_text(r["value"], r["limit"]) + unit
        assert line.startswith(f"FAIL {r['criterion']} [{r['scenario']}]: {value}, limit {op} {r['limit']:g}{unit}")
    units = {r["unit"] for r in failing}
    assert {"m", "-"} <= units and any(r["value"] is None for r in failing)  # each kind met
    assert not any(" -," in ln or ln.endswith(" -") for ln in lines)


def test_records_one_per_criterion_and_scenario(template_run):
    _, out, data = template_run
    keys = {(r["criterion"], r["scenario"]) for r in data["records"]}
    assert len(keys) == len(data["records"])
    for r in data["records"]:
        assert set(r) >= {"criterion", "scenario", "value", "limit", "margin", "passed"}
        if r["value"] is not None and r["margin"] is not None:
            sign = 1 if r["bound"] == "upper" else -1
            assert r["margin"] == pytest.approx(sign * (r["limit"] - r["value"]) / abs(r["limit"]))
            if r["margin"] < 0:
                assert not r["passed"]
            elif not r["passed"]:  # within its limit but scored on a window it did not finish
                assert "not reached" in r["note"] or "not flown to its end" in r["note"], r
        else:
            assert not r["passed"] and r["note"]
    corners = next(r for r in data["records"] if r["criterion"] == "track.e_lat.turn" and r["scenario"] == "corners")
    assert corners["aircraft"] == 16 and corners["value"] == pytest.approx(max(corners["per_aircraft"]))


def test_junit_has_one_case_per_record(template_run):
    _, out, data = template_run
    root = ET.parse(out / "junit.xml").getroot()
    cases = root.findall(".//testcase")
    assert len(cases) == len(data["records"])
    failed = [c for c in cases if c.find("failure") is not None]
    assert len(failed) == sum(1 for r in data["records"] if not r["passed"])
    assert int(root.get("failures")) == len(failed)


def test_controller_that_raises_exits_2_with_partial_results(tmp_path):
    out = tmp_path / "raises"
    res = runner.invoke(app, ["evaluate", str(HOSTILE / "raises.py"), "--param", "at=5.0", "--out", str(out),
                              "--scenario", "nominal", "--scenario", "altitude-step", "--quiet", "--no-report", "--no-rerun"])
    assert res.exit_code == 2, res.output
    data = json.loads((out / "results.json").read_text())
    jsonschema.validate(data, schema())
    assert not data["summary"]["complete"]
    # one error: it stopped the one batch both flights fly in, and each flight records it
    assert [e["flight"] for e in data["errors"]] == ["path, manoeuvres"]
    assert [f["error"]["phase"] for f in data["flights"]] == ["step", "step"]
    assert "controller step raised ZeroDivisionError: boom in step at 5.0 at t = 5.00 s" in data["errors"][0]["message"]
    assert data["records"], "the records computed so far are kept"
    assert data["flights"][0]["aircraft"][0]["end_time"] == pytest.approx(4.98, abs=0.03)
    root = ET.parse(out / "junit.xml").getroot()
    assert int(root.get("errors")) == 1


def test_bad_plugin_and_bad_criteria_exit_2_and_still_write_results(tmp_path):
    out = tmp_path / "bad"
    res = runner.invoke(app, ["evaluate", str(HOSTILE / "two_classes.py"), "--out", str(out)])
    assert res.exit_code == 2 and "defines 2 controller classes" in res.output
    data = json.loads((out / "results.json").read_text())
    jsonschema.validate(data, schema())
    assert "defines 2 controller classes" in data["errors"][0]["message"]
    crit = tmp_path / "c.toml"
    crit.write_text('schema = "rcam-bench-criteria/1"\n[[criterion]]\nid = "x"\nmetric = "nope"\n')
    res = runner.invoke(app, ["evaluate", str(REPO / "controllers/template.py"), "--criteria", str(crit), "--out", str(out)])
    assert res.exit_code == 2 and "missing key(s)" in res.output
    res = runner.invoke(app, ["evaluate", str(REPO / "controllers/template.py"), "--scenario", "nominall", "--out", str(out)])
    assert res.exit_code == 2 and "unknown scenario 'nominall'; did you mean 'nominal'?" in res.output
    res = runner.invoke(app, ["evaluate", str(REPO / "controllers/template.py"), "--monte-carlo", "-3", "--out", str(out)])
    assert res.exit_code == 2 and "--monte-carlo -3: N must be 0" in res.output
    res = runner.invoke(app, ["evaluate", str(REPO / "controllers/template.py"), "--monte-carlo", "8", "--scenario", "nominal",
                              "--out", str(out)])
    assert res.exit_code == 2 and "--monte-carlo 8 has no effect" in res.output
    res = runner.invoke(app, ["evaluate", str(REPO / "controllers/template.py"), "--monte-carlo", "8",
                              "--monte-carlo-aircraft", "8", "--out", str(out)])
    assert res.exit_code == 2 and "the campaign's aircraft are 0 to 7" in res.output


def test_library_api_with_a_user_criteria_file(tmp_path):
    crit = tmp_path / "mine.toml"
    crit.write_text('''schema = "rcam-bench-criteria/1"
[[criterion]]
id = "alpha"
description = "max alpha"
metric = "max"
signal = "alpha"
scenarios = ["altitude-step"]
limit = 12.0
unit = "deg"
provenance = "test"
''')
    from rcam_bench.plugins.loader import load_controller

    controller, _ = load_controller(str(REPO / "controllers/template.py"))
    results = rcam_bench.evaluate(controller, criteria=crit)
    assert results.scenarios == ["altitude-step"]
    assert len(results.records) == 1 and results.records[0]["passed"]
    assert results.exit_code == 0
    assert results.records[0]["value"] == pytest.approx(np.degrees(rcam_bench.trim(80.0, 0.0).output("alpha")[0]),
                                                        abs=0.01)


def test_monte_carlo_is_seeded(tmp_path):
    from rcam_bench.evaluation.scenarios import monte_carlo_batch

    a, b = monte_carlo_batch(5, seed=3), monte_carlo_batch(5, seed=3)
    assert [s.to_dict() for s in a] == [s.to_dict() for s in b]
    for s in monte_carlo_batch(200, seed=1):
        speed = np.hypot(s.wind[0], s.wind[1])
        assert 10.0 <= speed <= 20.0 and s.wind[0] <= 5.0 + 1e-9  # at most 5 m/s tailwind on G1
        assert 100000.0 <= s.mass <= 150000.0 and 0.0 <= s.delay <= 0.1


@pytest.mark.slow
def test_isolated_tampering_plugin_cannot_change_the_score(tmp_path):
    """tamper.py patches the model, the integrator and the scorer when it is
    imported; under --isolate its scores equal those of its honest twin."""
    args = ["--scenario", "nominal", "--scenario", "altitude-step", "--quiet", "--no-report", "--no-rerun"]
    honest = runner.invoke(app, ["evaluate", str(HOSTILE / "benign.py"), "--out", str(tmp_path / "b"), *args])
    isolated = runner.invoke(app, ["evaluate", str(HOSTILE / "tamper.py"), "--isolate",
                                   "--out", str(tmp_path / "t"), *args])
    b = json.loads((tmp_path / "b" / "results.json").read_text())
    t = json.loads((tmp_path / "t" / "results.json").read_text())
    strip = [(r["criterion"], r["scenario"], r["value"], r["passed"]) for r in b["records"]]
    assert [(r["criterion"], r["scenario"], r["value"], r["passed"]) for r in t["records"]] == strip
    assert isolated.exit_code == honest.exit_code == 1
    assert t["controller"]["name"] == "tamper"


_LATE_IMPORTS = """
import atexit, sys
import rcam_bench.report as report
preload, after = report.preload, []
def recorded(**kw):
    preload(**kw)
    after.append(set(sys.modules))
report.preload = recorded
WATCHED = ("rcam_bench", "jinja2", "matplotlib", "PIL", "rerun")
atexit.register(lambda: print("LATE", sorted(m for m in set(sys.modules) - after[0] if m.split(".")[0] in WATCHED)))
from rcam_bench.cli import app
sys.argv = ["rcam-bench"] + sys.argv[1:]
app()
"""


@pytest.mark.slow
@pytest.mark.parametrize("outputs", [["--no-report", "--no-rerun"], ["--no-analysis"]], ids=["verdict", "report"])
def test_the_isolated_scorer_imports_nothing_of_its_own_after_the_controller_starts(tmp_path, outputs):
    """What the scorer imports after an untrusted controller has run could
    have been rewritten by it where the sandbox cannot stop writes:
    ``preload`` imports it all first. Imports after it are only numba's and
    the standard library's (nothing the scorer's verdict or report runs)."""
    import subprocess
    import sys

    script = tmp_path / "late.py"
    script.write_text(_LATE_IMPORTS)
    done = subprocess.run([sys.executable, str(script), "evaluate", str(REPO / "controllers" / "template.py"),
                           "--scenario", "nominal", "--isolate", "--quiet", "--out", str(tmp_path / "run"), *outputs],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    late = [line for line in done.stdout.splitlines() if line.startswith("LATE ")]
    assert done.returncode == 1 and late, done.stdout[-2000:] + done.stderr[-2000:]
    assert late == ["LATE []"]


@pytest.mark.parametrize("margin", [0.00238, -0.0041, 0.0, 0.5, -12.25, 1234.5, 3e-7])
def test_a_printed_margin_reads_back_as_the_margin_with_its_sign(template_run, margin):
    """The verdict line, the summary table and the report print a margin so that it reads back within 5 %
    and with its sign: a pass by 0.24 % (mc.safety's, once) printed +0.00, which reads as at the limit."""
    import copy

    from rcam_bench.evaluation.output import summary_lines, verdict_lines
    from rcam_bench.report.html import _env

    _, _, data = template_run
    data = copy.deepcopy(data)
    data["summary"]["smallest_margin"]["margin"] = margin
    cid = next(iter(data["summary"]["worst_by_criterion"]))
    data["summary"]["worst_by_criterion"][cid]["margin"] = margin
    shown = [re.search(r"smallest margin (\S+)", verdict_lines(data)[-1]).group(1),
             summary_lines(data)[2].split()[-2], _env().filters["margin"](margin)]
    for text in shown:
        assert text[0] in "+-" and (text[0] == "-") == (margin < 0), text
        assert float(text) == pytest.approx(margin, rel=0.05, abs=1e-12), text
