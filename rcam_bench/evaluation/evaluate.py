"""``rcam_bench.evaluate``: fly the evaluation, score it, keep everything.

A whole evaluation is three flights (the path scenarios, the manoeuvres,
the margins) flown as one batch: one controller, reset once, every
aircraft ending at its own time. Each flight's time histories become named
signals per aircraft (:func:`aircraft_signals`), every criterion is
computed from them with its metric, and the worst aircraft of a scenario
gives the scenario's value. A controller failure stops the batch; what was
flown until then is scored and kept.
"""

from __future__ import annotations

import datetime as _dt
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from rcam_bench import interrupts
from rcam_bench.controller import EVALUATION_VERSION, INCREMENTS, REF
from rcam_bench.errors import ControllerError, PluginLoadError, whole
from rcam_bench.evaluation import scenarios as S
from rcam_bench.evaluation.criteria import POPULATION, CriteriaSet, Criterion, load_criteria
from rcam_bench.evaluation.kinds import FlightKind, Scenario
from rcam_bench.evaluation.metrics import METRICS, NO_VALUE, PEAKS, STEP_METRICS, Samples
from rcam_bench.evaluation.path import SEGMENTS, ApproachPath, PathReferences, coordinated_bank
from rcam_bench.evaluation.references import Stacked, StraightLine
from rcam_bench.evaluation.simulator import FlightRecord, fly
from rcam_bench.model import parameters as P
from rcam_bench.model.backend import resolve, use
from rcam_bench.model.plant import POSITION_MAX, POSITION_MIN, RATE_LIMITS
from rcam_bench.model.signals import X, Y
from rcam_bench.model.trim import TrimResult, stall_speed, trim
from rcam_bench.plugins.loader import file_problem, spec_of
from rcam_bench.plugins.runner import STEP_TIMEOUT, InProcessRunner, make_runner
from rcam_bench.plugins.sandbox import kill_descendants, now_ticks, protect_scorer

RESULTS_SCHEMA = "rcam-bench-results/2"
RECORD_EVERY = 2  # record at 50 Hz, the controllers' rate
INLINE_AIRCRAFT = 1000
"""Campaigns up to this size list their aircraft in results.json too; every
campaign's aircraft are in monte_carlo.npz beside it."""
MC_FILE = "monte_carlo.npz"


@dataclass
class Flight:
    """One batched flight of the evaluation and what it flew."""

    name: FlightKind
    specs: list
    record: FlightRecord | None = None
    error: dict | None = None
    wall_time: float = 0.0
    _views: dict = field(default_factory=dict, repr=False)

    def view(self, i: int) -> AircraftView:
        """Aircraft i's :class:`AircraftView`, computed once (scoring and the report read the same)."""
        if i not in self._views:
            self._views[i] = aircraft_view(self, i, self.specs[i])
        return self._views[i]


@dataclass
class Results:
    """Everything an evaluation produced (``to_dict()`` is results.json)."""

    controller: dict
    criteria: CriteriaSet
    scenarios: list[str]
    records: list[dict]
    flights: list[Flight]
    errors: list[dict]
    seeds: dict
    command_line: str = ""
    wall_time: float = 0.0
    path: ApproachPath = field(default_factory=ApproachPath)
    isolation: dict = field(default_factory=lambda: {"mode": "in-process"})
    monte_carlo: dict | None = None
    backend: str = "numpy"
    timing: dict = field(default_factory=dict)
    execution: dict = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return not self.errors

    @property
    def passed(self) -> bool:
        return self.complete and bool(self.records) and all(r["passed"] for r in self.records)

    @property
    def exit_code(self) -> int:
        return 2 if not self.complete else 0 if self.passed else 1

    def summary(self) -> dict:
        by_crit: dict[str, dict] = {}
        for r in self.records:
            cur = by_crit.get(r["criterion"])
            key = -np.inf if r["margin"] is None else r["margin"]
            if cur is None or key < (-np.inf if cur["margin"] is None else cur["margin"]):
                by_crit[r["criterion"]] = {k: r[k] for k in ("scenario", "value", "limit", "margin", "passed", "unit",
                                                                "bound")}
        for cid, worst in by_crit.items():
            worst["passed"] = all(r["passed"] for r in self.records if r["criterion"] == cid)
        # The smallest margin ranks runs: pass/fail-only criteria (safety.completes) have none to give.
        margins = [r for r in self.records if r["margin"] is not None and r.get("graded", True)]
        smallest = min(margins, key=lambda r: r["margin"]) if margins else None
        return {
            "passed": self.passed,
            "complete": self.complete,
            "criteria_passed": sum(1 for w in by_crit.values() if w["passed"]),
            "criteria_total": len(by_crit),
            "records_passed": sum(1 for r in self.records if r["passed"]),
            "records_total": len(self.records),
            "smallest_margin": None if smallest is None else
            {"criterion": smallest["criterion"], "scenario": smallest["scenario"], "margin": smallest["margin"]},
            "worst_by_criterion": by_crit,
        }

    def write(self, folder, *, report: bool = True, analysis: bool = True, recording: bool = True) -> dict:
        """Write the files ``rcam-bench evaluate --out folder`` writes (results.json,
        junit.xml, histories.npz, report.html and analysis.html, recording.rrd),
        replacing the folder whole and atomically; returns {label: path}. (The
        one call of the evaluation layer into the report layer, for the API's
        convenience: the report package imports the evaluation, never the
        other way round.)"""
        from rcam_bench.report.files import write_run

        return write_run(self, folder, report=report, analysis=analysis, recording=recording)

    def to_dict(self) -> dict:
        from rcam_bench import __version__

        return {
            "schema": RESULTS_SCHEMA,
            "evaluation_version": EVALUATION_VERSION,
            "package_version": __version__,
            "created_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "command_line": self.command_line,
            "controller": self.controller,
            "criteria": {"source": self.criteria.source, "path": self.criteria.path, "sha256": self.criteria.sha256,
                         "count": len(self.criteria.criteria),
                         "definitions": [c.to_dict() for c in self.criteria.criteria]},
            "scenarios": self.scenarios,
            "seeds": self.seeds,
            # The Monte-Carlo aircraft are in "monte_carlo" (and monte_carlo.npz), wherever they flew.
            "flights": [{
                "name": str(f.name), "wall_time_s": round(f.wall_time, 3), "error": f.error,
                "aircraft": [dict(s.to_dict(), end_reason=(f.record.end_reason[i] if f.record else "not flown"),
                                  end_time=(float(f.record.time(i)[-1]) if f.record else None))
                             for i, s in enumerate(f.specs) if s.scenario != Scenario.MONTE_CARLO],
            } for f in self.flights if any(s.scenario != Scenario.MONTE_CARLO for s in f.specs)],
            "records": self.records,
            "errors": self.errors,
            "summary": self.summary(),
            "monte_carlo": self._monte_carlo_section(),
            "isolation": self.isolation,
            "backend": self.backend,
            "execution": self.execution,
            "timing": {"wall_time_s": round(self.wall_time, 3), **{k: round(v, 3) for k, v in self.timing.items()}},
        }

    def _monte_carlo_section(self) -> dict | None:
        if self.monte_carlo is None:
            return None
        mc = dict(self.monte_carlo)
        if mc["N"] > INLINE_AIRCRAFT:
            mc["aircraft"] = None
        mc["per_aircraft"] = {"file": MC_FILE, "inline": mc["aircraft"] is not None}
        return mc


