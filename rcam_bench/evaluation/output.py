"""Writing an evaluation's results: results.json, junit.xml and the summary table.

results.json (schema "rcam-bench-results/2", for evaluation rcam-bench-v2):

- ``schema``, ``evaluation_version``, ``package_version``, ``created_utc``,
  ``command_line``;
- ``controller``: spec, name, version, source, sha256, qualname, params,
  sample_time, doc, and ``claimed``: the fields the plugin stated about
  itself (under --isolate the source and sha256 are the scorer's own);
- ``criteria``: source, path (the file as given; null for the default set), sha256, count and the
  definitions as loaded;
- ``scenarios``: the scenarios flown; ``seeds``: turbulence and Monte-Carlo
  seeds;
- ``flights``: per flight (path, manoeuvres, margins; flown together in
  one batch, so each gives the batch's wall time) its error (or null) and
  per aircraft its scenario, parameters, end reason and end time (the
  Monte-Carlo aircraft are in ``monte_carlo``, wherever they flew);
- ``records``: one per criterion and scenario: ``criterion``, ``scenario``,
  ``value`` and ``limit`` (in ``unit``), ``margin`` ((limit - value)/limit,
  or (value - limit)/limit for a ``bound`` of "lower"; negative fails),
  ``passed``, ``worst_aircraft``, ``aircraft`` (how many), ``note``,
  ``per_aircraft`` values when the scenario has several, ``graded``
  (false for pass/fail-only criteria) and ``where``: when and where the
  worst aircraft reached the value (``t``; on the path ``segment`` and
  progress ``s``; ``signal_value``, the signal there in the criterion's
  unit), null for metrics of a whole window; the population records
  (mc.safety, mc.tracking) add ``N``, ``failures`` and ``fraction``, and
  their ``where`` is the first failing aircraft's, with the member
  ``criterion`` it failed;
- ``monte_carlo`` (null without the scenario): per aircraft (up to 1000
  aircraft; every campaign's are in monte_carlo.npz, whose name, SHA-256
  and columns ``per_aircraft`` gives) its index, draws, end reason and
  time, values, per-criterion pass and verdicts; per population its N,
  failures, fraction and Clopper-Pearson lower bound; per member criterion
  the fraction passed and the 50th, 95th and 99th percentiles and the worst
  value on the criterion's worst side, with the worst aircraft and its draws;
- ``isolation``: in process, or the sandbox's protections (docs/ci-gating.md);
- ``execution``: where the campaign flew (engine, chunk size, chunks,
  workers, scheduler; docs/campaigns.md); no value depends on it;
- ``errors``: what stopped the batch, naming its flights (phase, time, message,
  traceback), and what the sandbox saw;
- ``summary``: ``passed`` (every record passed and the run completed),
  ``complete``, criteria and records passed out of total, the smallest
  margin among the graded records and where, and the worst scenario of
  every criterion.

histories.npz beside it holds key channels of every aircraft at 2 Hz
(keys "<scenario>/<index>/<channel>"), which ``rcam-bench compare`` overlays.

A run that cannot start (the plugin or the criteria file is unusable)
still writes results.json, with the error and no records.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import re
import shutil
import tempfile
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

from rcam_bench.controller import EVALUATION_VERSION
from rcam_bench.errors import RcamBenchError, shown_text
from rcam_bench.evaluation.evaluate import MC_FILE, RESULTS_SCHEMA, Results
from rcam_bench.plugins.landlock import load_libc


class OutputError(RcamBenchError):
    """The output folder cannot be used or written."""


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    try:
        fn = load_libc().renameat2
    except (OSError, AttributeError):
        return False
    return fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0


def _new_folder(parent: Path, prefix: str) -> Path:
    """A fresh folder with the usual permissions (mkdtemp's are 0700)."""
    path = Path(tempfile.mkdtemp(prefix=prefix, dir=parent))
    umask = os.umask(0)
    os.umask(umask)
    path.chmod(0o777 & ~umask)
    return path


RUN_FILES = frozenset({"results.json", "junit.xml", "histories.npz", MC_FILE, "report.html", "analysis.html",
                       "recording.rrd"})
"""The files ``rcam-bench evaluate`` (and :meth:`Results.write`) writes into its output folder."""

_FINDER = ".DS_Store"
"""macOS Finder's view settings, which it writes into a folder it shows: not the user's work."""


class OutputFolder:
    """The output folder of one run, replaced whole and atomically.

    Files are written into a staging folder beside ``path``
    (:attr:`staging`); :meth:`commit` swaps it into place, so that a reader
    sees the previous run or the new one, never a mixture, and no file of
    an earlier run survives next to new results. :meth:`begin` puts a
    placeholder results.json ("in progress", ``complete: false``) in place
    at the start, so a run that is killed leaves no older verdict behind.

    A folder that exists, is not empty and holds no ``marker`` (results.json,
    or sweep.json for a sweep's folder) is not an rcam-bench output folder:
    it is refused, never replaced. Nor is one that holds the marker beside
    anything but the files such a run writes (``names``): a user's notes
    put in an earlier run's folder had gone with it, unsaid.
    """

    def __init__(self, path: Path, marker: str = "results.json", names: frozenset = RUN_FILES):
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise OutputError(f"--out {str(self.path)!r} is a file, not a folder; give a folder path "
                              "(it is created if missing)")
        entries = [p.name for p in self.path.iterdir()] if self.path.is_dir() else []
        if entries and marker not in entries:
            raise OutputError(f"--out {str(self.path)!r} is a folder that holds other files and no {marker}; "
                              "rcam-bench replaces its output folder whole: give a new or empty folder")
        if entries:
            foreign = sorted(name for name in entries if name not in names and name != _FINDER)
            if foreign:
                shown = ", ".join(shown_text(name) for name in foreign[:3]) + (", ..." if len(foreign) > 3 else "")
                raise OutputError(f"--out {str(self.path)!r} holds an earlier run and {len(foreign)} other "
                                  f"file{'s' if len(foreign) > 1 else ''} ({shown}); rcam-bench replaces its output "
                                  "folder whole: move them out, or give a new or empty folder")
        # Resolved once, here: a controller in process that changes directory does not move the results.
        self._target = self.path.resolve()
        parent = self._target.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self.staging = _new_folder(parent, f".{self.path.name}.partial-")
        except OSError as exc:
            raise OutputError(f"cannot write the output folder {str(self.path)!r}: {exc.strerror or exc} "
                              f"({parent}); choose a writable --out") from None

    def _swap_in(self, folder: Path) -> None:
        target = self._target
        if target.exists():
            if not _exchange(folder, target):
                old = folder.with_name(folder.name + ".old")
                os.rename(target, old)
                os.rename(folder, target)
                folder = old
            shutil.rmtree(folder, ignore_errors=True)  # now the previous run
        else:
            os.rename(folder, target)

    def begin(self, placeholder: dict) -> None:
        """Replace any earlier run with a placeholder that says a run is in progress."""
        holder = _new_folder(self._target.parent, f".{self.path.name}.start-")
        try:
            (holder / "results.json").write_text(json.dumps(placeholder, indent=2))
            (holder / "junit.xml").write_text(junit_xml(placeholder))
            self._swap_in(holder)
        except OSError as exc:
            shutil.rmtree(holder, ignore_errors=True)
            raise OutputError(f"cannot write the output folder {str(self.path)!r}: {exc.strerror or exc}") from None

    def commit(self) -> None:
        """Put the staging folder in place of the output folder."""
        self._swap_in(self.staging)

    def discard(self) -> None:
        shutil.rmtree(self.staging, ignore_errors=True)


def sha256_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def out_folder(out: str | None, name: str) -> Path:
    """The folder ``--out`` names, or where it is not given the default folder named by ``name``
    (:func:`default_out_dir`). An empty ``--out`` (an unset shell variable, say) is refused: it had
    been taken as not given, and the files went to the default folder unsaid."""
    if out is None:
        return default_out_dir(name)
    if not out.strip():
        raise OutputError(f"--out {out!r} names no folder; give a folder path, or leave --out out for the "
                          "default folder under reports/")
    return Path(out)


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
    """results.json, junit.xml (carrying results.json's sha256) and histories.npz."""
    out_dir.mkdir(parents=True, exist_ok=True)
    data = _clean(results.to_dict())
    if results.monte_carlo is not None:
        digest, columns = write_monte_carlo(results.monte_carlo, out_dir / MC_FILE)
        data["monte_carlo"]["per_aircraft"].update(sha256=digest, columns=columns)
    _write_json_and_junit(data, out_dir)
    write_histories(results, out_dir)
    return data


def monte_carlo_columns(mc: dict) -> dict:
    """The campaign's aircraft as columns: ``index``, ``label``,
    ``end_reason``, ``end_time`` [s], ``draws/<name>`` (SI but the wind
    direction, in deg as drawn), ``value/<criterion>`` (in the criterion's
    unit; NaN: no value), ``passed/<criterion>`` and ``verdict/<population>``."""
    import numpy as np

    aircraft = mc["aircraft"]
    cols = {"index": np.array([a["index"] for a in aircraft], dtype=np.int64),
            "label": np.array([a["label"] for a in aircraft], dtype=str),
            "end_reason": np.array([a["end_reason"] or "not flown" for a in aircraft], dtype=str),
            "end_time": np.array([np.nan if a.get("end_time") is None else a["end_time"] for a in aircraft],
                                 dtype=float)}
    if aircraft:
        for name, v in aircraft[0]["draws"].items():
            cols[f"draws/{name}"] = np.array([a["draws"][name] for a in aircraft],
                                             dtype=np.int64 if isinstance(v, int) else float)
    for cid in mc["criteria"]:
        cols[f"value/{cid}"] = np.array([np.nan if a["values"][cid] is None else a["values"][cid]
                                         for a in aircraft], dtype=float)
        cols[f"passed/{cid}"] = np.array([a["passed"][cid] for a in aircraft], dtype=bool)
    for pid in mc["populations"]:
        cols[f"verdict/{pid}"] = np.array([a["verdict"][pid] for a in aircraft], dtype=bool)
    return cols


def write_monte_carlo(mc: dict, path: Path) -> tuple[str, list[str]]:
    """monte_carlo.npz: :func:`monte_carlo_columns`, one .npy each, in a zip
    whose bytes depend only on the values (fixed entry times), so that its
    SHA-256 in results.json is the same for the same campaign. Returns
    (sha256, column names)."""
    import zipfile

    import numpy as np

    cols = monte_carlo_columns(mc)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, arr in cols.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            with z.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.ascontiguousarray(arr), allow_pickle=False)
    return sha256_file(path), list(cols)


