"""Criteria as data: loading and checking a criteria file (TOML).

A file holds a header and one ``[[criterion]]`` table per criterion::

    schema = "rcam-bench-criteria/1"
    evaluation = "rcam-bench-v1"

    [[criterion]]
    id = "track.e_lat.straight"
    description = "max |e_lat| on the straight segments"
    metric = "max_abs"          # see rcam_bench.evaluation.metrics.METRICS
    signal = "e_lat"            # see rcam_bench.evaluation.signals
    scenarios = ["deterministic"]   # scenario names or groups (SCENARIO_GROUPS)
    segments = ["L1", "L2", "D1", "G1"]   # optional, default all
    window = "before-failure"   # optional: all | before-failure | after-failure
    bound = "upper"             # upper (value <= limit) or lower (value >= limit)
    limit = 10.0
    unit = "m"                  # m, m/s, deg, g, s, %, -
    provenance = "evaluation.md section 5 (rcam-bench's own number)"

A population criterion scores the Monte-Carlo aircraft as a population
(docs/evaluation.md, "Monte Carlo")::

    [[criterion]]
    id = "mc.safety"
    metric = "population"       # the one-sided Clopper-Pearson lower bound
    signal = "aircraft"
    members = ["safety.*"]      # the criteria each aircraft must meet (id patterns)
    confidence = 0.90
    scenarios = ["monte-carlo"]
    bound = "lower"
    limit = 0.99                # fraction of aircraft
    unit = "-"

``evaluation`` names the evaluation version the file is written for; a
file for another version is refused.

Limits are in the criterion's unit; values are reported in it too (degrees
for angles, percent for fractions), SI inside. The unit must measure what
is scored (:data:`MEASURED_IN`): m for a length, deg for an angle, g (or -)
for a load factor, s for a rise or settling time, % or - for a fraction.
Every rejection names the file, the line and the reason.
"""

from __future__ import annotations

import dataclasses
import difflib
import fnmatch
import hashlib
import os
import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from rcam_bench.controller import EVALUATION_VERSION
from rcam_bench.errors import RcamBenchError, digits_text, look_up, shown_path
from rcam_bench.evaluation.kinds import FlightKind, Scenario, ScenarioGroup, of_flight
from rcam_bench.evaluation.metrics import METRICS, STEP_METRICS
from rcam_bench.evaluation.path import SEGMENTS
from rcam_bench.evaluation.signals import SIGNALS, kinds_for

SCHEMA = "rcam-bench-criteria/1"

PATH_SCENARIOS = of_flight(FlightKind.PATH)
MANOEUVRES = of_flight(FlightKind.MANOEUVRES)
SCENARIOS = tuple(Scenario)
SCENARIO_GROUPS = {g: g.members for g in ScenarioGroup}

POPULATION = "population"
"""The metric of a population criterion (not in METRICS: it scores aircraft, not samples)."""
MARGIN = "margin"
"""The metric of a robustness margin (not in METRICS: the margins flight's
grid gives it, see ``evaluate.margins``; the signal names the margin)."""
PASS_FAIL_METRICS = frozenset({"completed"})
"""Metrics whose value is only pass or fail: they have no margin to rank by."""
UNITS = {"m": 1.0, "m/s": 1.0, "deg": 180.0 / np.pi, "g": 1.0, "s": 1.0, "%": 100.0, "-": 1.0}
"""Unit -> factor from the SI value to the value in that unit."""
MEASURED_IN = {"m": ("m",), "m/s": ("m/s",), "rad": ("deg",), "s": ("s",), "-": ("-", "%", "g")}
"""The criterion units that measure a signal of each SI unit (a load factor, SI "-", is in g)."""
_METRIC_UNITS = {"rise_time": ("s",), "settling_time": ("s",), "overshoot": ("%", "-"), "fraction": ("%", "-"),
                 "completed": ("-",), POPULATION: ("-",)}