# --- signals ------------------------------------------------------------------

def sample_signals(y: np.ndarray, refs: np.ndarray, mass) -> dict:
    """The criteria's signals (SI) that one sample's outputs and references
    give: y (..., 21) outputs of table 2.6, refs (..., 10) references, mass
    broadcast against y[..., 0]. [kg]"""
    VA = y[..., Y["VA"]]
    return {
        "e_lat": refs[..., REF["e_lat"]],
        "e_vert": refs[..., REF["e_vert"]],
        "dVA": VA - refs[..., REF["VA_ref"]],
        "ny": y[..., Y["ny"]],
        "phi": y[..., Y["phi"]],
        "beta": y[..., Y["beta"]],
        "alpha": y[..., Y["alpha"]],
        "airspeed_over_stall": VA / stall_speed(mass),
    }


def record_rates(pos: np.ndarray, t: np.ndarray, rows=None) -> np.ndarray:
    """Rates between records, as the rate criteria read them: row j of
    ``pos`` (k, or k by any columns) over the record times ``t`` (k,) is
    (pos[j] - pos[j-1]) / (t[j] - t[j-1]), row 0 zero. With ``rows``
    (record indices), only those rows, the same numbers (what a report's
    band of many aircraft draws)."""
    across = (-1,) + (1,) * (pos.ndim - 1)  # the times against every column
    if rows is None:
        return np.concatenate((np.zeros((1,) + pos.shape[1:]), np.diff(pos, axis=0) / np.diff(t).reshape(across)))
    rows = np.asarray(rows)
    later = rows > 0
    j = rows[later]
    out = np.zeros((rows.size,) + pos.shape[1:])
    out[later] = (pos[j] - pos[j - 1]) / (t[j] - t[j - 1]).reshape(across)
    return out


def aircraft_signals(rec: FlightRecord, i: int) -> tuple[np.ndarray, dict]:
    """Named signals (SI) of aircraft i up to its end: (t, signals)."""
    k = rec.end_index[i] + 1
    y = rec.outputs[:k, :, i]
    refs = rec.references[:k, :, i]
    t = rec.t[:k]
    sig = sample_signals(y, refs, rec.aircraft.mass[i])
    v_ground = np.hypot(y[:, Y["uV"]], y[:, Y["vV"]])
    phi_ref = coordinated_bank(refs[:, REF["chi_dot_ref"]], v_ground)
    sig["dnz"] = y[:, Y["nz"]] - 1.0 / np.cos(phi_ref)
    # Actuators: rates between records, limits, the failed engine excluded.
    pos = rec.states[:k, -len(INCREMENTS):, i]
    failed = np.asarray(rec.failed[:k, :, i])
    rates = record_rates(pos, t)
    lo, hi = POSITION_MIN, POSITION_MAX
    ratio = np.abs(rates) / RATE_LIMITS
    dead = np.zeros_like(pos, dtype=bool)
    dead[:, 3:5] = failed
    ratio[dead] = np.nan
    for j, name in enumerate(INCREMENTS):
        sig[f"rate_ratio_{name}"] = ratio[:, j]
    sig["rate_limited"] = np.nan_to_num(ratio, nan=0.0).max(axis=1) >= 0.98
    at_limit = ((pos <= lo + 1e-9) | (pos >= hi - 1e-9)) & ~dead
    sig["position_limited"] = at_limit.any(axis=1)
    sig["segment"] = np.rint(refs[:, REF["segment"]]).astype(int)
    sig["s"] = refs[:, REF["s"]]
    sig["failed"] = failed.any(axis=1)
    return t, sig


# --- the evaluation -------------------------------------------------------------

