"""``rcam-bench compare`` on the runs a user really has: incomplete ones, runs
of other evaluations or criteria files, several runs of one controller."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

import rcam_bench
from rcam_bench.cli import app
from rcam_bench.evaluation.output import write_results

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two controllers on the altitude step; the template once more under relaxed criteria; one run that
    did not start."""
    base = tmp_path_factory.mktemp("compare")
    crit = base / "relaxed.toml"
    text = (ROOT / "criteria" / "default.toml").read_text()
    assert 'limit = 0.5\nunit = "m/s"' in text
    crit.write_text(text.replace('limit = 0.5\nunit = "m/s"', 'limit = 5.0\nunit = "m/s"'))
    out = {}
    for name, spec, criteria in (("template", str(ROOT / "controllers/template.py"), None),
                                 ("classical", str(ROOT / "controllers/classical.py"), None),
                                 ("relaxed", str(ROOT / "controllers/template.py"), crit)):
        res = rcam_bench.evaluate(spec, scenarios=["altitude-step"], criteria=criteria)
        write_results(res, base / name / "run")
        out[name] = base / name / "run"
    bad = base / "bad" / "run"
    res = runner.invoke(app, ["evaluate", str(ROOT / "tests/plugins/hostile/two_classes.py"), "--out", str(bad), "--quiet"])
    assert res.exit_code == 2, res.output
    out["bad"] = bad
    return out


def _rows(html, table):
    body = re.search(rf'<table id="{table}">(.*?)</table>', html, re.S).group(1)
    return re.findall(r"<tr>(.*?)</tr>", body, re.S)


def test_an_incomplete_run_is_listed_last_with_its_reason_and_not_ranked(runs, tmp_path):
    res = runner.invoke(app, ["compare", str(runs["bad"]), str(runs["template"]), str(runs["classical"]),
                              "--out", str(tmp_path / "cmp")])
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.output.splitlines() if ln[:1] in "123-"]
    assert lines[0].startswith("1") and "classical" in lines[0]
    assert lines[1].startswith("2") and "template" in lines[1]
    assert lines[2].startswith("-") and "did not complete" in lines[2] and "defines 2 controller classes" in lines[2]
    html = (tmp_path / "cmp" / "compare.html").read_text()
    rows = _rows(html, "leaderboard")
    assert "did not complete" in rows[-1] and "<td>-</td>" in rows[-1]
    # The incomplete run's column says "not run", in grey, never a red failure.
    assert 'class="none">not run</td>' in html


def test_runs_of_different_criteria_files_are_refused_unless_forced(runs, tmp_path):
    res = runner.invoke(app, ["compare", str(runs["template"]), str(runs["relaxed"]), "--out", str(tmp_path / "a")])
    assert res.exit_code == 2
    assert "cannot rank runs of different criteria files" in res.output and "relaxed.toml" in res.output
    assert "--force" in res.output and not (tmp_path / "a" / "compare.html").exists()
    res = runner.invoke(app, ["compare", str(runs["template"]), str(runs["relaxed"]), "--force", "--out",
                              str(tmp_path / "b")])
    assert res.exit_code == 0, res.output
    html = (tmp_path / "b" / "compare.html").read_text()
    assert 'id="not-comparable"' in html and "different criteria files" in html


def test_runs_of_different_scenarios_are_refused(runs, tmp_path):
    other = tmp_path / "other"
    shutil.copytree(runs["classical"], other)
    data = json.loads((other / "results.json").read_text())
    data["scenarios"] = ["altitude-step", "nominal"]
    (other / "results.json").write_text(json.dumps(data))
    res = runner.invoke(app, ["compare", str(runs["template"]), str(other), "--out", str(tmp_path / "c")])
    assert res.exit_code == 2 and "different scenario sets" in res.output


def test_three_runs_of_one_controller_have_their_own_names_colours_and_limits(runs, tmp_path):
    copies = []
    for k in range(3):
        dst = tmp_path / f"copy{k}" / "run"
        shutil.copytree(runs["template"], dst)
        copies.append(dst)
    res = runner.invoke(app, ["compare", *map(str, copies), "--out", str(tmp_path / "cmp")])
    assert res.exit_code == 0, res.output
    html = (tmp_path / "cmp" / "compare.html").read_text()
    header = _rows(html, "criteria")[0] if _rows(html, "criteria") else \
        re.search(r'<table id="criteria"><tr>(.*?)</tr>', html, re.S).group(1)
    heads = re.findall(r"</span>([^<]+)</th>", header)
    assert len(heads) == 3 and len(set(heads)) == 3, heads
    colours = re.findall(r'class="swatch" style="background: (#[0-9a-f]{6})"></span>([^<]+)</th>', html)
    assert len({c for c, _ in colours}) == 3
    # A limit column with its sense: the overshoot limit of the altitude step is an upper bound of 5 %.
    row = re.search(r"<td class=\"l\">step.altitude.overshoot</td><td[^>]*>([^<]+)</td>", html).group(1)
    assert row.strip() == "<= 5 %".replace("<", "&lt;")
    # Identical runs tie: they share rank 1 (the order of the command line decides nothing).
    ranks = [ln.split()[0] for ln in res.output.splitlines() if ln[:1].isdigit()]
    assert ranks == ["1", "1", "1"]


