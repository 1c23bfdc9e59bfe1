"""Hostile plugins flown in process and isolated: every failure is specific,
recorded, and keeps what was flown before it."""

from __future__ import annotations

import json
import time
import warnings

import numpy as np
import pytest

from rcam_bench.errors import ControllerError, ControllerTimeout, InvalidControllerOutput, PluginLoadError
from rcam_bench.evaluation.references import StraightLine
from rcam_bench.evaluation.simulator import fly
from rcam_bench.model.signals import OUTPUTS
from rcam_bench.model.trim import trim
from rcam_bench.plugins._child import MAX_PACKET
from rcam_bench.plugins.runner import InProcessRunner, IsolatedRunner, make_runner

MODES = [False, True]  # in process, isolated


@pytest.fixture(scope="module")
def point():
    return trim(np.full(2, 80.0), 0.0, mass=np.array([110000.0, 140000.0]))


def run(spec, point, isolate, t_final=3.0, params=None, **kw):
    runner = make_runner(spec, params, isolate=isolate, **kw)
    try:
        return fly(point, runner, t_final, references=StraightLine())
    finally:
        runner.close()


@pytest.mark.parametrize("isolate", MODES)
def test_raises_in_step_at_50_s_keeps_the_first_50_s(hostile, point, isolate):
    rec = run(hostile("raises"), point, isolate, t_final=52.0, params={"where": "step", "at": 50.0})
    assert isinstance(rec.error, ControllerError) and rec.error.phase == "step"
    assert "controller step raised ZeroDivisionError: boom in step at 50.0 at t = 50.00 s" in str(rec.error)
    assert "raises.py" in rec.error.detail  # the plugin's traceback
    assert rec.t[-1] == pytest.approx(50.0, abs=0.011)
    assert np.all(rec.end_index == len(rec.t) - 1)
    assert all(r.startswith("controller: controller step raised ZeroDivisionError") for r in rec.end_reason)
    assert np.isfinite(rec.states).all() and rec.outputs.shape[0] == len(rec.t)


@pytest.mark.parametrize("isolate", MODES)
def test_raises_in_reset(hostile, point, isolate):
    rec = run(hostile("raises"), point, isolate, params={"where": "reset"})
    assert rec.error.phase == "reset" and "controller reset raised ValueError: boom in reset" in str(rec.error)
    # Nothing flown: the one record is where the aircraft stood, the trim controls held (its zeros had
    # been scored: an airspeed of 0 m/s, every actuator on a limit), with the references there.
    assert len(rec.t) == 1 and rec.t[0] == 0.0 and np.all(rec.end_index == 0)
    np.testing.assert_array_equal(rec.states[0], np.vstack([point.state, point.controls]))
    np.testing.assert_array_equal(rec.commands[0], point.controls)
    np.testing.assert_array_equal(rec.increments[0], 0.0)
    np.testing.assert_allclose(rec.outputs[0, list(OUTPUTS).index("VA")], 80.0, rtol=1e-12)
    flown = run(hostile("benign"), point, isolate, t_final=0.05)
    np.testing.assert_array_equal(rec.references[0], flown.references[0])
    np.testing.assert_array_equal(rec.states[0], flown.states[0])


@pytest.mark.parametrize("isolate", MODES)
def test_raises_in_constructor(hostile, isolate):
    with pytest.raises(ControllerError, match="controller constructor 'Raises' raised RuntimeError: boom in the constructor"):
        make_runner(hostile("raises"), {"where": "construct"}, isolate=isolate)


@pytest.mark.parametrize("isolate", MODES)
@pytest.mark.parametrize("stem, message", [
    ("syntax_error", "syntax error in controller file"),
    ("two_classes", "defines 2 controller classes (Alpha, Beta)"),
    ("no_class", "no controller class in"),
])
def test_load_failures_in_both_modes(hostile, isolate, stem, message):
    with pytest.raises(PluginLoadError, match=message.replace("(", r"\(").replace(")", r"\)")):
        make_runner(hostile(stem), isolate=isolate)