def evaluate(controller, *, scenarios=None, monte_carlo: int = S.MONTE_CARLO_N, seed: int = 0, criteria=None,
             params: dict | None = None, isolate: bool = False, progress: bool = False,
             command_line: str = "", step_timeout: float | None = None, limits=None,
             strict: bool = False, monte_carlo_aircraft: int | None = None, backend: str | None = None,
             workers: int | None = None, scheduler: str | None = None, chunk_size: int | None = None) -> Results:
    """Fly and score a controller.

    Parameters
    ----------
    controller: a spec (``file.py``, ``file.py:Class``, ``module:Class``,
        an entry point name), or a controller object (in process only).
    scenarios: names to fly (default: every scenario of the criteria, the
        monte-carlo one only when ``monte_carlo`` > 0).
    monte_carlo: number N of Monte-Carlo aircraft (300 by default; 0 leaves
        the scenario out).
    seed: Monte-Carlo seed.
    monte_carlo_aircraft: fly only aircraft K of the campaign of N: its
        draws and values are those it has in the whole campaign, bit for
        bit (for a controller that computes each aircraft on its own).
    criteria: a :class:`CriteriaSet`, a path to a criteria file, or None for
        the default set.
    params: constructor arguments for a spec.
    isolate: run the controller in its own confined process (specs only;
        see docs/ci-gating.md for what that protects). When a script calls
        this, nothing of the script is re-run: the child is a fresh
        interpreter that imports only the plugin.
    limits: :class:`~rcam_bench.plugins.sandbox.Limits` of the isolated
        process (default: 4 GiB of address space, ...).
    strict: refuse to run where the controller cannot be confined
        (no Landlock), instead of warning; implies ``isolate``.
    backend: the plant backend, "numba", "numpy" or None/"auto" for the
        default (numba when installed; $RCAM_BENCH_BACKEND).
    workers, scheduler: fly the Monte-Carlo campaign on dask.distributed, on
        a ``LocalCluster`` of ``workers`` processes or on the cluster whose
        scheduler is at ``scheduler`` (``tcp://host:8786``); neither: in
        this process, with no dask import (:mod:`rcam_bench.campaign`).
    chunk_size: Monte-Carlo aircraft per chunk (one batch, one task); the
        values do not depend on it.

    Returns
    -------
    :class:`Results`. Plugin faults are recorded in it, never raised; a
    plugin that cannot be loaded at all raises
    :class:`~rcam_bench.errors.PluginLoadError`.
    """
    start = time.perf_counter()
    # What needs no plant is checked before the backend resolves (numba's import, half of a refused run's
    # second): a missing file, a criteria file or a scenario that is wrong is refused as soon as it can be.
    controller = spec_of(controller)
    for name, flag in (("isolate", isolate), ("strict", strict)):
        if flag not in (True, False):  # isolate="no" had been taken as True
            raise PluginLoadError(f"{name}: give True or False, received {str(flag)[:80]!r}")
    if params is not None and not isinstance(params, Mapping):  # params="k_phi=2" had been a ValueError of dict()
        raise PluginLoadError(f"params: give the controller's constructor arguments as a dict, e.g. "
                              f"{{'k_phi': 1.0}}, received {str(params)[:80]!r}")
    isolate = isolate or strict
    if isolate and not isinstance(controller, str):  # had flown the whole run, then failed on the in-process runner
        raise PluginLoadError(f"isolate: an isolated controller is loaded from its spec (file.py, module:Class, an "
                              f"entry point) in a process of its own; {type(controller).__name__!r} is an object of "
                              "this process: give its spec, or isolate=False")
    crit, wanted = checked_inputs(controller, criteria, scenarios, monte_carlo, seed, monte_carlo_aircraft)
    with use(resolve(backend)) as plant_backend:  # trims and flights alike
        return _evaluate(controller, wanted, whole(monte_carlo), whole(seed), crit, params, isolate, progress,
                         command_line, step_timeout, limits, strict, monte_carlo_aircraft, plant_backend, workers,
                         scheduler, chunk_size, start)


def _evaluate(controller, wanted, monte_carlo, seed, crit, params, isolate, progress, command_line,
              step_timeout, limits, strict, monte_carlo_aircraft, plant_backend, workers, scheduler, chunk_size,
              start) -> Results:
    """:func:`evaluate` once its inputs are checked (``monte_carlo`` and ``seed`` plain ints)."""
    protect_scorer()
    run_tick = now_ticks()
    limit = STEP_TIMEOUT if step_timeout is None else step_timeout

    def new_runner():
        if isinstance(controller, str):
            return make_runner(controller, params, isolate=isolate, step_timeout=limit, limits=limits, strict=strict)
        return InProcessRunner.for_object(controller, step_timeout=limit)

    path = ApproachPath()
    campaign = None
    here = []  # the Monte-Carlo aircraft that fly in the batch of the other flights
    if Scenario.MONTE_CARLO in wanted:
        from rcam_bench.campaign import Campaign

        campaign = Campaign(controller, params=params, isolate=isolate, strict=strict, limits=limits,
                            step_timeout=limit, backend=plant_backend, criteria=crit, n=monte_carlo, seed=seed,
                            only=monte_carlo_aircraft, chunk_size=chunk_size, workers=workers, scheduler=scheduler)
        here = campaign.start()
    flights = fixed_flights(wanted, path, here)
    timing = {"load_s": 0.0, "fly_s": 0.0, "score_s": 0.0}
    # Every flight of the evaluation in one batch (with the campaign's first chunk when it flies here): one
    # controller, reset once. The campaign's other chunks fly after it, or on the cluster meanwhile.
    try:
        flown = fly_batch(flights, new_runner, path, progress, plant_backend, isolate, run_tick)
    except BaseException:
        if campaign is not None:
            campaign.abort()  # a cluster started for this run stops with it
        raise
    timing.update(load_s=flown["load_s"], fly_s=flown["fly_s"])
    identity, isolation, errors = flown["identity"], flown["isolation"], flown["errors"]
    values = None
    if campaign is not None:
        values = campaign.finish(progress=progress, sha256=(identity or {}).get("sha256"))
        errors += values.errors
        timing["campaign_s"] = values.wall_time
        identity = identity or values.identity
        if not flights:  # the campaign alone: its controller's isolation record
            isolation = values.isolation or isolation
    t_score = time.perf_counter()
    records, mc = score(flights, crit, wanted, path, values)
    timing["score_s"] = time.perf_counter() - t_score
    seeds = {"turbulence": S.TURBULENCE_SEED, "monte_carlo": seed if Scenario.MONTE_CARLO in wanted else None,
             "monte_carlo_n": monte_carlo if Scenario.MONTE_CARLO in wanted else 0,
             "monte_carlo_aircraft": monte_carlo_aircraft}
    return Results(controller=identity or {}, criteria=crit, scenarios=wanted, records=records, flights=flights,
                   errors=errors, seeds=seeds, command_line=command_line or " ".join(sys.argv),
                   wall_time=time.perf_counter() - start, path=path, isolation=isolation, monte_carlo=mc,
                   backend=plant_backend, timing=timing, execution={} if values is None else values.execution)


def checked_inputs(controller, criteria, scenarios, monte_carlo, seed, monte_carlo_aircraft=None
                   ) -> tuple[CriteriaSet, list[Scenario]]:
    """The criteria set and the scenarios a run flies, and a controller file that is there: what is checked
    before the backend is chosen (numba's import, half of a refused run's second). Raises the error of the
    first that is wrong (CriteriaError, ScenarioError, PluginLoadError)."""
    crit = criteria if isinstance(criteria, CriteriaSet) else load_criteria(criteria)
    wanted = wanted_scenarios(crit, scenarios, monte_carlo, seed, monte_carlo_aircraft)
    problem = file_problem(controller) if isinstance(controller, str) else None
    if problem:  # the loader's own check of the file, ahead of it
        raise PluginLoadError(problem)
    return crit, wanted


