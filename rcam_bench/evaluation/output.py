"""Writing an evaluation's results: results.json, junit.xml and the summary table.

results.json (schema "rcam-bench-results/1"):

- ``schema``, ``evaluation_version``, ``package_version``, ``created_utc``,
  ``command_line``;
- ``controller``: spec, name, version, source, sha256, qualname, params,
  sample_time, doc;
- ``criteria``: source, sha256, count and the definitions as loaded;
- ``scenarios``: the scenarios flown; ``seeds``: turbulence and Monte-Carlo
  seeds;
- ``flights``: per batched flight its wall time, its error (or null) and
  per aircraft its scenario, parameters, end reason and end time;
- ``records``: one per criterion and scenario: ``criterion``, ``scenario``,
  ``value`` and ``limit`` (in ``unit``), ``margin`` ((limit - value)/limit,
  or (value - limit)/limit for a ``bound`` of "lower"; negative fails),
  ``passed``, ``worst_aircraft``, ``aircraft`` (how many), ``note`` and
  ``per_aircraft`` values when the scenario has several;
- ``errors``: what stopped a flight (phase, time, message, traceback);
- ``summary``: ``passed`` (every record passed and the run completed),
  ``complete``, criteria and records passed out of total, the smallest
  margin and where, and the worst scenario of every criterion.

histories.npz beside it holds key channels of every aircraft at 2 Hz
(keys "<scenario>/<index>/<channel>"), which ``rcam-bench compare`` overlays.

A run that cannot start (the plugin or the criteria file is unusable)
still writes results.json, with the error and no records.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import re
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

from rcam_bench.controller import EVALUATION_VERSION
from rcam_bench.evaluation.evaluate import RESULTS_SCHEMA, Results


def default_out_dir(name: str, root: str | Path = "reports") -> Path:
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    safe = re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-") or "controller"
    return Path(root) / f"{safe}-{stamp}"


def _clean(obj):
    """JSON-safe: NaN and inf become null, numpy scalars plain numbers."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, (str, bytes)):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_results(results: Results, out_dir: Path) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    data = _clean(results.to_dict())
    (out_dir / "results.json").write_text(json.dumps(data, indent=2))
    (out_dir / "junit.xml").write_text(junit_xml(data))
    write_histories(results, out_dir)
    return data


HISTORY_CHANNELS = ("e_lat", "e_vert", "VA", "VA_ref", "phi", "beta", "z")


def write_histories(results: Results, out_dir: Path, rate: float = 2.0) -> Path:
    """Key channels of every aircraft at ``rate`` Hz in histories.npz (for
    ``rcam-bench compare``): keys "<scenario>/<index>/<channel>" and ".../t"."""
    import numpy as np

    arrays = {}
    for flight in results.flights:
        rec = flight.record
        if rec is None:
            continue
        every = max(1, round(1.0 / (rate * rec.dt * rec.record_every)))
        counts: dict[str, int] = {}
        for i, spec in enumerate(flight.specs):
            j = counts[spec.scenario] = counts.get(spec.scenario, -1) + 1
            base = f"{spec.scenario}/{j}"
            arrays[f"{base}/t"] = rec.time(i)[::every]
            for ch in HISTORY_CHANNELS:
                arrays[f"{base}/{ch}"] = rec.channel(ch, i)[::every]
    path = out_dir / "histories.npz"
    np.savez_compressed(path, **arrays)
    return path


def write_failed_start(out_dir: Path, message: str, command_line: str, controller_spec: str) -> dict:
    """results.json and junit.xml for a run that could not start."""
    from rcam_bench import __version__

    out_dir.mkdir(parents=True, exist_ok=True)
    data = {
        "schema": RESULTS_SCHEMA, "evaluation_version": EVALUATION_VERSION, "package_version": __version__,
        "created_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"), "command_line": command_line,
        "controller": {"spec": controller_spec}, "criteria": None, "scenarios": [], "seeds": {}, "flights": [],
        "records": [], "errors": [{"phase": "start", "message": message}],
        "summary": {"passed": False, "complete": False, "criteria_passed": 0, "criteria_total": 0,
                    "records_passed": 0, "records_total": 0, "smallest_margin": None, "worst_by_criterion": {}},
    }
    (out_dir / "results.json").write_text(json.dumps(data, indent=2))
    (out_dir / "junit.xml").write_text(junit_xml(data))
    return data


