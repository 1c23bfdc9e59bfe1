"""The evaluation report, the rerun recording and the leaderboard, from real runs."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import markupsafe
import pytest
from typer.testing import CliRunner

from rcam_bench.cli import app
from rcam_bench.evaluation.output import margin_text, value_text

REPO = Path(__file__).resolve().parents[2]
"""The repository: tests name its files from here, whatever the working folder."""

runner = CliRunner()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    res = runner.invoke(app, ["evaluate", str(REPO / "controllers/template.py"), "--scenario", "nominal", "--scenario",
                              "engine-failure", "--scenario", "corners", "--scenario", "altitude-step", "--out", str(out),
                              "--quiet"])
    assert res.exit_code == 1, res.output
    return out, json.loads((out / "results.json").read_text()), (out / "report.html").read_text()


def test_report_structure_and_numbers(run):
    out, data, html = run
    assert 'id="summary"' in html and 'id="criteria"' in html
    for scen in data["scenarios"]:
        assert f'id="scenario-{scen}"' in html
    for cid in data["summary"]["worst_by_criterion"]:
        assert f'data-criterion="{cid}"' in html
    s = data["summary"]
    assert f'<span id="criteria-passed">{s["criteria_passed"]}</span>' in html
    assert f'<span id="criteria-total">{s["criteria_total"]}</span>' in html
    assert f'<span id="smallest-margin">{margin_text(s["smallest_margin"]["margin"])}</span>' in html
    # The criteria named once ("criteria criteria file ..." had been the header's words).
    assert f'Evaluation rcam-bench-v2, {markupsafe.escape(data["criteria"]["source"])}, rcam-bench' in html
    for cid, w in s["worst_by_criterion"].items():
        if w["value"] is not None:
            row = re.search(rf'data-criterion="{re.escape(cid)}">(.*?)</tr>', html, re.S).group(1)
            assert value_text(w["value"], w["limit"]) in row, cid
    # Figures embedded (4 per path scenario, 2 per manoeuvre), nothing fetched; the open-loop analysis at 80
    # and 70 m/s is its own page beside the report, linked, not inlined.
    assert html.count("data:image/png;base64,") == 3 * 4 + 2
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", html)
    assert 'id="a80-speeds"' not in html and 'href="analysis.html"' in html
    page = (out / "analysis.html").read_text()
    assert 'id="a80-speeds"' in page and 'id="a70-speeds"' in page
    assert page.count("data:image/png;base64,") == 2 * 7
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", page)


def _metric(data, cid):
    return next(c["metric"] for c in data["criteria"]["definitions"] if c["id"] == cid)


def test_every_failure_is_listed_with_its_worst_aircraft_and_when(run):
    """The failures list holds each failing record once, with its value, limit and sense, worst aircraft and
    time, and links to a figure that is in the report; the worst margin comes first."""
    import html as H

    _, data, html = run
    bad = [r for r in data["records"] if not r["passed"]]
    assert bad, "the template must fail something for this test to mean anything"
    rows = dict(re.findall(r'<tr data-failure="([^"]+)">(.*?)</tr>', html, re.S))
    assert set(rows) == {H.escape(f"{r['criterion']}|{r['scenario']}") for r in bad}
    figures = set(re.findall(r'<figure id="([^"]+)"', html))
    for r in bad:
        row = rows[H.escape(f"{r['criterion']}|{r['scenario']}")]
        assert H.escape(r["worst_aircraft"]) in row, r["criterion"]
        assert ("no value" if r["value"] is None else value_text(r["value"], r["limit"])) in row
        assert f"{'&gt;=' if r['bound'] == 'lower' else '&lt;='} {r['limit']:g}" in row
        if r.get("where"):
            assert f"t = {r['where']['t']:.1f} s" in row
        anchor = re.search(r'<a href="#([^"]+)"', row).group(1)
        assert anchor in figures, (r["criterion"], anchor)
    over = [r for r in bad if r["margin"] is not None and r["margin"] < 0]
    order = re.findall(r'<tr data-failure="([^"]+)">', html)[: len(over)]
    assert order[0] == H.escape(f"{min(over, key=lambda r: r['margin'])['criterion']}|"
                                f"{min(over, key=lambda r: r['margin'])['scenario']}")
    assert 'id="worst-failure"' in html


def test_where_is_the_sample_that_makes_the_value(run):
    """A max |x| record's place is the sample whose |signal| is the value; a gate record's is the gate,
    at the end of the worst aircraft's flight; every time lies inside that flight."""
    _, data, _ = run
    ends = {}
    for f in data["flights"]:
        for a in f["aircraft"]:
            ends[(a["scenario"], a["label"])] = a
    checked = 0
    for r in data["records"]:
        w = r.get("where")
        if not w or r["value"] is None:
            continue
        metric = _metric(data, r["criterion"])
        if metric == "max_abs":
            assert abs(w["signal_value"]) == pytest.approx(r["value"], rel=1e-9), r["criterion"]
            checked += 1
        elif metric in ("max", "min", "gate_abs"):
            assert (abs(w["signal_value"]) if metric == "gate_abs" else w["signal_value"]) == \
                pytest.approx(r["value"], rel=1e-9), r["criterion"]
            checked += 1
        flown = ends.get((r["scenario"], r["worst_aircraft"]))
        if flown is not None and flown.get("end_time") is not None:
            assert 0.0 <= w["t"] <= flown["end_time"] + 1e-9, r["criterion"]
    assert checked > 10