def wanted_scenarios(crit: CriteriaSet, scenarios, monte_carlo, seed, monte_carlo_aircraft=None) -> list[Scenario]:
    """The scenarios a run flies: those named, else every scenario of the
    criteria (the Monte Carlo when N > 0); ScenarioError for a bad request."""
    if whole(monte_carlo) is None or monte_carlo < 0:
        raise S.ScenarioError(f"--monte-carlo {monte_carlo}: the number of Monte-Carlo aircraft must be a whole "
                              "number >= 0 (0 leaves the scenario out)")
    if S.seed_problem(seed):
        raise S.ScenarioError(S.seed_problem(seed))
    if scenarios:
        wanted = S.check_scenarios(scenarios)
    else:
        wanted = [s for s in crit.scenarios if s != Scenario.MONTE_CARLO or monte_carlo > 0]
    if monte_carlo_aircraft is not None:
        wanted = [Scenario.MONTE_CARLO]
    if Scenario.MONTE_CARLO in wanted and monte_carlo <= 0:
        raise S.ScenarioError("the monte-carlo scenario needs --monte-carlo N with N > 0")
    return wanted


def fixed_flights(wanted, path: ApproachPath, here=()) -> list[Flight]:
    """The flights of the scenarios ``wanted`` but the Monte-Carlo campaign
    (the path scenarios, the manoeuvres, the margins), with the campaign's
    aircraft ``here`` that fly in their batch."""
    plans = []
    path_names = [s for s in wanted if Scenario(s).flight is FlightKind.PATH and s != Scenario.MONTE_CARLO]
    if path_names or here:
        plans.append((FlightKind.PATH, S.path_batch(path_names, path) + list(here)))
    man = [s for s in wanted if Scenario(s).flight is FlightKind.MANOEUVRES]
    if man:
        plans.append((FlightKind.MANOEUVRES, S.manoeuvre_specs(man)))
    if FlightKind.MARGINS in wanted:
        plans.append((FlightKind.MARGINS, S.margin_specs()))
    return [Flight(name, specs) for name, specs in plans]


def fly_batch(flights, new_runner, path, progress, backend, isolate: bool, run_tick, first: bool = True) -> dict:
    """Fly ``flights`` as one batch with the controller ``new_runner()`` loads,
    setting each flight's record and error. Returns the controller's identity,
    the isolation record, the errors (what stopped the batch, what the
    sandbox saw) and the load and flight times. The processes of a dask
    cluster started here are the scorer's own, never killed as the
    controller's leftovers (:func:`rcam_bench.campaign.cluster_processes`).

    ``first``: the run's first load of the controller, before any flight. A
    controller that cannot load or be built then is bad input and raises;
    in a later batch (a campaign's chunk, a sweep's point) it is that
    batch's error, and what the run flew before is kept."""
    out = {"identity": None, "errors": [], "load_s": 0.0, "fly_s": 0.0,
           "isolation": {"mode": "in-process", "note": "the controller ran inside the scorer: for trusted code only"}}
    errors = out["errors"]
    runner = None
    if flights and interrupts.requested():
        for f in flights:
            f.error = {"phase": "interrupted", "message": f"not flown: the run was interrupted "
                                                         f"({interrupts.signal_name()})", "detail": ""}
    elif flights:
        t0 = time.perf_counter()
        try:
            runner = new_runner()
        except (ControllerError, PluginLoadError) as exc:
            phase = getattr(exc, "phase", "load")
            if first and phase in ("load", "construct"):
                raise  # the controller cannot start: bad input, said in one line before any flight
            for f in flights:
                f.error = {"phase": phase, "message": str(exc), "detail": getattr(exc, "detail", "")}
            errors.append(dict(flights[0].error, flight=_batch_name(flights)))
    if runner is None:
        return out
    out["identity"] = runner.identity.to_dict()
    try:
        t_fly = time.perf_counter()
        record = _fly(flights, runner, path, progress, backend)
        out["fly_s"], out["load_s"] = time.perf_counter() - t_fly, t_fly - t0
    finally:
        runner.close()
        left = [] if isolate else kill_descendants(run_tick, exclude=_cluster_processes)
    error = None
    if record.error is not None:
        err = record.error
        error = {"phase": err.phase, "t": err.t, "message": str(err), "detail": err.detail}
    elif record.interrupted_at is not None:
        t_int = record.interrupted_at
        error = {"phase": "interrupted", "t": t_int, "detail": "",
                 "message": f"interrupted ({interrupts.signal_name()}) at t = {t_int:.2f} s"}
    for f, cols in zip(flights, _columns(flights)):
        f.record = record.columns(cols)
        f.wall_time = record.wall_time
        if error is not None:
            f.error = dict(error)
    if error is not None:  # one error: it stopped the one batch, every flight in it
        errors.append(dict(error, flight=_batch_name(flights)))
    if isolate:
        out["isolation"] = runner.record()
        problems = runner.violations
    else:
        problems = [f"the controller left {len(left)} process(es) running (pid {', '.join(map(str, left))}): "
                    "killed"] if left else []
    for problem in problems:
        errors.append({"flight": _batch_name(flights), "phase": "sandbox", "message": f"sandbox: {problem}"})
    return out


def _cluster_processes() -> set[int]:
    from rcam_bench.campaign import cluster_processes  # imports dask only where it already is

    return cluster_processes()


def _batch_name(flights) -> str:
    """The flights of the batch, as an error names them ("path, manoeuvres, margins")."""
    return ", ".join(str(f.name) for f in flights)


def _columns(flights) -> list[slice]:
    """Each flight's aircraft in the evaluation's batch, in order."""
    ends = np.cumsum([0] + [len(f.specs) for f in flights])
    return [slice(int(a), int(b)) for a, b in zip(ends[:-1], ends[1:])]


