"""Calling a controller: in this process, or isolated in its own.

Both runners offer the same three calls to the simulator:
``reset(n, info)``, ``step(t, measurements, references) -> increments``
(arrays in, a validated float64 array of shape (5, n) out) and ``close()``.
Every failure of the plugin arrives as a :class:`ControllerError` that
says what happened, when, and carries the plugin's traceback.

Isolation (``IsolatedRunner``): the controller lives in a spawned (not
forked) process that imports the plugin; this process never does. Arrays
travel through shared memory, a pipe carries the calls. A call that
exceeds the per-step limit, or a run whose controller time exceeds the
whole-run limit, kills the child.

In process (``InProcessRunner``): the per-step limit is enforced with
SIGALRM when running on the main thread (on other threads there is none).
"""

from __future__ import annotations

import multiprocessing
import signal
import threading
import time
import traceback
from multiprocessing import shared_memory

import numpy as np

from rcam_bench.controller import DEFAULT_SAMPLE_TIME, INCREMENTS, MEASUREMENTS, REFERENCES, Channels, ControllerInfo
from rcam_bench.errors import ControllerError, ControllerTimeout, InvalidControllerOutput, PluginLoadError
from rcam_bench.plugins.loader import ControllerIdentity, _plugin_traceback, load_controller

STEP_TIMEOUT = 2.0
"""Default limit on one controller step. [s]"""
RESET_TIMEOUT = 60.0
"""Default limit on one controller reset, which may design the controller
(trim, linearise, solve Riccati equations). [s]"""
RUN_TIMEOUT = 1800.0
"""Default limit on the controller's total time in a run. [s]"""


def validate_increments(value, n: int, t: float) -> np.ndarray:
    """The increments as float64 (5, n), or :class:`InvalidControllerOutput`.

    Non-finite values pass: they end only the aircraft concerned, which is
    the simulator's business.
    """
    expected = f"a float array of shape (5, {n}): rows {', '.join(INCREMENTS)}, one column per aircraft"
    if value is None:
        raise InvalidControllerOutput(f"step returned None at t = {t:.2f} s; expected {expected}", "step", t)
    if not isinstance(value, np.ndarray):
        kind = type(value).__name__
        raise InvalidControllerOutput(
            f"step returned a {kind} at t = {t:.2f} s; expected {expected} (convert with np.asarray(x, dtype=float))",
            "step", t,
        )
    if value.shape != (len(INCREMENTS), n):
        raise InvalidControllerOutput(
            f"step returned an array of shape {value.shape} at t = {t:.2f} s; expected shape (5, {n}): "
            f"rows {', '.join(INCREMENTS)}, one column per aircraft",
            "step", t,
        )
    if not np.issubdtype(value.dtype, np.floating):
        raise InvalidControllerOutput(
            f"step returned an array of dtype {value.dtype} at t = {t:.2f} s; expected a floating-point dtype "
            "(float64), increments in radians",
            "step", t,
        )
    return np.asarray(value, dtype=np.float64)


class _Alarm:
    """SIGALRM-based time limit for a call on the main thread."""

    def __init__(self, seconds: float | None, what: str, t: float | None, limit_text: str):
        self.seconds, self.what, self.t, self.limit_text = seconds, what, t, limit_text
        self.armed = bool(seconds) and threading.current_thread() is threading.main_thread()

    def _fire(self, signum, frame):
        raise ControllerTimeout(
            f"controller {self.what} exceeded {self.limit_text}"
            + (f" at t = {self.t:.2f} s" if self.t is not None else ""),
            self.what, self.t,
        )

    def __enter__(self):
        if self.armed:
            self._old = signal.signal(signal.SIGALRM, self._fire)
            signal.setitimer(signal.ITIMER_REAL, self.seconds)
        return self

    def __exit__(self, *exc):
        if self.armed:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            signal.signal(signal.SIGALRM, self._old)
        return False


class _Budget:
    """The time limits of a runner and the controller time it has spent."""

    def __init__(self, step_timeout: float | None, run_timeout: float | None, reset_timeout: float | None):
        self.step_timeout = step_timeout
        self.reset_timeout = reset_timeout
        self.run_timeout = run_timeout
        self.elapsed = 0.0
        self.calls = 0
        self.n = 0

    def call_limit(self, what: str) -> float | None:
        """The limit on one call of ``what`` ("reset" or "step"). [s]"""
        return self.reset_timeout if what == "reset" else self.step_timeout