def test_recording_holds_every_scenario_and_aircraft(run):
    from rerun.chunk import RrdReader

    out, data, _ = run
    schema = str(RrdReader(str(out / "recording.rrd")).store().schema())
    for f in data["flights"]:
        counts = {}
        for a in f["aircraft"]:
            j = counts[a["scenario"]] = counts.get(a["scenario"], -1) + 1
            for part in ("path", "aircraft", "series/e_lat", "series/VA"):
                assert f"/{a['scenario']}/{j}/{part}" in schema, (a["scenario"], j, part)
    assert "/corners/15/path" in schema
    assert "/criteria" in schema and "/reference" in schema
    assert "/engine-failure/0/events" in schema  # its end (it never reaches the failure) is logged


def test_plugin_text_is_escaped(tmp_path):
    plugin = tmp_path / "xss.py"
    plugin.write_text('"""<img src=x onerror=alert(2)> a controller."""\nimport numpy as np\n'
                      "class X:\n    name = '<script>alert(1)</script>'\n    version = '<b>1</b>'\n"
                      "    def reset(self, n, info): self.n = n\n"
                      "    def step(self, t, m, r): return np.zeros((5, self.n))\n")
    out = tmp_path / "out"
    res = runner.invoke(app, ["evaluate", str(plugin), "--scenario", "altitude-step", "--out", str(out), "--quiet",
                              "--no-rerun"])
    assert res.exit_code == 1, res.output
    html = (out / "report.html").read_text()
    assert "<script>alert(1)</script>" not in html and "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert "<img src=x" not in html and "<b>1</b>" not in html


def test_compare_ranks_and_lists_every_criterion(run, tmp_path):
    out, data, _ = run
    other = tmp_path / "other"
    other.mkdir()
    better = json.loads(json.dumps(data))
    better["controller"]["name"] = "better"
    better["summary"]["criteria_passed"] += 1
    (other / "results.json").write_text(json.dumps(better))
    res = runner.invoke(app, ["compare", str(out), str(other), "--out", str(tmp_path / "cmp")])
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.output.splitlines() if ln[:1].isdigit()]
    assert "better" in lines[0] and "template-wings-level" in lines[1]
    html = (tmp_path / "cmp" / "compare.html").read_text()
    for cid in data["summary"]["worst_by_criterion"]:
        assert cid in html
    assert 'alt="nominal overlaid"' in html and 'alt="altitude-step overlaid"' in html
    assert (out / "histories.npz").is_file()
    res = runner.invoke(app, ["compare", str(tmp_path / "nothing")])
    assert res.exit_code == 2 and "no results.json" in res.output


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