def _part(kind: FlightKind, specs, path: ApproachPath) -> dict:
    """One flight's share of the batch: trim point, start state, reference
    source and time limit."""
    n = len(specs)
    if kind == FlightKind.PATH:
        point = trim(S.VA_REF, 0.0, mass=[s.mass for s in specs], xcg=[s.xcg for s in specs],
                     zcg=[s.zcg for s in specs], track=np.pi / 2, wind_e=np.array([s.wind for s in specs], float).T,
                     altitude=path.h0)
        fail = np.full((2, n), np.inf)
        fail[0] = [s.fail_engine1_progress for s in specs]
        refs = PathReferences(path, S.VA_REF, start_progress=0.0, failure_progress=fail)
        return {"point": point, "state": point.state, "references": refs,
                "t_final": S.TIME_FACTOR * S.nominal_duration(path)}
    point = trim(np.full(n, S.VA_REF), 0.0, track=0.0, altitude=1000.0)
    if kind == FlightKind.MANOEUVRES:
        steps = [s.extra["step"] for s in specs]
        refs = StraightLine(VA_ref=S.VA_REF, step_time=S.MANOEUVRE_STEP_TIME,
                            dVA=[st.get("dVA", 0.0) for st in steps], dh=[st.get("dh", 0.0) for st in steps],
                            dlateral=[st.get("dlateral", 0.0) for st in steps])
        return {"point": point, "state": point.state, "references": refs, "t_final": S.MANOEUVRE_DURATION,
                "gains": np.ones((len(INCREMENTS), n))}
    # margins: level, calm, starting 5 m right of and 5 m above the path.
    state = point.state.copy()
    state[X["y_e"]] += S.MARGIN_OFFSET      # east = right of a northbound path
    state[X["z_e"]] -= S.MARGIN_OFFSET      # z down: 5 m up
    return {"point": point, "state": state, "references": StraightLine(VA_ref=S.VA_REF),
            "t_final": S.MARGIN_DURATION}


def flight_setup(flights, path: ApproachPath) -> dict:
    """The arguments of :func:`~rcam_bench.evaluation.simulator.fly` (all but
    the controller) that fly every flight of ``flights`` as one batch, each
    aircraft to its own time limit (the path's environment holds the path
    aircraft's wind; the others fly calm). The evaluation, the tests and the
    Gymnasium environment all fly what this returns."""
    parts = [_part(f.name, f.specs, path) for f in flights]
    specs = [s for f in flights for s in f.specs]
    cols = _columns(flights)
    return {
        "trim": TrimResult.concatenate(p["point"] for p in parts),
        "t_final": np.concatenate([np.full(len(f.specs), p["t_final"]) for f, p in zip(flights, parts)]),
        "state": np.concatenate([p["state"] for p in parts], axis=1),
        "references": Stacked([(c, p["references"]) for c, p in zip(cols, parts)]),
        "wind": S.path_environment(specs, path), "delays": [s.delay for s in specs],
        "gains": S.gain_matrix(specs), "record_every": RECORD_EVERY,
    }


def _fly(flights, runner, path, progress, backend) -> FlightRecord:
    return fly(controller=runner, progress=progress, label="flying", backend=backend, **flight_setup(flights, path))


# --- scoring ------------------------------------------------------------------

@dataclass
class AircraftView:
    """One aircraft's named signals, computed once for every criterion."""

    t: np.ndarray
    signals: dict
    kind: FlightKind     # the path (scored along it, to its gate); manoeuvres and margins over a fixed time
    done: bool           # flew its whole window: reached the gate, or the time limit
    reason: str
    end_t: float
    completed: frozenset  # path: indices of the segments flown to their end
    at_gate: dict | None = None
    extra: dict = field(default_factory=dict)


def aircraft_view(f: Flight, i: int, spec) -> AircraftView:
    rec = f.record
    t, sig = aircraft_signals(rec, i)
    reason = rec.end_reason[i]
    end_t = float(t[-1]) if t.size else 0.0
    if f.name == FlightKind.PATH:
        done = reason == "finished"
        reached = int(sig["segment"].max()) if sig["segment"].size else -1
        completed = frozenset(range(len(SEGMENTS))) if done else frozenset(range(max(reached, 0)))
        at_gate = {k: v[-1] for k, v in sig.items() if np.ndim(v) == 1} if done else None
        return AircraftView(t, sig, f.name, done, reason, end_t, completed, at_gate)
    extra = {}
    if f.name == FlightKind.MANOEUVRES:
        step = spec.extra["step"]
        extra = {"step_time": S.MANOEUVRE_STEP_TIME}
        h0 = -rec.trim.state[11, i]
        y = rec.outputs[: rec.end_index[i] + 1, :, i]
        if "dh" in step:
            sig["altitude_response"], extra["target"] = -y[:, Y["z"]] - h0, step["dh"]
        elif "dVA" in step:
            sig["airspeed_response"], extra["target"] = y[:, Y["VA"]] - S.VA_REF, step["dVA"]
        else:
            after = t >= S.MANOEUVRE_STEP_TIME
            sig["lateral_response"], extra["target"] = sig["e_lat"] + np.where(after, step["dlateral"], 0.0), \
                step["dlateral"]
        for key in ("altitude_response", "airspeed_response", "lateral_response"):
            sig.setdefault(key, np.full(t.size, np.nan))
    return AircraftView(t, sig, f.name, reason == "time limit", reason, end_t, frozenset(), None, extra)


def criterion_value(c: Criterion, view: AircraftView) -> tuple[float | None, str, bool]:
    """(value in SI or None, note, window complete) of one criterion for one aircraft.

    A run that ended early is scored on what it flew: the value covers the
    samples flown inside the criterion's window; the window is complete only
    when every segment of it (or the whole time) was flown to its end. A
    gate or step-response criterion whose window was not reached has no value.
    """
    if c.metric == "completed":
        return (1.0 if view.done else 0.0), "", True
    samples = _samples(view.t, view.signals, c, view.done, view.at_gate, view.extra)
    if c.signal not in samples.signals and c.metric != "gate_abs":
        return None, f"signal {c.signal} not recorded", True
    if view.done:
        value = METRICS[c.metric](samples, c.signal)
        return value, "" if value is not None else NO_VALUE.get(c.metric, "no samples in its window"), True
    ended = f"the flight ended at t = {view.end_t:.1f} s: {view.reason}"
    if c.metric == "gate_abs" or c.metric in STEP_METRICS or samples.t.size == 0:
        return None, f"not reached ({ended})", False
    value = METRICS[c.metric](samples, c.signal)
    if view.kind == FlightKind.PATH:
        missing = [s for s in c.segments if SEGMENTS.index(s) not in view.completed]
        if c.window == "after-failure" or not missing:
            return value, f"window not flown to its end ({ended})", False
        return value, f"value over what was flown; not reached: {', '.join(missing)} ({ended})", False
    return value, f"window not flown to its end ({ended})", False


