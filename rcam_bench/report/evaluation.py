"""The evaluation report (report.html): the verdict and what failed, where
and why first, then the criteria, then each scenario's figures; the
open-loop analysis is its own page (analysis.html) beside it.

Every number in the tables is read from results.json's data; figures are
drawn from the scorer's own signals (:mod:`rcam_bench.report.figures`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rcam_bench import __version__
from rcam_bench.analysis import plots as analysis_plots
from rcam_bench.analysis.cache import cached
from rcam_bench.evaluation.evaluate import MC_FILE, margins
from rcam_bench.evaluation.kinds import FlightKind, Scenario
from rcam_bench.evaluation.output import limit_text, monte_carlo_columns, read_monte_carlo, refly_command, unit_suffix
from rcam_bench.evaluation.path import SEGMENTS
from rcam_bench.evaluation.signals import SIGNALS
from rcam_bench.report import figures as F
from rcam_bench.report import render
from rcam_bench.report.html import _env

ANALYSIS_CONDITIONS = ((80.0, 120000.0), (70.0, 120000.0))
"""(VA [m/s], mass [kg]) of the report's open-loop analysis sections."""
ANALYSIS_PAGE = "analysis.html"
TIGHTEST = 6
"""Passing records listed as the closest to failing."""


def report_analyses(progress=None) -> list[dict]:
    """The analysis sections (data and figures), from the user cache when it holds them."""
    def compute():
        from rcam_bench.analysis import analyze

        if progress:
            progress("computing the open-loop analysis (once per version; cached for later reports) ...")
        out, drawn = [], {}
        for va, mass in ANALYSIS_CONDITIONS:
            a = json.loads(json.dumps(analyze(va, mass).to_dict(), default=_plain))
            images = analysis_plots.images(a, drawn)  # a figure both airspeeds share is drawn once
            out.append({"d": a, "images": images, "prefix": f"a{int(va)}-", "title": f"{va:g} m/s"})
        return out

    payload, _ = cached([list(c) for c in ANALYSIS_CONDITIONS], compute)
    return payload


def _plain(value):
    """JSON for numpy values in the analysis."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")


# --- what failed, where and why ------------------------------------------------------

def figure_of(record: dict, criterion) -> str:
    """The anchor of the figure that shows a record's signal (the figure its
    :mod:`~rcam_bench.evaluation.signals` declaration names)."""
    scen = record["scenario"]
    signal = SIGNALS.get("" if criterion is None else criterion.signal)
    figure = "track" if signal is None else signal.figure
    if scen in tuple(Scenario) and Scenario(scen).flight is FlightKind.MANOEUVRES and figure != "response":
        figure = "histories"  # a manoeuvre has its response and its signals
    return f"fig-{scen}-{figure}"


def where_text(record: dict, signal=None) -> str:
    """When and where the record's worst aircraft reached its value, in words."""
    w = record.get("where")
    if not w:
        return ""
    parts = []
    if w.get("criterion"):
        parts.append(f"{w['criterion']}:")
    parts.append(f"t = {w['t']:.1f} s")
    if w.get("segment"):
        parts.append(f"in {w['segment']}")
    if w.get("s") is not None:
        parts.append(f"at s = {w['s']:.0f} m")
    text = " ".join(parts)
    sv = w.get("signal_value")
    if sv is not None and record.get("value") is not None and abs(sv - record["value"]) > 1e-9 * max(1.0, abs(sv)):
        name, unit = (signal.signal, signal.unit) if signal is not None else ("the signal", record["unit"])
        text += f" ({name} = {sv:.3g}{unit_suffix(unit)})"
    return text


def failures(data: dict, criteria) -> list[dict]:
    """One line per failing criterion and scenario, the worst margin first
    (records with no value, a window not reached, after those with one)."""
    by_id = {c.id: c for c in criteria}
    bad = [r for r in data["records"] if not r["passed"]]
    bad.sort(key=lambda r: (r["margin"] is None, r["margin"] if r["margin"] is not None else 0.0))
    return [dict(r, description=by_id[r["criterion"]].description if r["criterion"] in by_id else "",
                 where_text=where_text(r, _signal(by_id, r)), limit_text=limit_text(r), why=why_text(r),
                 over=r["margin"] is not None and r["margin"] < 0,
                 anchor=figure_of(r, by_id.get(r["criterion"]))) for r in bad]


def _signal(by_id: dict, record: dict):
    """The criterion whose signal the record's place names: the record's own, or for a population
    record the member criterion its first failing aircraft failed (its signal and unit)."""
    return by_id.get((record.get("where") or {}).get("criterion") or record["criterion"])