ARTIFACTS = Path(os.environ.get("RCAM_BENCH_TEST_ARTIFACTS", Path(__file__).resolve().parents[1] / "artifacts"))
"""Where the browser test leaves its screenshots for a person to look at (CI keeps the folder)."""


def _screenshot(page: Path, shot: Path, profile: Path, size=(1280, 1000)):
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0", f"--window-size={size[0]},{size[1]}",
           f"--screenshot={shot}", page.as_uri()]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert shot.is_file() and shot.stat().st_size > 10000, proc.stderr[-2000:]
    console = [ln for ln in proc.stderr.splitlines() if "CONSOLE" in ln and ("Error" in ln or "error" in ln)]
    assert not console, console


@pytest.mark.skipif(CHROMIUM is None and not os.environ.get("CI"), reason="needs Debian's chromium (.ci/run installs it)")
def test_report_analysis_and_leaderboard_load_in_headless_chromium(run, tmp_path):
    """Screenshots of the report's first screen and whole page, the analysis page and a leaderboard, without
    console errors, kept in tests/artifacts/. The first screen must hold the verdict and the worst failure:
    nothing but the summary comes before them."""
    out, data, html = run
    assert CHROMIUM, "CI must have chromium: .ci/run installs it"
    assert html.index('id="verdict"') < html.index('id="worst-failure"') < html.index('id="failures"') \
        < html.index('id="criteria-table"') < html.index("<figure")
    res = runner.invoke(app, ["compare", str(out), str(out), "--out", str(tmp_path / "cmp")])
    assert res.exit_code == 0, res.output
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    for page, name, size in ((out / "report.html", "report-first-screen.png", (1280, 1000)),
                             (out / "report.html", "report-page.png", (1280, 9000)),
                             (out / "analysis.html", "analysis-page.png", (1280, 6000)),
                             (tmp_path / "cmp" / "compare.html", "compare-page.png", (1280, 4000))):
        shot = tmp_path / name
        _screenshot(page, shot, tmp_path / "profile", size)
        shutil.copyfile(shot, ARTIFACTS / name)


def test_a_second_report_reads_the_analysis_from_the_cache_and_no_analysis_leaves_it_out(run, tmp_path, monkeypatch):
    import rcam_bench.analysis as analysis

    out, data, html = run

    def no_recomputing(*args, **kwargs):
        raise AssertionError("the analysis was recomputed although the cache holds it")

    monkeypatch.setattr(analysis, "analyze", no_recomputing)  # what the report's cache miss calls
    again = runner.invoke(app, ["evaluate", str(REPO / "controllers/template.py"), "--scenario", "nominal", "--out",
                                str(tmp_path / "again"), "--quiet", "--no-rerun"])
    assert again.exit_code == 1, again.output
    page = (out / "analysis.html").read_text()
    cached_page = (tmp_path / "again" / "analysis.html").read_text()
    for va in (80, 70):
        section = re.search(rf'id="a{va}-speeds".*?</table>', page, re.S).group(0)
        assert section in cached_page
    bare = runner.invoke(app, ["evaluate", str(REPO / "controllers/template.py"), "--scenario", "nominal", "--out",
                               str(tmp_path / "bare"), "--quiet", "--no-rerun", "--no-analysis"])
    assert bare.exit_code == 1, bare.output
    bare_html = (tmp_path / "bare" / "report.html").read_text()
    assert 'href="analysis.html"' not in bare_html and 'id="summary"' in bare_html
    assert not (tmp_path / "bare" / "analysis.html").exists()


def _rerun_processes(path):
    out = subprocess.run(["ps", "-eo", "pid,stat,args"], capture_output=True, text=True, check=True).stdout
    return [ln for ln in out.splitlines() if str(path) in ln and "rerun" in ln]