def criterion_where(c: Criterion, view: AircraftView) -> dict | None:
    """When and where one aircraft reached its value of a criterion: the time
    of the sample that makes it (:data:`~rcam_bench.evaluation.metrics.PEAKS`)
    and, on the path, its segment and progress s; None for metrics of a
    whole window (rise and settling times, margins) or with no samples."""
    if c.metric not in PEAKS:
        return None
    samples = _samples(view.t, view.signals, c, view.done, view.at_gate, view.extra)
    if c.metric not in ("completed", "gate_abs") and c.signal not in samples.signals:
        return None
    k = PEAKS[c.metric](samples, c.signal)
    if k is None:
        return None
    out = {"t": float(samples.t[k])}
    if view.kind == FlightKind.PATH:
        seg = int(samples.signals["segment"][k])
        out.update(segment=SEGMENTS[seg] if 0 <= seg < len(SEGMENTS) else None, s=float(samples.signals["s"][k]))
    if c.signal in samples.signals and c.metric in ("max_abs", "max", "min", "rms", "gate_abs"):
        x = float(samples.signals[c.signal][k])
        out["signal_value"] = c.to_unit(x) if np.isfinite(x) else None
    return out


def _samples(t, sig, criterion: Criterion, completed: bool, at_gate, extra) -> Samples:
    mask = np.ones(t.size, dtype=bool)
    if criterion.segments != SEGMENTS:
        mask &= np.isin(sig["segment"], [SEGMENTS.index(s) for s in criterion.segments])
    if criterion.window == "before-failure":
        mask &= ~sig["failed"]
    elif criterion.window == "after-failure":
        mask &= sig["failed"]
    return Samples(t=t[mask], signals=_Masked(sig, mask), completed=completed, at_gate=at_gate, extra=extra)


class _Masked(Mapping):
    """An aircraft's signals over a criterion's samples, each cut out when a metric first reads it."""

    def __init__(self, signals: dict, mask: np.ndarray):
        self._signals, self._mask, self._cut = signals, mask, {}

    def __getitem__(self, name):
        if name not in self._cut:
            self._cut[name] = self._signals[name][self._mask]
        return self._cut[name]

    def __iter__(self):
        return (k for k, v in self._signals.items() if np.ndim(v) == 1)

    def __len__(self):
        return sum(1 for _ in self)


def _stable(view: AircraftView) -> bool:
    """Completed, and no oscillation growing over the last minute: the peak
    of the normalised deviations (e_lat and e_vert over 5 m, phi over 2 deg,
    dVA over 1 m/s) in the last 30 s must not exceed 1.2 times that of the
    30 s before (a response to the 5 m start offset decays)."""
    if view.reason != "time limit":
        return False
    t, sig = view.t, view.signals
    x = np.stack((sig["e_lat"] / 5.0, sig["e_vert"] / 5.0, sig["phi"] / (2 * P.DEG), sig["dVA"] / 1.0))
    amp = np.abs(x).max(axis=0)
    w1 = (t >= 60.0) & (t < 90.0)
    w2 = t >= 90.0
    if not w1.any() or not w2.any():
        return False
    p1, p2 = amp[w1].max(), amp[w2].max()
    return not (p2 > 1.2 * p1 and p2 > 0.01)


REGULATION_TIME = 60.0
"""The unperturbed margin aircraft must have both offsets below REGULATION_BAND by then. [s]"""
REGULATION_BAND = 1.0
"""[m]"""


def regulation(view: AircraftView) -> tuple[bool, str]:
    """Whether the unperturbed margin aircraft regulates: from REGULATION_TIME
    to the end, |e_lat| and |e_vert| stay below REGULATION_BAND (the 5 m
    start offsets brought in and kept in)."""
    late = view.t >= REGULATION_TIME
    if view.reason != "time limit" or not late.any():
        return False, f"the unperturbed margin aircraft did not complete its flight ({view.reason})"
    e_lat = float(np.abs(view.signals["e_lat"][late]).max())
    e_vert = float(np.abs(view.signals["e_vert"][late]).max())
    ok = e_lat < REGULATION_BAND and e_vert < REGULATION_BAND
    return ok, ("" if ok else
                f"the controller does not regulate the 5 m start offsets (after {REGULATION_TIME:g} s |e_lat| "
                f"reaches {e_lat:.2f} m and |e_vert| {e_vert:.2f} m, limit {REGULATION_BAND:g} m): a margin means "
                "something only for a loop that regulates")


def margins(views: dict, specs) -> dict:
    """Delay margin and per-group gain ranges from the margins flight
    (``views``: aircraft index -> :class:`AircraftView`)."""
    stable = {(s.extra["grid"], s.extra["value"]): _stable(views[i]) for i, s in enumerate(specs)}
    out = {}
    delays = sorted(v for g, v in stable if g == "delay")
    dm = None
    for d in delays:
        if not stable[("delay", d)]:
            break
        dm = d
    out["delay_margin"] = dm
    for group in S.LOOP_GROUPS:
        ks = sorted(v for g, v in stable if g == group)
        if not stable.get((group, 1.0), False):
            out[f"gain_low_{group}"] = out[f"gain_high_{group}"] = None
            continue
        lo = hi = 1.0
        for k in sorted((k for k in ks if k < 1.0), reverse=True):
            if not stable[(group, k)]:
                break
            lo = k
        for k in (k for k in ks if k > 1.0):
            if not stable[(group, k)]:
                break
            hi = k
        out[f"gain_low_{group}"], out[f"gain_high_{group}"] = lo, hi
    out["stable"] = {f"{g} {v:g}": bool(b) for (g, v), b in stable.items()}
    unperturbed = next(i for i, s in enumerate(specs) if s.extra["grid"] == "delay" and s.extra["value"] == 0.0)
    out["regulates"], out["regulation_note"] = regulation(views[unperturbed])
    return out


def clopper_pearson_lower(passed: int, n: int, confidence: float) -> float:
    """One-sided lower confidence bound on a fraction (Clopper-Pearson, exact),
    from scipy.stats.binomtest."""
    from scipy.stats import binomtest

    if n == 0:
        return 0.0
    return float(binomtest(passed, n, alternative="greater").proportion_ci(confidence_level=confidence,
                                                                          method="exact").low)


def aircraft_needed(limit: float, confidence: float, n: int) -> int | None:
    """The fewest aircraft whose bound (:func:`clopper_pearson_lower`), with none failing, reaches
    ``limit``, when ``n`` aircraft cannot (else None). With none failing the bound is
    (1 - confidence)^(1/N), which first reaches the limit at about ln(1 - confidence) / ln(limit)."""
    if not 0.0 < limit < 1.0 or clopper_pearson_lower(n, n, confidence) >= limit:
        return None
    guess = max(1, int(np.ceil(np.log1p(-confidence) / np.log(limit))))
    while guess > 1 and clopper_pearson_lower(guess - 1, guess - 1, confidence) >= limit:
        guess -= 1
    while clopper_pearson_lower(guess, guess, confidence) < limit:
        guess += 1
    return guess