class InProcessRunner(_Budget):
    """Runs a controller object in this process."""

    def __init__(self, controller, identity: ControllerIdentity, step_timeout: float | None = STEP_TIMEOUT,
                 run_timeout: float | None = RUN_TIMEOUT, reset_timeout: float | None = RESET_TIMEOUT):
        super().__init__(step_timeout, run_timeout, reset_timeout)
        self.controller = controller
        self.identity = identity

    @classmethod
    def for_object(cls, controller, **kw) -> InProcessRunner:
        """A runner for a controller object built by the caller (no plugin file)."""
        version = getattr(controller, "version", None)
        ident = ControllerIdentity(
            spec="<object>", name=str(getattr(controller, "name", type(controller).__name__)),
            version=None if version is None else str(version), source=None, sha256=None,
            qualname=f"{type(controller).__module__}:{type(controller).__qualname__}",
            sample_time=float(getattr(controller, "sample_time", DEFAULT_SAMPLE_TIME)),
        )
        return cls(controller, ident, **kw)

    @classmethod
    def load(cls, spec: str, params: dict | None = None, **kw) -> InProcessRunner:
        controller, identity = load_controller(spec, params)
        return cls(controller, identity, **kw)

    @property
    def sample_time(self) -> float:
        return self.identity.sample_time

    def _call(self, what, t, func, *args):
        limit = self.call_limit(what)
        limit_text = f"its time limit of {limit:g} s" if limit else ""
        if self.run_timeout is not None:
            left = self.run_timeout - self.elapsed
            whole = f"the whole-run limit of {self.run_timeout:g} s of controller time"
            if left <= 0:
                raise ControllerTimeout(f"controller {what} exceeded {whole}", what, t)
            if not limit or left < limit:
                limit, limit_text = left, whole
        start = time.perf_counter()
        try:
            with _Alarm(limit, what, t, limit_text):
                return func(*args)
        except ControllerError:
            raise
        except Exception as exc:
            when = f" at t = {t:.2f} s" if t is not None else ""
            raise ControllerError(
                f"controller {what} raised {type(exc).__name__}: {exc}{when}", what, t, _plugin_traceback(exc)
            ) from None
        finally:
            self.elapsed += time.perf_counter() - start
            self.calls += 1

    def reset(self, n: int, info: ControllerInfo) -> None:
        self.n = n
        self._call("reset", None, self.controller.reset, n, info)

    def step(self, t: float, measurements: np.ndarray, references: np.ndarray) -> np.ndarray:
        m = Channels(MEASUREMENTS, measurements)
        r = Channels(REFERENCES, references)
        out = self._call("step", t, self.controller.step, t, m, r)
        return validate_increments(out, self.n, t)

    def close(self) -> None:
        pass


# --- isolation ---------------------------------------------------------------