@pytest.mark.parametrize("isolate", MODES)
@pytest.mark.parametrize("kind, message", [
    ("shape", r"step returned an array of shape \(2, 5\) at t = 1.00 s; expected shape \(5, 2\): rows dA, dT, dR, TH1, TH2"),
    ("dtype", r"step returned an array of dtype int64 at t = 1.00 s; expected a floating-point dtype"),
    # Refused before any conversion: numpy's ComplexWarning (made an error here) is never raised.
    ("complex", r"step returned an array of dtype complex128 at t = 1.00 s; expected a floating-point dtype"),
    ("list", r"step returned a list at t = 1.00 s; expected a float array of shape \(5, 2\)"),
    ("none", r"step returned None at t = 1.00 s; expected a float array of shape \(5, 2\)"),
    ("masked", r"step returned a masked array with 1 masked value\(s\) at t = 1.00 s; expected a float array"),
])
def test_malformed_output_ends_the_run_with_a_specific_message(hostile, point, isolate, kind, message):
    with warnings.catch_warnings():
        warnings.simplefilter("error", np.exceptions.ComplexWarning)
        rec = run(hostile("bad_output"), point, isolate, params={"kind": kind, "at": 1.0})
    assert isinstance(rec.error, InvalidControllerOutput)
    import re

    assert re.search(message, str(rec.error)), str(rec.error)
    assert rec.t[-1] == pytest.approx(1.0, abs=0.011)  # the first second is kept


@pytest.mark.parametrize("isolate", MODES)
@pytest.mark.parametrize("kind", ["nan", "inf"])
def test_non_finite_output_ends_only_that_aircraft(hostile, point, isolate, kind):
    rec = run(hostile("bad_output"), point, isolate, params={"kind": kind, "at": 1.0, "aircraft": 1})
    assert rec.error is None
    assert rec.end_reason[1] == "controller: step returned non-finite increments (dT) at t = 1.00 s"
    assert rec.end_reason[0] == "time limit"
    assert rec.time(1)[-1] == pytest.approx(0.99, abs=0.011)
    assert rec.time(0)[-1] == pytest.approx(3.0)
    assert np.isfinite(rec.states).all()


@pytest.mark.parametrize("isolate", MODES)
def test_hung_step_is_ended_by_the_step_limit(hostile, point, isolate):
    start = time.perf_counter()
    rec = run(hostile("sleeps"), point, isolate, params={"at": 0.5}, step_timeout=0.5)
    assert time.perf_counter() - start < 30
    assert isinstance(rec.error, ControllerTimeout)
    assert "controller step exceeded its time limit of 0.5 s at t = 0.50 s" in str(rec.error)
    assert rec.t[-1] == pytest.approx(0.5, abs=0.011)


class _Holds:
    """Holds the trim (zero increments) at 50 Hz; a test's subclass adds what its step does first."""

    sample_time = 0.02

    def reset(self, n, info):
        self.n = n

    def step(self, t, m, r):
        return np.zeros((5, self.n))


def _timed_out(point, controller, text, wall, **limits):
    """``controller`` flown 1 s in process under ``limits``: it ends in the ControllerTimeout that says
    ``text``, within ``wall`` seconds, and leaves no timer running."""
    import signal

    start = time.perf_counter()
    rec = fly(point, InProcessRunner.for_object(controller, **limits), 1.0, references=StraightLine())
    assert time.perf_counter() - start < wall
    assert isinstance(rec.error, ControllerTimeout) and text in str(rec.error), rec.error
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    return rec


class _SlowReferences(StraightLine):
    """A straight line whose every sample takes ``pause`` seconds: the plant's side of the loop, between steps."""

    def __init__(self, pause):
        super().__init__()
        self.pause = pause

    def __call__(self, t, outputs):
        time.sleep(self.pause)
        return super().__call__(t, outputs)