def why_text(record: dict) -> str:
    """The record's note without the worst aircraft's name in front (the line names it already)."""
    note = record.get("note") or ""
    prefix = f"{record.get('worst_aircraft')}: "
    return note[len(prefix):] if note.startswith(prefix) else note


def ended_early(results) -> list[dict]:
    """Aircraft whose flight ended before its gate or time limit: when, where and why."""
    out = []
    for f in results.flights:
        rec = f.record
        if rec is None:
            continue
        for i, spec in enumerate(f.specs):
            reason = rec.end_reason[i]
            if reason in ("finished", "time limit"):
                continue
            k = int(rec.end_index[i])
            seg = int(round(rec["segment"][k, i])) if f.name == FlightKind.PATH else -1
            out.append({"scenario": spec.scenario, "aircraft": spec.label, "reason": reason, "t": float(rec.t[k]),
                        "segment": SEGMENTS[seg] if 0 <= seg < len(SEGMENTS) else None,
                        "s": float(rec["s"][k, i]) if f.name == FlightKind.PATH else None})
    return out


# --- the scenarios ---------------------------------------------------------------

def _distributions(data, columns, criteria) -> dict:
    return {"id": f"fig-{Scenario.MONTE_CARLO}-distributions", "caption": "Each member criterion over the "
            "population (empirical distribution, from monte_carlo.npz), its limit and the fraction that passed.",
            "draw": lambda: analysis_plots.png_base64(F.monte_carlo_distributions(data["monte_carlo"], columns,
                                                                                   criteria))}


MC_ROWS = 1000
"""Most Monte-Carlo aircraft the report lists (the failing ones first); monte_carlo.npz has them all."""


def _mc_aircraft_rows(mc: dict) -> list[dict]:
    aircraft = mc["aircraft"]
    if len(aircraft) > MC_ROWS:  # the failing first (a stable sort keeps the index order within each)
        aircraft = sorted(aircraft, key=lambda a: all(a["verdict"].values()))[:MC_ROWS]
    return [{"label": a["label"], "end_reason": a["end_reason"] or "not flown"} for a in aircraft]


def refly_rows(data: dict) -> list[dict]:
    """Each member criterion's worst Monte-Carlo aircraft and the command that re-flies it alone (with its
    time histories, its values those it has in the campaign)."""
    mc = data["monte_carlo"]
    rows = []
    for cid, e in mc["criteria"].items():
        w = e.get("worst_aircraft")
        if w:
            rows.append({"criterion": cid, "value": e.get("worst"), "limit": e["limit"], "unit": e["unit"],
                         "label": w["label"],
                         "command": refly_command(data, w["index"])})
    return rows


def _scenario_figures(results, data, flight, scen, idx, records, columns=None) -> list[dict]:
    """The scenario's figures, each with ``draw``: a job that returns its PNG (see :mod:`.render`)."""

    def png(draw, *args):
        return lambda: analysis_plots.png_base64(draw(*args))

    crit = results.criteria.criteria
    if flight.name == FlightKind.MARGINS:
        m = margins({i: flight.view(i) for i in range(len(flight.specs))}, flight.specs)
        return [{"id": f"fig-{scen}-margins", "caption": "Stability over the extra delay and each loop group's gain "
                 "factor: the measured stable range shaded, the required margin dashed.",
                 "draw": png(F.margins_chart, m["stable"], records)}]
    g = F.Group(flight, idx, scen, crit, records, results.path)
    out = []
    if flight.name == FlightKind.PATH:
        out.append({"id": f"fig-{scen}-errors", "caption": "Tracking errors against progress along the path, with "
                    "their limits over the segments they cover; crosses mark each failing criterion's worst sample.",
                    "draw": png(F.errors_along_path, g)})
        if scen == Scenario.MONTE_CARLO and data.get("monte_carlo"):
            out.append(_distributions(data, columns, crit))
        ends = (" Each aircraft's history ends where it reached the gate or ended: the band runs on as long as the "
                "slowest aircraft (against a headwind) flies, the bold one stops at its own end.") if len(idx) > 1 else ""
        out.append({"id": f"fig-{scen}-histories", "caption": "The scored signals against time, with their limits "
                    "(over their windows), the segments, the engine failure and the windshear zone." + ends,
                    "draw": png(F.histories, g, F.PATH_SERIES)})
        out.append({"id": f"fig-{scen}-controls", "caption": "Surface positions, and their rates between records as "
                    "the rate criteria score them, against their limits.",
                    "draw": png(F.controls, g)})
        out.append({"id": f"fig-{scen}-track", "caption": "Ground track and altitude profile.",
                    "draw": png(F.ground_track, g)})
    elif flight.name == FlightKind.MANOEUVRES:
        out.append({"id": f"fig-{scen}-response", "caption": "The step response and the marks its criteria read.",
                    "draw": png(F.step_response, g)})
        out.append({"id": f"fig-{scen}-histories", "caption": "The scored signals against time, with their limits.",
                    "draw": png(F.histories, g)})
    return out