def test_rerun_spawn_without_a_display_says_so_in_one_line_and_leaves_no_process(tmp_path, monkeypatch):
    """No display: one line from the CLI. A display without a server: the viewer starts, fails at once, is
    reaped, and the same one line says why."""
    import sys

    from rcam_bench.report.recording import open_viewer

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "rcam_bench.cli", "evaluate", str(REPO / "controllers/classical.py"),
                           "--scenario", "altitude-step", "--no-report", "--quiet", "--rerun-spawn", "--out", str(out)],
                          capture_output=True, text=True, env=env, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    notes = [ln for ln in proc.stderr.splitlines() if "rerun viewer" in ln]
    assert len(notes) == 1 and str(out / "recording.rrd") in notes[0] and "no display" in notes[0], proc.stderr
    assert "grpc" not in proc.stderr.lower() and "Traceback" not in proc.stderr
    assert len(proc.stderr.splitlines()) <= 4, proc.stderr  # the verdict lines and the note, nothing else
    monkeypatch.setenv("DISPLAY", ":99")  # no X server there
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    note = open_viewer(out / "recording.rrd")
    assert note is not None and "no rerun viewer could start" in note and str(out / "recording.rrd") in note
    assert "\n" not in note and not _rerun_processes(out / "recording.rrd")


def test_figures_drawn_in_parallel_or_on_recycled_figures_are_the_bytes_of_new_figures(monkeypatch):
    """The report's figures are drawn by a pool of forked processes, each
    recycling its figures by layout: the same PNGs, in the same order, as
    one process draws on a new figure each; and if the pool breaks (a child
    killed), they are drawn in process."""
    import contextlib

    import rcam_bench
    from rcam_bench.analysis import plots
    from rcam_bench.report import render
    from rcam_bench.report.evaluation import build_report

    # Two path scenarios (one in a crosswind) and two manoeuvres: every recycled layout is drawn twice,
    # the second time on the figure the first left.
    res = rcam_bench.evaluate(str(REPO / "controllers/template.py"),
                              scenarios=["nominal", "crosswind", "altitude-step", "lateral-step", "margins"])
    data = json.loads(json.dumps(res.to_dict()))
    monkeypatch.setattr(render, "workers", lambda: 1)
    with monkeypatch.context() as m:
        m.setattr(plots, "reusing", contextlib.nullcontext)
        new = build_report(res, data, with_analysis=False)
    emptied = []
    empty = plots._empty
    monkeypatch.setattr(plots, "_empty", lambda fig: (emptied.append(fig), empty(fig)))
    serial = build_report(res, data, with_analysis=False)
    assert len(emptied) == 4 + 2, "the second path scenario's four figures and the second manoeuvre's two"
    monkeypatch.setattr(render, "workers", lambda: 2)
    pooled = build_report(res, data, with_analysis=False)
    assert new.count("data:image/png;base64,") == 2 * 4 + 2 * 2 + 1
    assert serial == new
    assert pooled == new
    pids = render.render([os.getpid] * 4, processes=2)
    assert os.getpid() not in pids, "drawn by the pool's processes"
    parent = os.getpid()

    def dies_in_a_child():
        if os.getpid() != parent:
            os.kill(os.getpid(), 9)
        return "drawn in process"

    assert render.render([dies_in_a_child, os.getpid], processes=2) == ["drawn in process", parent]


def test_values_read_as_numbers_and_rounding_noise_as_zero():
    """Four significant digits; what is under 1e-9 of the limit (the 1e-13 m of cross track, the 1e-30 deg
    of bank of a template flown wings level) is 0, not an exponent that reads like a result."""
    assert value_text(1.999e-13, 10.0) == "0" and value_text(-2.891e-30, 30.0) == "0"
    assert value_text(11.2749, 20.0) == "11.27" and value_text(0.14571, 0.15) == "0.1457"
    assert value_text(3e-9, 1.0) == "3e-09"  # small against its limit, but not noise
    assert value_text(1e-12, 0.0) == "0" and value_text(None, 5.0) == "-"
    assert value_text(0.992352, 0.99, 3) == "0.992"