"""The units of a metric whose value is not in its signal's unit (a time, a fraction). A population's
bound is scored as the fraction it is, so its limit is one too ("%" would compare 0.99 with 99)."""
WINDOWS = ("all", "before-failure", "after-failure")
BOUNDS = ("upper", "lower")
_REQUIRED = ("id", "description", "metric", "signal", "scenarios", "limit", "unit", "provenance")
_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
"""A criterion's id. One with control characters had reached the terminal raw and made junit.xml
ill-formed XML."""
_OPTIONAL = ("segments", "window", "bound", "members", "confidence")


class CriteriaError(RcamBenchError):
    """A criteria file is malformed; the message names the line and the reason."""


@dataclass(frozen=True)
class Criterion:
    """One criterion, parsed and checked.

    ``limit`` is in ``unit``; ``scenarios`` has the groups expanded.
    """

    id: str
    description: str
    metric: str
    signal: str
    scenarios: tuple[Scenario, ...]
    segments: tuple[str, ...]
    window: str
    bound: str
    limit: float
    unit: str
    provenance: str
    line: int = 0
    members: tuple[str, ...] = ()
    confidence: float | None = None

    @property
    def graded(self) -> bool:
        """Whether its value has a margin worth ranking by (not pass/fail only)."""
        return self.metric not in PASS_FAIL_METRICS

    def to_unit(self, value_si):
        return None if value_si is None else float(value_si) * UNITS[self.unit]

    def margin(self, value) -> float | None:
        """(limit - value)/limit for an upper bound, (value - limit)/limit for a lower one."""
        if value is None or not np.isfinite(value):
            return None
        if self.limit == 0:
            return float(-value if self.bound == "upper" else value)
        m = (self.limit - value) / abs(self.limit) if self.bound == "upper" else (value - self.limit) / abs(self.limit)
        return float(m)

    def passed(self, value) -> bool:
        m = self.margin(value)
        return m is not None and m >= 0.0

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("id", "description", "metric", "signal", "scenarios", "segments",
                                           "window", "bound", "limit", "unit", "provenance")}
        if self.metric == POPULATION:
            d.update(members=list(self.members), confidence=self.confidence)
        return d


@dataclass(frozen=True)
class CriteriaSet:
    """A loaded criteria file: its criteria, its source and its SHA-256."""

    criteria: tuple[Criterion, ...]
    source: str
    sha256: str
    evaluation: str
    path: str | None = None  # the file as it was given (None: the default set, or text parsed as such)

    def members(self, population: Criterion) -> list[Criterion]:
        """The criteria each Monte-Carlo aircraft must meet for ``population``."""
        return [c for c in self.criteria if c.metric != POPULATION and Scenario.MONTE_CARLO in c.scenarios
                and any(fnmatch.fnmatchcase(c.id, pat) for pat in population.members)]

    @property
    def scenarios(self) -> tuple[Scenario, ...]:
        used = {s for c in self.criteria for s in c.scenarios}
        return tuple(s for s in SCENARIOS if s in used)


def default_criteria_text() -> tuple[str, str]:
    """(text, where) of the default criteria shipped in the package."""
    try:  # an installed package: criteria/ ships as rcam_bench.criteria_data
        res = resources.files("rcam_bench.criteria_data").joinpath("default.toml")
        return res.read_text(encoding="utf-8"), "default criteria (rcam_bench.criteria_data/default.toml)"
    except (ModuleNotFoundError, FileNotFoundError):
        pass
    # A source tree or an editable install: the repository's criteria/.
    here = Path(__file__).resolve().parents[2] / "criteria" / "default.toml"
    if here.is_file():
        return here.read_text(encoding="utf-8"), f"default criteria ({here})"
    raise CriteriaError("the default criteria are missing from this installation (rcam_bench.criteria_data)")