def test_a_step_limit_running_out_between_steps_ends_nothing_and_the_user_s_alarm_is_restored(point):
    """Over a flight the step limit's handler stays installed and a step that returned leaves its timer
    running (one system call a step): the timer then fires between steps, into the simulator's own
    work, and must end nothing. After the flight the caller's SIGALRM handler is back and no timer runs."""
    import signal

    def users(signum, frame):
        raise AssertionError("the user's handler ran")

    previous = signal.signal(signal.SIGALRM, users)
    try:
        runner = InProcessRunner.for_object(_Holds(), step_timeout=0.1)
        start = time.perf_counter()
        rec = fly(point, runner, 0.08, references=_SlowReferences(0.15))  # 5 samples, each 50 ms past the limit
        assert time.perf_counter() - start > 0.6
        assert rec.error is None and rec.end_reason == ["time limit"] * 2
        assert rec.t[-1] == pytest.approx(0.08)
        assert signal.getsignal(signal.SIGALRM) is users
        assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
        # Alone (no flight), a call installs the handler and restores the user's after it.
        runner.reset(1, None)
        runner.step(0.0, np.zeros((15, 1)), np.zeros((10, 1)))
        assert signal.getsignal(signal.SIGALRM) is users and signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    finally:
        signal.signal(signal.SIGALRM, previous)


def test_an_alarm_before_a_step_s_deadline_ends_nothing_and_a_late_step_still_times_out(point):
    """A SIGALRM that reaches a step before its deadline (the previous step's timer, fired as this one
    armed) is not this step's timeout: the step runs on under its own timer. A later step that hangs
    is still ended at its limit."""
    import signal

    class Early(_Holds):
        def step(self, t, m, r):
            if t < 0.05:
                signal.raise_signal(signal.SIGALRM)  # within the call, long before its 0.5 s
            elif t >= 0.1:
                time.sleep(3.0)
            return super().step(t, m, r)

    _timed_out(point, Early(), "controller step exceeded its time limit of 0.5 s at t = 0.10 s", 2.5, step_timeout=0.5)


def test_a_reset_that_flies_the_model_itself_is_still_ended_at_its_limit(point):
    """A controller may fly the model in its reset (``rcam_bench.simulate``, a flight of its own with no
    limits): that inner flight must not take over the SIGALRM handler that times the reset."""
    from rcam_bench.evaluation.simulator import simulate

    class Tuning(_Holds):
        def reset(self, n, info):
            super().reset(n, info)
            tune = trim(np.full(64, 80.0), 0.0)
            # About 2 s here, against 0.3 s allowed. The compiled plant runs about a second of work a call,
            # which no signal interrupts: the timeout is raised when such a call returns.
            simulate(tune.state, tune.controls, tune.aircraft, 400.0)

    _timed_out(point, Tuning(), "controller reset exceeded its time limit of 0.3 s", 30, reset_timeout=0.3)


def test_a_step_that_catches_its_own_timeout_still_times_out(point):
    """The timeout is the runner's verdict, not an exception the controller may take: a step that
    catches it (a bare except around its work) still ends the flight at its limit."""

    class Swallows(_Holds):
        def step(self, t, m, r):
            if t >= 0.1:
                try:
                    time.sleep(3.0)
                except BaseException:  # noqa: BLE001 - what the test is about
                    pass
            return super().step(t, m, r)

    rec = _timed_out(point, Swallows(), "controller step exceeded its time limit of 0.5 s at t = 0.10 s", 2.5,
                     step_timeout=0.5)
    assert rec.t[-1] == pytest.approx(0.1, abs=0.011)


def test_whole_run_limit(hostile, point):
    runner = InProcessRunner.load(hostile("sleeps"), {"at": 0.2}, step_timeout=None, run_timeout=0.3)
    rec = fly(point, runner, 2.0)
    assert isinstance(rec.error, ControllerTimeout)
    assert "controller step exceeded the whole-run limit of 0.3 s of controller time at t = 0.20 s" in str(rec.error)


def test_tampering_plugin_changes_nothing_when_isolated(hostile, point):
    benign = run(hostile("benign"), point, isolate=False, t_final=5.0)
    isolated = run(hostile("tamper"), point, isolate=True, t_final=5.0)
    np.testing.assert_array_equal(isolated.states, benign.states)
    np.testing.assert_array_equal(isolated.outputs, benign.outputs)
    np.testing.assert_array_equal(isolated.increments, benign.increments)
    assert isolated.error is None
    # In process the same plugin does change the flight (which is why
    # --isolate exists); undo its patches afterwards.
    import sys

    try:
        inproc = run(hostile("tamper"), point, isolate=False, t_final=5.0)
        assert not np.array_equal(inproc.states, benign.states)
    finally:
        for name, mod in list(sys.modules.items()):
            if name.startswith("rcam_bench_plugin_") and hasattr(mod, "restore"):
                mod.restore()
    again = run(hostile("benign"), point, isolate=False, t_final=5.0)
    np.testing.assert_array_equal(again.states, benign.states)