def refly_command(data: dict, index: int) -> str:
    """The command that re-flies Monte-Carlo aircraft ``index`` of this run's
    campaign alone, with its draws, so its time histories can be seen."""
    import shlex

    ctl = data["controller"]
    words = ["rcam-bench", "evaluate", ctl.get("spec") or "CONTROLLER",
             "--monte-carlo", str(data["seeds"]["monte_carlo_n"]), "--seed", str(data["seeds"]["monte_carlo"]),
             "--monte-carlo-aircraft", str(index)]
    for k, v in (ctl.get("params") or {}).items():
        words += ["--param", f"{k}={json.dumps(v) if not isinstance(v, str) else v}"]
    given = data["criteria"].get("path")
    if given is None:  # results.json of rcam-bench before the criteria's path was recorded: its source's words
        named = re.match(r"criteria file '(.*)'$", data["criteria"].get("source") or "")
        given = named.group(1) if named else None
    if given is not None:
        words += ["--criteria", given]
    if (data.get("isolation") or {}).get("mode", "in-process") != "in-process":
        words += ["--isolate"]
    return " ".join(shlex.quote(w) for w in words)


def read_monte_carlo(path: Path) -> dict:
    """The columns of a monte_carlo.npz (:func:`monte_carlo_columns`)."""
    import numpy as np

    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _write_json_and_junit(data: dict, out_dir: Path) -> str:
    text = json.dumps(data, indent=2)
    (out_dir / "results.json").write_text(text)
    digest = hashlib.sha256(text.encode()).hexdigest()
    (out_dir / "junit.xml").write_text(junit_xml(data, results_sha256=digest))
    return digest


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
    out_dir.mkdir(parents=True, exist_ok=True)
    data = failed_start_data(message, command_line, controller_spec)
    _write_json_and_junit(data, out_dir)
    return data