def load_criteria(path: str | Path | None = None) -> CriteriaSet:
    """Load and check a criteria file (the default set when ``path`` is None)."""
    if path is None:
        text, where = default_criteria_text()
    else:
        if not isinstance(path, (str, os.PathLike)):  # criteria=123 from Python had ended in a TypeError
            raise CriteriaError(f"criteria: give a criteria file's path, a CriteriaSet or None (the default set), "
                                f"received {str(path)[:80]!r}")
        p = Path(path)
        is_dir, is_file = look_up(p, "criteria file", "give the path of a .toml file", CriteriaError)
        if is_dir:
            raise CriteriaError(f"criteria file {shown_path(p)!r} is a directory; give the path of a .toml file")
        if not is_file:
            raise CriteriaError(f"criteria file {shown_path(p)!r} not found")
        where = f"criteria file {shown_path(p)!r}"
        try:
            # "utf-8-sig": a file saved as "UTF-8 with BOM" (Windows editors) had been "not valid TOML:
            # Invalid statement (at line 1, column 1)", a mark the user cannot see
            text = p.read_text(encoding="utf-8-sig")
        except UnicodeDecodeError as exc:
            raise CriteriaError(f"{where} is not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset "
                                f"{exc.start}); save it as UTF-8") from None
        except OSError as exc:
            raise CriteriaError(f"{where} cannot be read: {exc.strerror or exc}") from None
    crit = parse_criteria(text, where)
    return crit if path is None else dataclasses.replace(crit, path=str(path))


def _key_lines(text: str, index: int) -> tuple[int, dict[str, int]]:
    """Line of the index-th [[criterion]] header and of each key in it (1-based)."""
    lines = text.splitlines()
    headers = [i for i, ln in enumerate(lines) if re.match(r"^[ \t]*\[\[criterion\]\]", ln)]
    if index >= len(headers):
        return 0, {}
    start = headers[index]
    stop = headers[index + 1] if index + 1 < len(headers) else len(lines)
    keys = {}
    for i in range(start + 1, stop):
        m = re.match(r"^[ \t]*([A-Za-z0-9_-]+)[ \t]*=", lines[i])
        if m:
            keys.setdefault(m.group(1), i + 1)
    return start + 1, keys