def test_ties_skip_pass_fail_only_criteria(runs):
    """The smallest margin a run is ranked by comes from a graded criterion, never from safety.completes
    (whose margin is 0 whenever it passes)."""
    from rcam_bench.report.compare import load_results, rank

    loaded = load_results([runs["template"], runs["classical"]])
    for r in rank(loaded):
        sm = r["summary"]["smallest_margin"]
        graded = {x["criterion"]: x["graded"] for x in r["records"]}
        assert sm is None or graded[sm["criterion"]]


def test_a_run_in_progress_is_listed_and_a_damaged_results_file_refused_in_one_line(runs, tmp_path):
    from rcam_bench.evaluation.output import failed_start_data

    held = tmp_path / "held"
    held.mkdir()
    (held / "results.json").write_text(json.dumps(failed_start_data("run in progress", "x", "c.py",
                                                                    phase="in progress")))
    res = runner.invoke(app, ["compare", str(held), str(runs["template"]), "--out", str(tmp_path / "c")])
    assert res.exit_code == 0, res.output
    assert "did not complete: run in progress" in res.output
    good = json.loads((runs["template"] / "results.json").read_text())
    for name, change, where in (
            ("types", {"summary": "x", "controller": 3, "records": 5}, "at summary"),
            ("record", {"records": [{"bogus": 1}]}, "at records/0: 'criterion' is a required property"),
            ("worst", {"summary": dict(good["summary"], worst_by_criterion={"x": {"value": "a lot"}})},
             "at summary/worst_by_criterion/x")):
        damaged = tmp_path / f"{name}.json"
        damaged.write_text(json.dumps(dict(good, **change)))
        res = runner.invoke(app, ["compare", str(damaged), str(runs["template"]), "--out", str(tmp_path / name)])
        assert res.exit_code == 2, res.output
        assert "does not match the results schema" in res.output and where in res.output, res.output
        assert "Traceback" not in res.output and len(res.output.strip().splitlines()) == 1


def test_an_out_that_cannot_be_a_folder_is_one_line(runs, tmp_path):
    """A file where the folder goes, a folder that cannot be made, an empty name: one line each, exit 2
    (the first two had been tracebacks, the third had written to reports/ unsaid)."""
    (tmp_path / "afile").write_text("not a folder")
    for out, says in ((tmp_path / "afile", "cannot be written as a folder: File exists"),
                      (tmp_path / "afile" / "sub", "cannot be written as a folder: Not a directory"),
                      ("", "--out '' names no folder")):
        res = runner.invoke(app, ["compare", str(runs["template"]), str(runs["classical"]), "--out", str(out)])
        assert res.exit_code == 2 and (res.exception is None or isinstance(res.exception, SystemExit)), res.output
        assert says in res.output and "Traceback" not in res.output, res.output
    assert (tmp_path / "afile").read_text() == "not a folder"


def test_one_run_given_twice_is_refused_and_runs_that_tie_share_their_rank(runs, tmp_path):
    """The same folder given twice (as dir and dir/) had been ranked against itself, #1 and #2; two runs with
    the same counts and margins got ranks 1 and 2 by the order of the command line."""
    res = runner.invoke(app, ["compare", str(runs["template"]), str(runs["template"]) + "/", "--out",
                              str(tmp_path / "a")])
    assert res.exit_code == 2 and "are the same run" in res.output and "give each run once" in res.output
    twin = tmp_path / "twin"
    shutil.copytree(runs["template"], twin)
    res = runner.invoke(app, ["compare", str(runs["template"]), str(runs["classical"]), str(twin), "--out",
                              str(tmp_path / "b")])
    assert res.exit_code == 0, res.output
    ranks = [ln.split()[:3] for ln in res.output.splitlines() if ln[:1] in "123"]
    assert ranks == [["1", "run", "(classical)"], ["2", "run", "(template-wings-level)"],
                     ["2", "twin", "(template-wings-level)"]], res.output
    html = (tmp_path / "b" / "compare.html").read_text()
    assert [re.match(r"<td>(\d)</td>", row).group(1) for row in _rows(html, "leaderboard")[1:]] == ["1", "2", "2"]