def _child_main(conn, spec, params):
    """The isolated process: load the plugin, then serve reset/step calls."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        controller, identity = load_controller(spec, params)
    except (PluginLoadError, ControllerError) as exc:
        conn.send(("error", type(exc).__name__, str(exc), getattr(exc, "detail", ""), getattr(exc, "phase", "load")))
        return
    except BaseException as exc:  # anything else the import did
        conn.send(("error", "PluginLoadError", f"loading the controller failed: {type(exc).__name__}: {exc}",
                   traceback.format_exc(), "load"))
        return
    conn.send(("identity", identity.to_dict()))
    blocks = []
    n = 0
    meas = refs = out = None
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        kind = msg[0]
        try:
            if kind == "reset":
                _, names, n, info_fields = msg
                blocks = [shared_memory.SharedMemory(name=nm) for nm in names]
                meas = np.ndarray((len(MEASUREMENTS), n), dtype=np.float64, buffer=blocks[0].buf)
                refs = np.ndarray((len(REFERENCES), n), dtype=np.float64, buffer=blocks[1].buf)
                out = np.ndarray((len(INCREMENTS), n), dtype=np.float64, buffer=blocks[2].buf)
                info = ControllerInfo(**info_fields)
                controller.reset(n, info)
                conn.send(("ok",))
            elif kind == "step":
                t = msg[1]
                result = controller.step(t, Channels(MEASUREMENTS, meas), Channels(REFERENCES, refs))
                try:
                    out[:] = validate_increments(result, n, t)
                except InvalidControllerOutput as exc:
                    conn.send(("invalid", str(exc)))
                    continue
                conn.send(("ok",))
            elif kind == "close":
                for b in blocks:
                    b.close()
                conn.send(("ok",))
                return
        except BaseException as exc:
            phase = "reset" if kind == "reset" else "step"
            when = f" at t = {msg[1]:.2f} s" if kind == "step" else ""
            conn.send(("error", "ControllerError", f"controller {phase} raised {type(exc).__name__}: {exc}{when}",
                       _plugin_traceback(exc), phase))


class IsolatedRunner(_Budget):
    """Runs the controller named by ``spec`` in a spawned process.

    This process never imports the plugin: the child finds the class,
    builds it and reports its identity; only arrays and short messages come
    back.
    """

    def __init__(self, spec: str, params: dict | None = None, step_timeout: float | None = STEP_TIMEOUT,
                 run_timeout: float | None = RUN_TIMEOUT, start_timeout: float = 60.0,
                 reset_timeout: float | None = RESET_TIMEOUT):
        super().__init__(step_timeout, run_timeout, reset_timeout)
        self._blocks: list[shared_memory.SharedMemory] = []
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_child_main, args=(child, spec, dict(params or {})), daemon=True,
                                 name="rcam-bench-controller")
        self._proc.start()
        child.close()
        reply = self._receive(start_timeout, "load", None)
        self.identity = ControllerIdentity(**reply[1])

    @property
    def sample_time(self) -> float:
        return self.identity.sample_time

    def _kill(self):
        if self._proc.is_alive():
            self._proc.kill()
        self._proc.join(timeout=5)

    def _receive(self, timeout, what, t):
        start = time.perf_counter()
        limit = timeout
        if what != "load" and self.run_timeout is not None:
            left = self.run_timeout - self.elapsed
            limit = min(limit, left) if limit else left
        ready = self._conn.poll(limit)
        self.elapsed += time.perf_counter() - start if what != "load" else 0.0
        self.calls += 1
        if not ready:
            self._kill()
            whole = self.run_timeout is not None and self.elapsed >= self.run_timeout - 1e-6
            limit_text = (f"the whole-run limit of {self.run_timeout:g} s of controller time" if whole
                          else f"its time limit of {timeout:g} s")
            raise ControllerTimeout(
                f"controller {what} exceeded {limit_text}" + (f" at t = {t:.2f} s" if t is not None else "")
                + " (isolated process killed)",
                what, t,
            )
        try:
            reply = self._conn.recv()
        except (EOFError, OSError):
            self._kill()
            code = self._proc.exitcode
            raise ControllerError(
                f"the isolated controller process died during {what} (exit code {code})"
                + (f" at t = {t:.2f} s" if t is not None else ""), what, t,
            ) from None
        if reply[0] == "error":
            _, kind, message, detail, phase = reply
            self._kill()
            if kind == "PluginLoadError":
                raise PluginLoadError(message)
            raise ControllerError(message, phase, t, detail)
        if reply[0] == "invalid":
            raise InvalidControllerOutput(reply[1], "step", t)
        return reply

    def reset(self, n: int, info: ControllerInfo) -> None:
        self.n = n
        self._free()
        sizes = (len(MEASUREMENTS), len(REFERENCES), len(INCREMENTS))
        self._blocks = [shared_memory.SharedMemory(create=True, size=8 * k * n) for k in sizes]
        self._meas = np.ndarray((sizes[0], n), dtype=np.float64, buffer=self._blocks[0].buf)
        self._refs = np.ndarray((sizes[1], n), dtype=np.float64, buffer=self._blocks[1].buf)
        self._out = np.ndarray((sizes[2], n), dtype=np.float64, buffer=self._blocks[2].buf)
        fields = {
            "n": info.n, "sample_time": info.sample_time, "trim_controls": np.array(info.trim_controls),
            "measurements": info.measurements, "references": info.references, "increments": info.increments,
            "evaluation_version": info.evaluation_version,
        }
        self._conn.send(("reset", [b.name for b in self._blocks], n, fields))
        self._receive(self.call_limit("reset"), "reset", None)

    def step(self, t: float, measurements: np.ndarray, references: np.ndarray) -> np.ndarray:
        self._meas[:] = measurements
        self._refs[:] = references
        self._conn.send(("step", float(t)))
        self._receive(self.call_limit("step"), "step", t)
        return self._out.copy()

    def _free(self):
        for b in self._blocks:
            try:
                b.close()
                b.unlink()
            except FileNotFoundError:
                pass
        self._blocks = []

    def close(self) -> None:
        if self._proc.is_alive():
            try:
                self._conn.send(("close",))
                if self._conn.poll(5):
                    self._conn.recv()
            except (OSError, EOFError, BrokenPipeError):
                pass
        self._kill()
        self._free()
        self._conn.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


def make_runner(spec: str, params: dict | None = None, isolate: bool = False, **kw):
    """An :class:`IsolatedRunner` or an :class:`InProcessRunner` for ``spec``."""
    return IsolatedRunner(spec, params, **kw) if isolate else InProcessRunner.load(spec, params, **kw)