def failed_start_data(message: str, command_line: str, controller_spec: str, phase: str = "start") -> dict:
    """results.json of a run with no records: one that could not start, or one in progress."""
    from rcam_bench import __version__

    return {
        "schema": RESULTS_SCHEMA, "evaluation_version": EVALUATION_VERSION, "package_version": __version__,
        "created_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"), "command_line": command_line,
        "controller": {"spec": controller_spec}, "criteria": None, "scenarios": [], "seeds": {}, "flights": [],
        "records": [], "errors": [{"phase": phase, "message": message}],
        "summary": {"passed": False, "complete": False, "criteria_passed": 0, "criteria_total": 0,
                    "records_passed": 0, "records_total": 0, "smallest_margin": None, "worst_by_criterion": {}},
        "monte_carlo": None, "isolation": {"mode": "not started"},
    }


def junit_xml(data: dict, results_sha256: str | None = None) -> str:
    """One test case per criterion and scenario; run errors as error cases;
    the sha256 of results.json as a property of the suite."""
    records = data.get("records", [])
    errors = data.get("errors", [])
    failures = sum(1 for r in records if not r["passed"])
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<testsuites name="rcam-bench" tests="{len(records) + len(errors)}" failures="{failures}" '
             f'errors="{len(errors)}">',
             f'  <testsuite name={quoteattr("rcam-bench " + EVALUATION_VERSION)} tests="{len(records) + len(errors)}" '
             f'failures="{failures}" errors="{len(errors)}">']
    if results_sha256:
        lines += ["    <properties>", f'      <property name="results_sha256" value="{results_sha256}"/>',
                  "    </properties>"]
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