def _worst_side(c: Criterion, values: np.ndarray, q: float) -> float:
    """The q-th percentile on the criterion's worst side (for a lower bound,
    the value that q % of the aircraft are above)."""
    return float(np.percentile(values, q if c.bound == "upper" else 100.0 - q))


def _members(crit: CriteriaSet) -> tuple[list[Criterion], dict[str, Criterion]]:
    """The population criteria and their member criteria, by id."""
    pops = [c for c in crit.criteria if c.metric == POPULATION]
    member_ids = list(dict.fromkeys(m.id for c in pops for m in crit.members(c)))
    return pops, {c.id: c for c in crit.criteria if c.id in member_ids}


def mc_aircraft(crit: CriteriaSet, entries) -> list[dict]:
    """Each Monte-Carlo aircraft's entry of results.json from ``entries``,
    (view or None, spec, why not flown): index, label, draws, end reason
    and time, each member criterion's value (in its unit), pass and note,
    and the verdict of each population. A campaign's chunks compute these
    where they fly; only these values travel, never the time histories."""
    pops, members = _members(crit)
    out = []
    for view, spec, why in entries:
        values, notes, passed = {}, {}, {}
        for cid, c in members.items():
            if view is None:
                v, note, complete = None, why or "not flown", False
            else:
                v, note, complete = criterion_value(c, view)
            v = c.to_unit(v)
            values[cid] = v
            passed[cid] = bool(c.passed(v) and complete)
            if note:
                notes[cid] = note
        verdict = {p.id: all(passed[m.id] for m in crit.members(p)) for p in pops}
        out.append({"index": spec.extra["mc_index"], "label": spec.label, "draws": spec.extra["draws"],
                    "end_reason": None if view is None else view.reason,
                    "end_time": None if view is None else view.end_t, "values": values,
                    "passed": passed, "verdict": verdict, "notes": notes})
    return out


def _worst_entry(c: Criterion, aircraft: list[dict]) -> dict | None:
    """The aircraft with the worst value of criterion ``c`` (the first in index order among equals)."""
    vals = [(a["values"][c.id], a) for a in aircraft if a["values"][c.id] is not None]
    if not vals:
        return None
    pick = max if c.bound == "upper" else min
    return pick(vals, key=lambda p: p[0])[1]


def _failed_members(crit: CriteriaSet, p: Criterion, entry: dict) -> list[str]:
    return [m.id for m in crit.members(p) if not entry["passed"][m.id]]


def mc_where(crit: CriteriaSet, aircraft: list[dict], view_of: dict) -> dict:
    """Where the aircraft of one batch (``view_of``: index -> view) that the
    population may quote reached their values: each member criterion's worst
    aircraft of the batch, and each population's first failing aircraft of
    the batch with the member it failed. Keys ("worst", criterion id) and
    ("first", population id); values {aircraft index: where}. The whole
    campaign's worst and first failing aircraft are among those of its
    chunks, so merging the chunks' dicts gives the same as one batch."""
    pops, members = _members(crit)
    out = {}
    for cid, c in members.items():
        a = _worst_entry(c, aircraft)
        if a is not None and view_of.get(a["index"]) is not None:
            out[("worst", cid)] = {a["index"]: criterion_where(c, view_of[a["index"]])}
    for p in pops:
        first = next((a for a in aircraft if not a["verdict"][p.id]), None)
        if first is not None and view_of.get(first["index"]) is not None:
            bad = _failed_members(crit, p, first)
            where = criterion_where(members[bad[0]], view_of[first["index"]])
            out[("first", p.id)] = {first["index"]: None if where is None else dict(where, criterion=bad[0])}
    return out


def _where_of(wheres: dict, key, index: int):
    return wheres.get(key, {}).get(index)


def population(crit: CriteriaSet, aircraft: list[dict], wheres: dict) -> tuple[list[dict], dict]:
    """The Monte-Carlo aircraft scored as a population.

    ``aircraft``: :func:`mc_aircraft`'s entries of the whole campaign in
    index order; ``wheres``: :func:`mc_where` of its batches, merged.
    Returns the records of the population criteria (mc.safety, mc.tracking)
    and the ``monte_carlo`` section of results.json: per aircraft its draws,
    values and verdicts; per criterion the fraction passed and its bound,
    the 50th, 95th and 99th percentiles and the worst value (on the
    criterion's worst side), with the worst aircraft and its draws.
    """
    pops, members = _members(crit)
    n = len(aircraft)
    per_criterion = {}
    for cid, c in members.items():
        arr = np.array([a["values"][cid] for a in aircraft if a["values"][cid] is not None], dtype=float)
        k = sum(a["passed"][cid] for a in aircraft)
        entry = {"unit": c.unit, "bound": c.bound, "limit": c.limit, "N": n, "passed": k,
                 "fraction": k / n if n else None, "no_value": n - arr.size}
        worst = _worst_entry(c, aircraft)
        if worst is not None:
            entry.update(p50=_worst_side(c, arr, 50), p95=_worst_side(c, arr, 95), p99=_worst_side(c, arr, 99),
                         worst=worst["values"][cid], worst_aircraft={"index": worst["index"], "label": worst["label"],
                                                                     "draws": worst["draws"]},
                         where=_where_of(wheres, ("worst", cid), worst["index"]))
        per_criterion[cid] = entry
    records, pop_section = [], {}
    for p in pops:
        k = sum(a["verdict"][p.id] for a in aircraft)
        bound = clopper_pearson_lower(k, n, p.confidence)
        failed = [a for a in aircraft if not a["verdict"][p.id]]
        first = failed[0] if failed else None
        why, where = "", None
        if first is not None:
            why = f"; first failing aircraft {first['label']} ({', '.join(_failed_members(crit, p, first))})"
            where = _where_of(wheres, ("first", p.id), first["index"])
        needed = aircraft_needed(p.limit, p.confidence, n)
        if needed is not None:  # a quick campaign of a few aircraft fails this record whatever they fly
            why += (f"; {n} aircraft cannot pass: with none failing the bound is "
                    f"{clopper_pearson_lower(n, n, p.confidence):.5f}, and {p.limit:g} needs {needed} aircraft or "
                    "more (--monte-carlo)")
        note = (f"N = {n}, {len(failed)} failed, fraction {k / n if n else 0:.4f}, one-sided "
                f"{p.confidence:.0%} Clopper-Pearson lower bound {bound:.5f}{why}")
        pop_section[p.id] = {"N": n, "passed": k, "failures": len(failed), "fraction": k / n if n else None,
                             "lower_bound": bound, "confidence": p.confidence, "limit": p.limit,
                             "members": [m.id for m in crit.members(p)],
                             "failed_aircraft": [a["index"] for a in failed]}
        records.append({
            "criterion": p.id, "scenario": Scenario.MONTE_CARLO, "value": bound, "limit": p.limit,
            "margin": p.margin(bound), "passed": p.passed(bound), "unit": p.unit, "bound": p.bound,
            "worst_aircraft": None if first is None else first["label"], "aircraft": n, "note": note,
            "per_aircraft": None, "graded": p.graded, "N": n, "failures": len(failed),
            "fraction": k / n if n else None, "where": where,
        })
    return records, {"N": n, "populations": pop_section, "criteria": per_criterion, "aircraft": aircraft}