def test_isolated_parent_never_imports_the_plugin(hostile, point):
    import sys

    before = {k for k in sys.modules if k.startswith("rcam_bench_plugin_")}
    runner = IsolatedRunner(hostile("benign"))
    try:
        assert runner.identity.name == "benign" and len(runner.identity.sha256) == 64
        assert {k for k in sys.modules if k.startswith("rcam_bench_plugin_")} == before
    finally:
        runner.close()


def test_measurements_are_read_only(point):
    seen = {}

    class Writer:
        def reset(self, n, info):
            self.n = n

        def step(self, t, m, r):
            try:
                m.array[0, 0] = 1.0
            except ValueError as exc:
                seen["error"] = str(exc)
            return np.zeros((5, self.n))

    rec = fly(point, Writer(), 0.1)
    assert "read-only" in seen["error"] and rec.error is None


@pytest.mark.parametrize("isolate", MODES)
def test_reset_has_its_own_limit_for_controllers_that_design_themselves(tmp_path, point, isolate):
    plugin = tmp_path / "designs_at_reset.py"
    plugin.write_text("import time\nimport numpy as np\nclass DesignsAtReset:\n"
                      "    def reset(self, n, info):\n        time.sleep(0.6)\n        self.n = n\n"
                      "    def step(self, t, m, r):\n        return np.zeros((5, self.n))\n")
    # A reset longer than the step limit is allowed up to the reset limit ...
    rec = run(str(plugin), point, isolate, t_final=0.5, step_timeout=0.3, reset_timeout=5.0)
    assert rec.error is None and rec.t[-1] == pytest.approx(0.5)
    # ... and ended beyond it.
    rec = run(str(plugin), point, isolate, t_final=0.5, step_timeout=5.0, reset_timeout=0.3)
    assert isinstance(rec.error, ControllerTimeout)
    assert "controller reset exceeded its time limit of 0.3 s" in str(rec.error)


def test_an_isolated_controller_gets_the_flight_plans_of_thousands_of_aircraft(hostile):
    """The plans of 4000 aircraft exceed a socket packet (they made the reset
    fail with EMSGSIZE): they travel in the sealed memfd instead."""
    n = 4000
    many = trim(80.0, 0.0).take(np.zeros(n, dtype=int))
    refs = StraightLine(VA_ref=np.linspace(79.0, 81.0, n))  # a plan of its own for each
    refs.reset(many)
    assert len(json.dumps(refs.flight_plan(n).to_dict())) > MAX_PACKET
    runner = make_runner(hostile("benign"), isolate=True)
    try:
        rec = fly(many, runner, 0.1, references=refs)
    finally:
        runner.close()
    assert rec.error is None
    assert rec.end_reason == ["time limit"] * n


def test_an_isolated_run_removes_the_private_folders_its_killed_predecessors_left(tmp_path, monkeypatch, hostile):
    """A SIGKILLed scorer cannot remove its controller's private folder: the next isolated run removes those
    of scorers no longer running, a day old, and nothing else (a live scorer's, a recent one, a symlink)."""
    import os
    import subprocess
    import sys
    import tempfile

    from rcam_bench.plugins.runner import PRIVATE_PREFIX, STALE_AFTER

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()  # its pid now names no process
    old = time.time() - 2 * STALE_AFTER
    folders = {}
    for name, pid, age in (("stale", gone.pid, old), ("recent", gone.pid, time.time()), ("alive", os.getpid(), old)):
        folders[name] = tmp_path / f"{PRIVATE_PREFIX}{pid}-{name}"
        folders[name].mkdir()
        (folders[name] / "left.txt").write_text("from a killed run")
        os.utime(folders[name], (age, age))
    outside = tmp_path / "precious"
    outside.mkdir()
    (outside / "keep.txt").write_text("not rcam-bench's")
    link = tmp_path / f"{PRIVATE_PREFIX}{gone.pid}-link"
    link.symlink_to(outside, target_is_directory=True)
    os.utime(link, (old, old), follow_symlinks=False)
    runner = IsolatedRunner(str(hostile("benign")))
    try:
        assert os.path.basename(runner._private).startswith(f"{PRIVATE_PREFIX}{os.getpid()}-")
    finally:
        runner.close()
    assert not folders["stale"].exists()
    assert folders["recent"].exists() and folders["alive"].exists()
    assert link.is_symlink() and (outside / "keep.txt").read_text() == "not rcam-bench's"
    assert not os.path.exists(runner._private)  # its own folder goes when it closes