def build_report(results, data: dict, with_analysis: bool = True, progress=None, columns: dict | None = None,
                 meanwhile=None) -> str:
    """The report as one HTML string (``data`` is results.json's content,
    ``columns`` monte_carlo.npz's); ``progress`` is called with a line of
    text before slow steps; ``meanwhile`` is called once while the figures
    are drawn (:func:`rcam_bench.report.render.render`)."""
    if columns is None and results.monte_carlo is not None:
        columns = monte_carlo_columns(results.monte_carlo)
    records_by_scen: dict[str, list] = {}
    for r in data["records"]:
        records_by_scen.setdefault(r["scenario"], []).append(r)
    by_id = {c.id: c for c in results.criteria.criteria}
    sections = []
    for flight in results.flights:
        groups: dict[str, list] = {}
        for i, s in enumerate(flight.specs):
            groups.setdefault(s.scenario, []).append(i)
        for scen, idx in groups.items():
            records = records_by_scen.get(scen, [])
            rec = flight.record
            sections.append({
                "name": scen, "records": [dict(r, where_text=where_text(r, _signal(by_id, r)), why=why_text(r))
                                          for r in records], "failing": sum(not r["passed"] for r in records),
                "aircraft": [dict(flight.specs[i].to_dict(), end_reason=rec.end_reason[i] if rec else "not flown")
                             for i in idx],
                "figures": [] if rec is None else _scenario_figures(results, data, flight, scen, idx, records,
                                                                      columns),
            })
    mc = data.get("monte_carlo")
    if mc:
        sec = next((sec for sec in sections if sec["name"] == Scenario.MONTE_CARLO), None)
        if sec is None:  # flown in chunks apart (on a cluster): values only, no time histories here
            records = records_by_scen.get(Scenario.MONTE_CARLO, [])
            sec = {"name": Scenario.MONTE_CARLO, "failing": sum(not r["passed"] for r in records),
                   "records": [dict(r, where_text=where_text(r, _signal(by_id, r)), why=why_text(r))
                               for r in records],
                   "figures": [_distributions(data, columns, results.criteria.criteria)],
                   "note": "The campaign flew in chunks apart from the other scenarios: its aircraft's values are "
                           "here and in monte_carlo.npz; re-fly an aircraft alone (below) for its time histories."}
            sections.append(sec)
        sec["aircraft"] = _mc_aircraft_rows(results.monte_carlo)
        sec["N"] = mc["N"]
        sec["refly"] = refly_rows(data)
    figures = [fig for sec in sections for fig in sec["figures"]]
    if progress:
        progress(f"drawing {len(figures)} figures ({render.workers()} processes) ...")
    with analysis_plots.reusing():  # each process recycles its figures by layout: the same bytes, faster
        pngs = render.render((fig.pop("draw") for fig in figures), meanwhile=meanwhile)
    for fig, png in zip(figures, pngs):
        fig["png"] = png
    fails = failures(data, results.criteria.criteria)
    graded = sorted((r for r in data["records"] if r["passed"] and r["margin"] is not None and r.get("graded", True)),
                    key=lambda r: r["margin"])
    tightest = [dict(r, where_text=where_text(r, _signal(by_id, r)), limit_text=limit_text(r),
                     anchor=figure_of(r, by_id.get(r["criterion"]))) for r in graded[:TIGHTEST]]
    return _env().get_template("evaluation.html.j2").render(
        d=data, scenarios=sections, failures=fails, ended=ended_early(results), version=__version__,
        analysis_page=ANALYSIS_PAGE if with_analysis else None, worst=fails[0] if fails else None,
        tightest=tightest)


def write_analysis_page(out_dir: Path, progress=None) -> Path:
    """analysis.html: the open-loop analysis at the report's conditions (from the cache)."""
    path = out_dir / ANALYSIS_PAGE
    html = _env().get_template("analysis.html.j2").render(analyses=report_analyses(progress), version=__version__)
    path.write_text(html, encoding="utf-8")
    return path


def write_report(results, data: dict, out_dir: Path, with_analysis: bool = True, progress=None,
                 meanwhile=None) -> Path:
    """report.html, and analysis.html beside it unless ``with_analysis`` is False; ``meanwhile`` is
    called once while the figures are drawn."""
    path = out_dir / "report.html"
    columns = read_monte_carlo(out_dir / MC_FILE) if (out_dir / MC_FILE).is_file() else None
    path.write_text(build_report(results, data, with_analysis, progress, columns, meanwhile), encoding="utf-8")
    if with_analysis:
        write_analysis_page(out_dir, progress)
    return path