def parse_criteria(text: str, where: str = "criteria") -> CriteriaSet:
    """Parse and check criteria TOML text."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CriteriaError(f"{where}: not valid TOML: {exc}") from None
    except ValueError:  # an integer too long to read had been a traceback
        raise CriteriaError(f"{where}: not valid criteria TOML: it holds {digits_text()}; "
                            "write that number with fewer digits (1e300, say)") from None
    except RecursionError:
        raise CriteriaError(f"{where}: not valid criteria TOML: it nests deeper than the parser goes") from None
    if doc.get("schema") != SCHEMA:
        raise CriteriaError(f"{where}, line 1: schema must be {SCHEMA!r}, received {doc.get('schema')!r}")
    unknown_top = set(doc) - {"schema", "evaluation", "criterion", "description"}
    if unknown_top:
        raise CriteriaError(f"{where}: unknown top-level key(s) {sorted(unknown_top)}; "
                            "expected schema, evaluation, description and [[criterion]] tables")
    entries = doc.get("criterion")
    if not isinstance(entries, list) or not entries:
        raise CriteriaError(f"{where}: no [[criterion]] tables")
    seen = {}
    out = []
    for i, entry in enumerate(entries):
        line, keys = _key_lines(text, i)
        here = f"{where}, line {line}"
        out.append(_criterion(entry, where, line, keys))
        if out[-1].id in seen:
            raise CriteriaError(f"{here} (criterion {out[-1].id!r}): duplicate criterion id {out[-1].id!r} "
                                f"(first at line {seen[out[-1].id]})")
        seen[out[-1].id] = line
    version = doc.get("evaluation", EVALUATION_VERSION)
    if version != EVALUATION_VERSION:
        raise CriteriaError(f"{where}: written for evaluation {version!r}, but this is {EVALUATION_VERSION!r}; "
                            f"set evaluation = {EVALUATION_VERSION!r} after checking the file against "
                            "docs/evaluation.md (its last section lists the changes)")
    crit = CriteriaSet(tuple(out), where, hashlib.sha256(text.encode("utf-8")).hexdigest(), str(version))
    for c in crit.criteria:
        if c.metric == POPULATION and not crit.members(c):
            line, keys = _key_lines(text, [x.id for x in crit.criteria].index(c.id))
            raise CriteriaError(f"{where}, line {keys.get('members', line)} (criterion {c.id!r}): members "
                                f"{list(c.members)} match no criterion that applies to monte-carlo")
    return crit


NONNEGATIVE_METRICS = frozenset({"max_abs", "rms", "gate_abs", "fraction", "rise_time", "settling_time",
                                 "overshoot", "completed"})
"""Metrics whose value is never negative (magnitudes, fractions, times)."""


def _never_passes(metric: str, bound: str, limit: float, unit: str) -> str | None:
    """Why a limit can never be met, or None."""
    if metric in NONNEGATIVE_METRICS and bound == "upper" and limit < 0:
        return f"the {metric} value is never negative, so it is never <= {limit:g}"
    if metric in ("fraction", "completed", POPULATION) and bound == "lower":
        top = 100.0 if unit == "%" else 1.0
        if limit > top:
            return f"the {metric} value is at most {top:g} {unit}, so it is never >= {limit:g}"
    return None


def _suggest(value, choices):
    names = [str(c) for c in choices]  # enum members by their names in the file
    close = difflib.get_close_matches(str(value), names, n=1)
    return f"; did you mean {close[0]!r}?" if close else f"; known: {', '.join(names)}"


def _criterion(entry: dict, where: str, line: int, keys: dict) -> Criterion:
    ident = entry.get("id", "?")

    class _Here(str):
        """'file, line N (criterion id)', N the line of the key at fault when given."""

        def __call__(self, key=None):
            return f"{where}, line {keys.get(key, line)} (criterion {ident!r})"

    here = _Here(f"{where}, line {line} (criterion {ident!r})")
    unknown = set(entry) - set(_REQUIRED) - set(_OPTIONAL)
    if unknown:
        raise CriteriaError(f"{here(sorted(unknown)[0])}: unknown key(s) {sorted(unknown)}{_suggest(sorted(unknown)[0], _REQUIRED + _OPTIONAL)}")
    missing = [k for k in _REQUIRED if k not in entry]
    if missing:
        raise CriteriaError(f"{here}: missing key(s) {missing}")
    for key in ("id", "description", "metric", "signal", "unit", "provenance"):
        if not isinstance(entry[key], str) or not entry[key].strip():
            raise CriteriaError(f"{here(key)}: {key} must be a non-empty string, received {entry[key]!r}")
    if not _ID.fullmatch(entry["id"]):  # it names the record in the terminal, junit.xml and the report's anchors
        raise CriteriaError(f"{here('id')}: id {entry['id']!r} must be letters, digits, '.', '_' and '-', starting "
                            "with a letter or digit (e.g. track.e_lat.turn)")
    if entry["metric"] not in METRICS and entry["metric"] not in (POPULATION, MARGIN):
        raise CriteriaError(f"{here('metric')}: unknown metric {entry['metric']!r}{_suggest(entry['metric'], (*METRICS, POPULATION, MARGIN))}")
    if entry["signal"] not in SIGNALS:
        raise CriteriaError(f"{here('signal')}: unknown signal {entry['signal']!r}{_suggest(entry['signal'], SIGNALS)}")
    if entry["unit"] not in UNITS:
        raise CriteriaError(f"{here('unit')}: unknown unit {entry['unit']!r}{_suggest(entry['unit'], UNITS)}")
    limit = entry["limit"]
    if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not np.isfinite(limit):
        raise CriteriaError(f"{here('limit')}: limit must be a finite number, received {limit!r}")
    scen = entry["scenarios"]
    if not isinstance(scen, list) or not scen or not all(isinstance(s, str) for s in scen):
        raise CriteriaError(f"{here('scenarios')}: scenarios must be a non-empty list of names, received {scen!r}")
    expanded = []
    for s in scen:
        if s in SCENARIO_GROUPS:
            expanded += SCENARIO_GROUPS[ScenarioGroup(s)]
        elif s in SCENARIOS:
            expanded.append(Scenario(s))
        else:
            raise CriteriaError(f"{here('scenarios')}: unknown scenario {s!r}{_suggest(s, SCENARIOS + tuple(SCENARIO_GROUPS))}")
    segs = entry.get("segments", list(SEGMENTS))
    if not isinstance(segs, list) or not segs or not all(isinstance(s, str) for s in segs):
        raise CriteriaError(f"{here('segments')}: segments must be a non-empty list of names, received {segs!r}")
    for s in segs:
        if s not in SEGMENTS:
            raise CriteriaError(f"{here('segments')}: unknown segment {s!r}{_suggest(s, SEGMENTS)}")
    window = entry.get("window", "all")
    if window not in WINDOWS:
        raise CriteriaError(f"{here('window')}: unknown window {window!r}{_suggest(window, WINDOWS)}")
    bound = entry.get("bound", "upper")
    if bound not in BOUNDS:
        raise CriteriaError(f"{here('bound')}: bound must be 'upper' or 'lower', received {bound!r}")
    never = _never_passes(entry["metric"], bound, float(limit), entry["unit"])
    if never:
        raise CriteriaError(f"{here('limit')}: limit {limit!r} can never pass: {never}; check its sign and bound")
    if entry["metric"] in STEP_METRICS and not set(expanded) <= set(MANOEUVRES):
        raise CriteriaError(f"{here('metric')}: metric {entry['metric']!r} applies to the manoeuvres only")
    is_margin = entry["metric"] == MARGIN
    if is_margin != (Scenario.MARGINS in expanded) or (is_margin and expanded != [Scenario.MARGINS]):
        raise CriteriaError(f"{here('metric')}: the margins scenario is scored with metric \"{MARGIN}\" only, and "
                            f"metric \"{MARGIN}\" applies to scenarios = [\"margins\"] only (received metric "
                            f"{entry['metric']!r} on {[str(s) for s in expanded]})")
    kind, readable = SIGNALS[entry["signal"]].kind, kinds_for(entry["metric"])
    if kind not in readable:
        fits = [name for name, sig in SIGNALS.items() if sig.kind in readable]
        raise CriteriaError(f"{here('signal')}: metric {entry['metric']!r} cannot read signal {entry['signal']!r} "
                            f"(a {kind} signal); it reads {', '.join(fits[:6])}{', ...' if len(fits) > 6 else ''}")
    units = _METRIC_UNITS.get(entry["metric"]) or MEASURED_IN[SIGNALS[entry["signal"]].unit]
    if entry["unit"] not in units:  # a length in deg had been scored as 57.3 "deg" per metre
        what = f"metric {entry['metric']!r}" if entry["metric"] in _METRIC_UNITS else \
            f"signal {entry['signal']!r} (SI unit {SIGNALS[entry['signal']].unit})"
        raise CriteriaError(f"{here('unit')}: unit {entry['unit']!r} cannot measure {what}; give "
                            f"{' or '.join(repr(u) for u in units)}")
    members, confidence = (), None
    if entry["metric"] == POPULATION:
        members = entry.get("members")
        if not isinstance(members, list) or not members or not all(isinstance(m, str) for m in members):
            raise CriteriaError(f"{here('members')}: a population criterion needs members, a non-empty list of "
                                f"criterion ids or patterns such as \"safety.*\", received {members!r}")
        confidence = entry.get("confidence")
        if isinstance(confidence, bool) or not isinstance(confidence, (int, float)) or not 0 < confidence < 1:
            raise CriteriaError(f"{here('confidence')}: confidence must be a number between 0 and 1 "
                                f"(0.90 for 90 %), received {confidence!r}")
        if expanded != [Scenario.MONTE_CARLO]:
            raise CriteriaError(f"{here('scenarios')}: a population criterion applies to [\"monte-carlo\"] only")
        if bound != "lower" or not 0 < limit <= 1 or entry["unit"] != "-":
            raise CriteriaError(f"{here('limit')}: a population criterion is a lower bound on a fraction: "
                                f'bound = "lower", unit = "-", 0 < limit <= 1 (received {bound}, {limit!r})')
        members = tuple(members)
    else:
        for key in ("members", "confidence"):
            if key in entry:
                raise CriteriaError(f"{here(key)}: {key} belongs to population criteria only "
                                    f'(metric = "{POPULATION}")')
    return Criterion(
        id=entry["id"], description=entry["description"], metric=entry["metric"], signal=entry["signal"],
        scenarios=tuple(dict.fromkeys(expanded)), segments=tuple(segs), window=window, bound=bound,
        limit=float(limit), unit=entry["unit"], provenance=entry["provenance"], line=line, members=members,
        confidence=None if confidence is None else float(confidence),
    )