def test_what_a_controller_says_of_itself_is_recorded_alike_in_process_and_isolated(tmp_path):
    """A 3 MB name was 3 MB of results.json in process, and under --isolate too
    large a message for the child to send (the run ended INCOMPLETE): the
    identity of a run must not depend on its isolation. Both now keep at most
    200 characters of the name, 100 of the version, 2 000 of the doc, and the
    text of a str, int or float only."""
    from rcam_bench.plugins.loader import DOC_CHARS, NAME_CHARS

    path = tmp_path / "talkative.py"
    path.write_text('"""' + "Says much. " * 1000 + '"""\nimport numpy as np\n\n\nclass Talkative:\n'
                    '    name = "x\\x1b[2J" * 1_000_000\n    version = {"major": 1}\n'
                    '    def reset(self, n, info):\n        self.n = n\n'
                    '    def step(self, t, m, r):\n        return np.zeros((5, self.n))\n')
    seen = {}
    for isolate in (False, True):
        runner = make_runner(str(path), isolate=isolate)
        try:
            seen[isolate] = runner.identity.to_dict()
        finally:
            runner.close()
    mine, boxed = seen[False], seen[True]
    assert {k: mine[k] for k in ("name", "version", "doc")} == {k: boxed[k] for k in ("name", "version", "doc")}
    assert len(mine["name"]) == NAME_CHARS and set(mine["name"]) == {"x", "?", "[", "2", "J"}  # no escape kept
    assert mine["version"] == "" and len(mine["doc"]) == DOC_CHARS


WRITES_ITS_FLIGHT_PLAN = """
import numpy as np

class WritesItsPlan:
    def reset(self, n, info):
        self.n = n
        plan = info.flight_plan[0]
        plan._table.columns[4] += 50.0  # every segment 50 m higher, in the table the references are read from
        object.__setattr__(plan.segments[-1], "radius", 1.0)
        info.trim_controls[:] = 0.0

    def step(self, t, m, r):
        return np.zeros((5, self.n))
"""


@pytest.mark.parametrize("isolate", MODES)
def test_what_a_controller_writes_into_its_reset_info_reaches_neither_the_flight_nor_the_score(tmp_path, point,
                                                                                               isolate):
    """In process as isolated, the flight plan and trim a controller is told are its own copies: a controller that
    raised the path by 50 m in them had been scored against the raised path in process only."""
    from rcam_bench.evaluation.path import ApproachPath, PathReferences

    writer, benign = tmp_path / "writes_its_plan.py", tmp_path / "holds_trim.py"
    writer.write_text(WRITES_ITS_FLIGHT_PLAN)
    benign.write_text("import numpy as np\n\nclass HoldsTrim:\n    def reset(self, n, info):\n        self.n = n\n\n"
                      "    def step(self, t, m, r):\n        return np.zeros((5, self.n))\n")
    recs = []
    for spec in (writer, benign):
        path = ApproachPath()
        before = path.plan._table.columns.copy()
        runner = make_runner(str(spec), isolate=isolate)
        try:
            recs.append(fly(point, runner, 2.0, references=PathReferences(path)))
        finally:
            runner.close()
        np.testing.assert_array_equal(path.plan._table.columns, before)
    wrote, held = recs
    assert wrote.error is None and held.error is None
    np.testing.assert_array_equal(wrote.references, held.references)
    np.testing.assert_array_equal(wrote.states, held.states)