def junit_xml(data: dict) -> str:
    """One test case per criterion and scenario; run errors as error cases."""
    records = data.get("records", [])
    errors = data.get("errors", [])
    failures = sum(1 for r in records if not r["passed"])
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<testsuites name="rcam-bench" tests="{len(records) + len(errors)}" failures="{failures}" '
             f'errors="{len(errors)}">',
             f'  <testsuite name={quoteattr("rcam-bench " + EVALUATION_VERSION)} tests="{len(records) + len(errors)}" '
             f'failures="{failures}" errors="{len(errors)}">']
    for r in records:
        name = quoteattr(f"{r['criterion']} [{r['scenario']}]")
        lines.append(f'    <testcase classname={quoteattr(r["criterion"])} name={name}>')
        if not r["passed"]:
            value = "none" if r["value"] is None else f"{r['value']:.6g}"
            op = "<=" if r["bound"] == "upper" else ">="
            msg = f"value {value} {r['unit']}, limit {op} {r['limit']:g} {r['unit']}"
            if r.get("note"):
                msg += f" ({r['note']})"
            lines.append(f"      <failure message={quoteattr(msg)}>{escape(msg)}</failure>")
        lines.append("    </testcase>")
    for e in errors:
        where = e.get("flight", e.get("phase", "run"))
        lines.append(f'    <testcase classname="run" name={quoteattr("run " + str(where))}>')
        lines.append(f"      <error message={quoteattr(e['message'])}>{escape(e.get('detail') or e['message'])}</error>")
        lines.append("    </testcase>")
    lines += ["  </testsuite>", "</testsuites>", ""]
    return "\n".join(lines)


def summary_lines(data: dict, width: int = 100) -> list[str]:
    s = data["summary"]
    ctl = data.get("controller") or {}
    out = [f"rcam-bench {data['evaluation_version']}: {ctl.get('name', ctl.get('spec', '?'))} "
           f"(version {ctl.get('version')}, sha256 {str(ctl.get('sha256'))[:12]})"]
    worst = s.get("worst_by_criterion", {})
    if worst:
        out.append(f"{'criterion':<30} {'worst scenario':<18} {'value':>10} {'limit':>10} {'unit':<5} {'margin':>8}  ")
        for cid, w in worst.items():
            value = "-" if w["value"] is None else f"{w['value']:.3g}"
            op = "<=" if next((r["bound"] for r in data["records"] if r["criterion"] == cid), "upper") == "upper" else ">="
            margin = "-" if w["margin"] is None else f"{w['margin']:+.2f}"
            out.append(f"{cid:<30} {w['scenario']:<18} {value:>10} {op}{w['limit']:>8g} {w['unit']:<5} {margin:>8}  "
                       f"{'pass' if w['passed'] else 'FAIL'}")
    for e in data.get("errors", []):
        out.append(f"error ({e.get('flight', e.get('phase'))}): {e['message']}")
    sm = s.get("smallest_margin")
    tail = f"smallest margin {sm['margin']:+.2f} ({sm['criterion']}, {sm['scenario']})" if sm else "no margins"
    verdict = "PASSED" if s["passed"] else ("INCOMPLETE" if not s["complete"] else "FAILED")
    out.append(f"{verdict}: {s['criteria_passed']}/{s['criteria_total']} criteria passed, "
               f"{s['records_passed']}/{s['records_total']} criterion-scenario records; {tail}")
    return out