def score(flights, crit: CriteriaSet, wanted, path, campaign=None) -> tuple[list[dict], dict | None]:
    """The records, one per criterion and scenario flown (the Monte-Carlo
    aircraft as a population), and the ``monte_carlo`` section.

    ``campaign``: the Monte-Carlo aircraft flown in chunks apart from
    ``flights`` (:class:`~rcam_bench.campaign.CampaignValues`: their
    entries and wheres), scored with those of ``flights`` as one population."""
    views: dict[str, list] = {}
    margin_values = None
    for f in flights:
        if f.record is None:
            why = (f.error or {}).get("message", "the controller could not be started")
            for s in f.specs:
                s.extra.setdefault("not_flown", f"not flown: {why}")
                views.setdefault(s.scenario, []).append((None, s))
            continue
        own = {i: f.view(i) for i in range(len(f.specs))}
        if f.name == FlightKind.MARGINS:
            margin_values = margins(own, f.specs)
        for i, s in enumerate(f.specs):
            views.setdefault(s.scenario, []).append((own[i], s))
    records = []
    for c in crit.criteria:
        for scen in c.scenarios:
            if scen not in wanted or scen == Scenario.MONTE_CARLO or c.metric == POPULATION:
                continue
            if scen == Scenario.MARGINS:
                records.append(_margin_record(c, margin_values))
                continue
            values, by_label = [], {}
            for view, spec in views.get(scen, []):
                if view is None:
                    values.append((None, spec.label, spec.extra.get("not_flown", "not flown"), False))
                else:
                    values.append((*_labelled(criterion_value(c, view), spec.label),))
                    by_label[spec.label] = view
            record = _record(c, scen, values)
            worst = by_label.get(record["worst_aircraft"])
            record["where"] = None if worst is None else criterion_where(c, worst)
            records.append(record)
    mc = None
    if Scenario.MONTE_CARLO in wanted:
        here = views.get(Scenario.MONTE_CARLO, [])
        aircraft = mc_aircraft(crit, [(v, s, s.extra.get("not_flown")) for v, s in here])
        wheres = mc_where(crit, aircraft, {s.extra["mc_index"]: v for v, s in here})
        if campaign is not None:
            aircraft, wheres = campaign.merged(aircraft, wheres)
        mc_records, mc = population(crit, aircraft, wheres)
        records += mc_records
    return records, mc


def _labelled(result, label):
    v, note, complete = result
    return v, label, note, complete


def value_difference(ra: dict, rb: dict) -> float:
    """How far two runs' records of one criterion differ: |a - b| relative to
    the larger value, or to the criterion's limit where the values are nearer
    zero than that (a gate error of 1e-8 m against a limit of metres is
    roundoff either way); 0 when both have no value, inf when one has none."""
    a, b = ra["value"], rb["value"]
    if a is None or b is None:
        return 0.0 if a == b else float("inf")
    limit = ra.get("limit")
    scale = max(abs(a), abs(b), abs(limit) if isinstance(limit, (int, float)) else 0.0, 1e-12)
    return abs(a - b) / scale


def _record(c: Criterion, scen: str, values) -> dict:
    """A scenario's record: the worst aircraft's value; passed only when every
    aircraft has a value within the limit over its complete window."""
    numeric = [(c.to_unit(v), lbl) for v, lbl, _, _ in values if v is not None]
    pick = max if c.bound == "upper" else min
    value, worst = pick(numeric, key=lambda p: p[0]) if numeric else (None, None)
    lacking = [(lbl, note) for v, lbl, note, complete in values if v is None or not complete]
    note = ""
    if lacking:
        lbl, why = lacking[0]
        worst = worst if value is not None and not any(v is None for v, *_ in values) else lbl
        note = f"{lbl}: {why}" + (f" (and {len(lacking) - 1} more aircraft)" if len(lacking) > 1 else "")
    passed = c.passed(value) and not lacking
    return {
        "criterion": c.id, "scenario": scen, "value": value, "limit": c.limit,
        "margin": c.margin(value), "passed": passed, "unit": c.unit, "bound": c.bound,
        "worst_aircraft": worst, "aircraft": len(values), "note": note,
        "per_aircraft": [c.to_unit(v) for v, *_ in values] if len(values) > 1 else None, "graded": c.graded,
    }


def _margin_record(c: Criterion, margin_values: dict | None) -> dict:
    v = None if margin_values is None else margin_values.get(c.signal)
    value = c.to_unit(v)
    note, passed, margin = "", c.passed(value), c.margin(value)
    edges = (S.DELAY_GRID[-1], S.GAIN_GRID[0], S.GAIN_GRID[-1])
    if margin_values is None:
        note, passed = "the margins flight did not fly", False
    elif not margin_values["regulates"]:
        note, passed, margin = margin_values["regulation_note"], False, None
    elif v is None:
        note = "the unperturbed loop (k = 1, no extra delay) is not stable"
    elif any(abs(v - e) < 1e-12 for e in edges):
        note = "at the edge of the searched grid: the true margin is at least this"
    return {
        "criterion": c.id, "scenario": Scenario.MARGINS, "value": value, "limit": c.limit, "margin": margin,
        "passed": passed, "unit": c.unit, "bound": c.bound, "worst_aircraft": "margins flight", "aircraft": 1,
        "note": note, "per_aircraft": None, "graded": c.graded, "where": None,
    }