def controller_line(data: dict) -> str:
    """Who was evaluated; a name the plugin gave itself (under --isolate) is marked as claimed."""
    ctl = data.get("controller") or {}
    claimed = " (names itself)" if "name" in (ctl.get("claimed") or ()) else ""
    return (f"rcam-bench {data['evaluation_version']}: {ctl.get('name', ctl.get('spec', '?'))}{claimed} "
            f"(version {ctl.get('version')}, file {ctl.get('source')}, sha256 {str(ctl.get('sha256'))[:12]})")


def _verdict(data: dict) -> str:
    s = data["summary"]
    sm = s.get("smallest_margin")
    tail = f"smallest margin {margin_text(sm['margin'])} ({sm['criterion']}, {sm['scenario']})" if sm else "no margins"
    verdict = "PASSED" if s["passed"] else ("INCOMPLETE" if not s["complete"] else "FAILED")
    return (f"{verdict}: {s['criteria_passed']}/{s['criteria_total']} criteria passed, "
            f"{s['records_passed']}/{s['records_total']} criterion-scenario records; {tail}")


def unit_suffix(unit) -> str:
    """`` m``, `` deg``: a unit as it follows a number; nothing for a ratio's ``-`` (it read as a minus sign)."""
    return "" if unit in (None, "", "-") else f" {unit}"


def limit_text(record: dict) -> str:
    """A record's limit as people read it: ``<= 20 m``, ``>= 0.99``."""
    return f"{'>=' if record.get('bound') == 'lower' else '<='} {record['limit']:g}{unit_suffix(record.get('unit'))}"


def margin_text(margin) -> str:
    """A margin as every table and report prints it: signed, three decimals, and two significant digits
    below 0.01, so that a pass by 0.24 % reads +0.0024, not +0.00 (at the limit); ``-`` for none."""
    if margin is None:
        return "-"
    if abs(margin) >= 100:
        return f"{margin:+.4g}"
    if abs(margin) >= 0.01 or margin == 0:
        return f"{margin:+.3f}"
    return f"{margin:+.2g}"


def value_text(value, limit, digits: int = 4) -> str:
    """A criterion's value as people read it: ``digits`` significant digits,
    and 0 where it is rounding noise against its limit (under 1e-9 of it, and
    of 1: the 1e-30 deg of bank of an aircraft flown wings level; a limit of
    1e308 m had shown a 500 m error as 0)."""
    if value is None:
        return "-"
    if abs(value) < 1e-9 * (min(abs(limit), 1.0) if limit else 1.0):
        value = 0.0
    return f"{value:.{digits}g}"


def verdict_lines(data: dict) -> list[str]:
    """What --quiet still prints: the controller, why the run ended early,
    one line per failing record, and the verdict."""
    out = [controller_line(data)]
    for r in data.get("records", []):
        if not r["passed"]:
            value = "no value" if r["value"] is None else value_text(r["value"], r["limit"]) + unit_suffix(r["unit"])
            note = f" ({r['note']})" if r.get("note") else ""
            out.append(f"FAIL {r['criterion']} [{r['scenario']}]: {value}, limit {limit_text(r)}{note}")
    out.append(_verdict(data))
    return out


def summary_lines(data: dict, width: int = 100) -> list[str]:
    s = data["summary"]
    out = [controller_line(data)]
    worst = s.get("worst_by_criterion", {})
    if worst:
        out.append(f"{'criterion':<30} {'worst scenario':<18} {'value':>10} {'limit':>10} {'unit':<5} {'margin':>8}  ")
        for cid, w in worst.items():
            value = value_text(w["value"], w["limit"], 3)
            op = "<=" if next((r["bound"] for r in data["records"] if r["criterion"] == cid), "upper") == "upper" else ">="
            margin = margin_text(w["margin"])
            out.append(f"{cid:<30} {w['scenario']:<18} {value:>10} {op}{w['limit']:>8g} {w['unit']:<5} {margin:>8}  "
                       f"{'pass' if w['passed'] else 'FAIL'}")
    out.append(_verdict(data))
    return out


def error_lines(data: dict) -> list[str]:
    """Why the run ended early, one line per error (the CLI prints them on stderr)."""
    return [f"error ({e.get('flight', e.get('phase'))}): {e['message']}" for e in data.get("errors", [])]
