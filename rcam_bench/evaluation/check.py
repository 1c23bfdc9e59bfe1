"""``rcam-bench check``: fly a controller briefly and list every contract violation.

Like Gymnasium's environment checker, it is explicit and thorough: it loads
the plugin, flies three different aircraft for a short calm flight, then
replays the flight's inputs to fresh instances to see whether one aircraft's
inputs leak into another's increments, and times every call.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from rcam_bench.controller import EVALUATION_VERSION, INCREMENTS, MEASUREMENTS, REFERENCES, Channels, ControllerInfo
from rcam_bench.errors import ControllerError, PluginLoadError, RcamBenchError
from rcam_bench.evaluation.references import StraightLine
from rcam_bench.evaluation.simulator import fly, sample_time_problem
from rcam_bench.flightplan import BatchPlan
from rcam_bench.model.plant import PLANT_DT
from rcam_bench.model.signals import OUTPUTS
from rcam_bench.model.trim import trim
from rcam_bench.plugins.loader import load_controller
from rcam_bench.plugins.runner import STEP_TIMEOUT, InProcessRunner, IsolatedRunner, validate_increments


@dataclass
class CheckReport:
    """What the checker found: ``problems`` (contract violations) and ``notes``."""

    spec: str
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    identity: dict | None = None
    step_times: np.ndarray | None = None

    @property
    def passed(self) -> bool:
        return not self.problems

    def lines(self) -> list[str]:
        out = [f"rcam-bench check {self.spec}"]
        if self.identity:
            out.append(f"  controller {self.identity['name']!r} version {self.identity['version']}, "
                       f"sample time {self.identity['sample_time']} s, source sha256 {self.identity['sha256']}")
        out += [f"  PROBLEM: {p}" for p in self.problems]
        out += [f"  note: {m}" for m in self.notes]
        out.append("  result: " + ("passed: no contract violations found" if self.passed
                                   else f"failed: {len(self.problems)} problem(s)"))
        return out


def check_controller(spec: str, params: dict | None = None, isolate: bool = False, duration: float = 10.0,
                     step_timeout: float = STEP_TIMEOUT) -> CheckReport:
    """Check the controller named by ``spec``; never raises for the plugin's faults."""
    report = CheckReport(spec)
    try:
        runner = IsolatedRunner(spec, params, step_timeout=step_timeout) if isolate else \
            InProcessRunner.load(spec, params, step_timeout=step_timeout)
    except (PluginLoadError, ControllerError) as exc:
        report.problems.append(str(exc))
        return report
    ident = runner.identity
    report.identity = ident.to_dict()
    ts = ident.sample_time
    problem = sample_time_problem(ts, PLANT_DT)
    if problem:
        report.problems.append(problem)
        runner.close()
        return report
    if ident.version is None:
        report.notes.append("no version attribute: results will record the source file's SHA-256 only")

    # 1. A short calm flight of three different aircraft.
    point = trim(80.0, 0.0, mass=np.array([100000.0, 120000.0, 150000.0]), xcg=np.array([0.15, 0.23, 0.31]))
    times = []
    timed = _Timed(runner, times)
    try:
        record = fly(point, timed, duration, references=StraightLine())
    except RcamBenchError as exc:
        report.problems.append(str(exc))
        runner.close()
        return report
    runner.close()
    if record.error is not None:
        report.problems.append(str(record.error))
        if record.error.detail:
            report.notes.append("plugin traceback:\n" + record.error.detail)
    for i, reason in enumerate(record.end_reason):
        if reason.startswith("controller: step returned non-finite"):
            report.problems.append(f"aircraft {i}: {reason.removeprefix('controller: ')}")
        elif reason.startswith("diverged"):
            report.notes.append(f"aircraft {i} {reason} in a calm {duration:g} s flight")
    report.step_times = np.array(times)
    if times:
        med, worst = float(np.median(times)), float(np.max(times))
        report.notes.append(f"time per step call: median {med * 1e3:.3f} ms, max {worst * 1e3:.3f} ms "
                            f"({len(times)} calls, n = 3)")
        if med > ts:
            report.problems.append(
                f"a step takes {med * 1e3:.1f} ms (median), longer than the {ts * 1e3:.0f} ms sample time"
            )
    if record.error is not None or isolate:
        if isolate:
            report.notes.append("batch-independence check skipped under --isolate (run without it to check)")
        return report

    # 2. Independence of the aircraft in a batch: replay aircraft 0's inputs
    # alone, and beside a changed aircraft 1; aircraft 0's increments must
    # not move.
    lines = StraightLine()
    lines.reset(point)
    leak = _independence(spec, params, record, point, ts, lines.flight_plan(point.n))
    if leak:
        report.problems.append(leak)
    return report


class _Timed:
    """A runner wrapper that times every step call."""

    def __init__(self, runner, times):
        self._runner, self._times = runner, times
        self.identity = runner.identity
        self.sample_time = runner.sample_time
        self.controller = getattr(runner, "controller", None)

    def reset(self, n, info):
        self._runner.reset(n, info)

    def step(self, t, m, r):
        start = time.perf_counter()
        try:
            return self._runner.step(t, m, r)
        finally:
            self._times.append(time.perf_counter() - start)

    def close(self):
        pass


def _independence(spec, params, record, point, ts, plan) -> str | None:
    every = max(int(round(ts / record.dt)), 1)
    idx = np.arange(0, min(len(record.t), record.end_index.min() + 1), every)
    if idx.size < 3:
        return None
    rows = [OUTPUTS.index(k) for k in MEASUREMENTS]
    meas = record.outputs[idx][:, rows]           # (k, 15, 3)
    refs = record.references[idx]                 # (k, 10, 3)
    rng = np.random.default_rng(0)
    outs = []
    for n, cols, perturb in ((1, [0], False), (2, [0, 1], True)):
        try:
            controller, _ = load_controller(spec, params)
            info = ControllerInfo(n=n, sample_time=ts, trim_controls=point.controls[:, cols],
                                  evaluation_version=EVALUATION_VERSION,
                                  flight_plan=BatchPlan([plan[c] for c in cols]))
            controller.reset(n, info)
            got = []
            for k in range(idx.size):
                m = meas[k][:, cols].copy()
                r = refs[k][:, cols].copy()
                if perturb:
                    m[:, 1] += rng.normal(scale=0.05, size=m.shape[0]) * np.maximum(np.abs(m[:, 1]), 1.0)
                out = validate_increments(controller.step(float(record.t[idx[k]]), Channels(MEASUREMENTS, m),
                                                          Channels(REFERENCES, r)), n, float(record.t[idx[k]]))
                got.append(out[:, 0].copy())
            outs.append(np.array(got))
        except RcamBenchError as exc:
            return f"while checking batch independence: {exc}"
        except Exception as exc:
            return f"while checking batch independence the controller raised {type(exc).__name__}: {exc}"
    diff = np.abs(outs[0] - outs[1])
    if np.nanmax(diff) > 1e-9 * max(1.0, float(np.nanmax(np.abs(outs[0])))):
        k, row = np.unravel_index(np.nanargmax(diff), diff.shape)
        return (
            f"state shared between aircraft: aircraft 0's {INCREMENTS[row]} increment changed by {diff[k, row]:.3g} rad "
            f"at t = {record.t[idx[k]]:.2f} s when only aircraft 1's measurements changed (or when the batch size "
            "changed); every aircraft must be computed from its own inputs only"
        )
    return None
