"""Calling a controller: in this process, or isolated in its own.

Both runners offer the same three calls to the simulator:
``reset(n, info)``, ``step(t, measurements, references) -> increments``
(arrays in, a validated float64 array of shape (5, n) out) and ``close()``.
Every failure of the plugin arrives as a :class:`ControllerError` that
says what happened, when, and carries the plugin's traceback.

Isolation (``IsolatedRunner``): the controller lives in a fresh,
confined interpreter (:mod:`rcam_bench.plugins.sandbox`) that imports the
plugin; this process never does. Arrays travel through a sealed memfd,
JSON packets carry the calls; nothing is unpickled. A call that exceeds
the per-step limit, or a run whose controller time exceeds the whole-run
limit, kills the child and everything it started.

In process (``InProcessRunner``): for trusted code only. The per-step
limit is enforced with SIGALRM when running on the main thread (on other
threads there is none).
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import mmap
import os
import select
import shutil
import signal
import socket
import stat
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from rcam_bench import interrupts
from rcam_bench.controller import (
    DEFAULT_SAMPLE_TIME,
    INCREMENTS,
    MEASUREMENTS,
    REFERENCES,
    Channels,
    ControllerInfo,
    Unnumbered,
    claimed_sample_time,
)
from rcam_bench.errors import (
    ControllerError,
    ControllerTimeout,
    InvalidControllerOutput,
    ParameterError,
    PluginLoadError,
    SandboxUnavailable,
    real,
)
from rcam_bench.plugins import landlock
from rcam_bench.plugins._child import MAX_PACKET, OK, STEP
from rcam_bench.plugins.loader import (
    DOC_CHARS,
    NAME_CHARS,
    QUALNAME_CHARS,
    VERSION_CHARS,
    ControllerIdentity,
    _is_file_spec,
    _plugin_traceback,
    _split_spec,
    claimed_text,
    load_controller,
    resolve_source,
)
from rcam_bench.plugins.sandbox import (
    Limits,
    OutputRelay,
    child_environment,
    descendants,
    kill_descendants,
    own_limits,
    process_table,
    protect_scorer,
    restore_limits,
    start_time,
    thread_count,
)

STEP_TIMEOUT = 2.0
"""Default limit on one controller step. [s]"""
RESET_TIMEOUT = 60.0
"""Default limit on one controller reset, which may design the controller
(trim, linearise, solve Riccati equations). [s]"""
RUN_TIMEOUT = 1800.0
"""Default limit on the controller's total time in a run. [s]"""


_FLOAT64 = np.dtype(np.float64)


def _expected(n: int) -> str:
    """What a step returns, in words (for a message only: not composed at every step)."""
    return f"a float array of shape (5, {n}): rows {', '.join(INCREMENTS)}, one column per aircraft"


def validate_increments(value, n: int, t: float) -> np.ndarray:
    """The increments as float64 (5, n), or :class:`InvalidControllerOutput`.

    Non-finite values pass: they end only the aircraft concerned, which is
    the simulator's business.
    """
    if value is None:
        raise InvalidControllerOutput(f"step returned None at t = {t:.2f} s; expected {_expected(n)}", "step", t)
    if not isinstance(value, np.ndarray):
        kind = type(value).__name__
        raise InvalidControllerOutput(
            f"step returned a {kind} at t = {t:.2f} s; expected {_expected(n)} "
            "(convert with np.asarray(x, dtype=float))",
            "step", t,
        )
    if type(value) is not np.ndarray and isinstance(value, np.ma.MaskedArray) and np.ma.is_masked(value):
        # Converted, a masked value would fly as whatever lies under its mask.
        raise InvalidControllerOutput(
            f"step returned a masked array with {np.ma.count_masked(value)} masked value(s) at t = {t:.2f} s; "
            f"expected {_expected(n)} (fill them: x.filled(0.0))", "step", t)
    # A fresh float64 array of the plugin's data, checked from here on: an
    # ndarray subclass may report any shape or dtype it likes. The dtype is
    # checked before the conversion, which would warn of a complex array's
    # imaginary part on the terminal.
    try:
        base = np.asarray(value)
        kind = base.dtype
        floating = kind is _FLOAT64 or np.issubdtype(kind, np.floating)
        fresh = np.array(base, dtype=np.float64, copy=True, subok=False) if floating else None
    except Exception as exc:  # a subclass whose conversion raises
        raise InvalidControllerOutput(
            f"step returned an array that cannot be converted to float64 at t = {t:.2f} s "
            f"({type(exc).__name__}: {exc}); expected {_expected(n)}", "step", t) from None
    if not floating:
        raise InvalidControllerOutput(
            f"step returned an array of dtype {kind} at t = {t:.2f} s; expected a floating-point dtype "
            "(float64), increments in radians",
            "step", t,
        )
    if type(fresh) is not np.ndarray or fresh.shape != (len(INCREMENTS), n):
        raise InvalidControllerOutput(
            f"step returned an array of shape {fresh.shape} at t = {t:.2f} s; expected shape (5, {n}): "
            f"rows {', '.join(INCREMENTS)}, one column per aircraft",
            "step", t,
        )
    return fresh


class _Call:
    """A call in progress under a time limit (see :class:`_Alarm`)."""

    __slots__ = ("what", "t", "limit", "seconds", "deadline", "fired", "returned")

    def __init__(self, what: str, t: float | None, limit: str, seconds: float, deadline: float):
        self.what, self.t, self.limit, self.seconds, self.deadline = what, t, limit, seconds, deadline
        self.fired = False  # its timeout was raised
        self.returned = False  # the controller's code has returned: no timeout is raised in it any more

    def timeout(self) -> ControllerTimeout:
        return _timeout(self.what, self.t, self.limit, self.seconds)


_CALL_LIMIT = "its time limit of {:g} s"
_RUN_LIMIT = "the whole-run limit of {:g} s of controller time"


def _timeout(what: str, t: float | None, limit: str, seconds: float, after: str = "") -> ControllerTimeout:
    """The timeout of a call ``what`` at ``t``, past ``limit`` (one of the two above) of ``seconds``,
    ``after`` said last; its words are composed here, when it is raised, not at every call."""
    when = f" at t = {t:.2f} s" if t is not None else ""
    return ControllerTimeout(f"controller {what} exceeded {limit.format(seconds)}{when}{after}", what, t)


class _Alarm:
    """SIGALRM-based time limits for the calls in progress on the main
    thread: one for the process, as the interval timer is.

    A call arms the timer with its limit; when the timer fires at or past
    a call's deadline, the handler raises :class:`ControllerTimeout` in it.
    Calls nest (a controller whose reset flies the model, a flight in a
    flight): the timer is set for the earliest deadline of the calls in
    progress, and a call that ends sets it again for what the calls around
    it have left. A call whose timeout fired ends in its ControllerTimeout
    even where the controller caught the exception (or an inner flight
    ended on it): the handler raises again every second until the call
    returns, and the call's return raises it.

    Alone, a call installs the handler and restores the previous one after.
    Within :meth:`holding` (a flight), the handler stays installed from the
    first call to the end: a call only arms the timer (one system call
    instead of four), a timer left running when a call returned in time
    fires into a handler that ignores it, and the end of the flight
    disarms it and restores the previous handler. At 50 Hz for the length
    of a flight, those system calls were about a twentieth of the nominal
    scenario's wall time. Every call re-armed and cleared the interval
    timer before too, so a caller's own alarm never outlived a flight.
    """

    REPEAT = 1.0
    """Seconds between raisings of a fired call's timeout until the call returns. [s]"""

    def __init__(self):
        self.calls: list[_Call] = []
        self.holds = 0
        self._installed = False
        self._old = None  # the handler before ours, while ours is installed

    def _set(self, now: float) -> None:
        """The timer for the earliest deadline of the calls in progress."""
        signal.setitimer(signal.ITIMER_REAL, max(min(c.deadline for c in self.calls) - now, 1e-6))

    def _fire(self, signum, frame):
        # A call that has returned may still be listed: the handler runs at the first check for signals
        # after the timer fired, which can be the entry of disarm(); its caller marked it returned first.
        self.calls = [c for c in self.calls if not c.returned]
        if not self.calls:
            return  # the timer of a call that returned in time, in a flight
        now = time.monotonic()
        due = [c for c in self.calls if c.deadline <= now]
        if not due:  # a timer of an ended call, fired as this one armed: set again for this one
            self._set(now)
            return
        call = due[0]  # the outermost: its caller's limit is the one that matters
        call.fired = True
        call.deadline = now + self.REPEAT
        self._set(now)
        raise call.timeout()

    def arm(self, seconds: float, what: str, t: float | None, limit: str, stated: float) -> _Call | None:
        """Arm the timer for a call of ``seconds``, its limit stated as ``limit`` of ``stated`` seconds
        (see :func:`_timeout`); the call's token, or None off the main thread."""
        if threading.current_thread() is not threading.main_thread():
            return None
        if not self._installed:
            self._old = signal.signal(signal.SIGALRM, self._fire)
            self._installed = True
        # The deadline before the timer starts: the timer cannot fire before it.
        now = time.monotonic()
        call = _Call(what, t, limit, stated, now + seconds)
        if not self.calls or call.deadline < min(c.deadline for c in self.calls):
            signal.setitimer(signal.ITIMER_REAL, seconds)
        self.calls.append(call)
        return call

    def disarm(self, call: _Call | None) -> bool:
        """After a call: whether its timeout fired. The calls around it keep
        their timer; alone, the timer stops and the previous handler is back."""
        if call is None:
            return False
        calls = self.calls
        if len(calls) == 1 and calls[0] is call:  # a flight's step: the one call
            self.calls = []
        else:
            self.calls = [c for c in calls if c is not call and not c.returned]
        if self.calls:
            self._set(time.monotonic())
        elif not self.holds:
            self._restore()
        return call.fired

    def _restore(self) -> None:
        if self._installed:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            # None: a handler not installed from Python, which Python cannot put back
            signal.signal(signal.SIGALRM, signal.SIG_DFL if self._old is None else self._old)
            self._installed, self._old = False, None

    @contextlib.contextmanager
    def holding(self):
        """Keep the handler, once a call has installed it, over many calls
        (see the class); a runner without limits installs none."""
        if threading.current_thread() is not threading.main_thread():
            yield  # no alarm there (arm() says so)
            return
        self.holds += 1
        try:
            yield
        finally:
            self.holds -= 1
            self.calls = [c for c in self.calls if not c.returned]
            if not self.holds and not self.calls:
                self._restore()


_ALARM = _Alarm()


TIMEOUT_MAX = 1e8
"""Longest time limit a runner takes. [s] (The interval timer refuses times past 1e9 s or so.)"""


class _Budget:
    """The time limits of a runner and the controller time it has spent."""

    def __init__(self, step_timeout: float | None, run_timeout: float | None, reset_timeout: float | None):
        for name, limit in (("step_timeout", step_timeout), ("run_timeout", run_timeout),
                            ("reset_timeout", reset_timeout)):
            # -1 had ended in the interval timer's error after the flight's setup, nan in a ValueError.
            seconds = None if limit is None else real(limit)
            if limit is not None and (seconds is None or not 0.0 < seconds <= TIMEOUT_MAX):
                raise ParameterError(f"{name}: give a time limit of more than 0 and at most {TIMEOUT_MAX:g} s, "
                                     f"received {limit!r}")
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
        missing = [m for m in ("reset", "step") if not callable(getattr(controller, m, None))]
        if missing:  # None had ended in "'NoneType' object has no attribute 'reset'", at the flight's reset
            raise ParameterError(f"controller: expected an object with reset(n, info) and step(t, measurements, "
                                 f"references) (see rcam_bench.controller); {type(controller).__name__} has no "
                                 f"{' and no '.join(m + '()' for m in missing)}")
        version = getattr(controller, "version", None)
        ident = ControllerIdentity(
            spec="<object>", name=str(getattr(controller, "name", type(controller).__name__)),
            version=None if version is None else str(version), source=None, sha256=None,
            qualname=f"{type(controller).__module__}:{type(controller).__qualname__}",
            sample_time=claimed_sample_time(getattr(controller, "sample_time", DEFAULT_SAMPLE_TIME)),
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
        words, stated = _CALL_LIMIT, limit
        if self.run_timeout is not None:
            left = self.run_timeout - self.elapsed
            if left <= 0:
                whole = _RUN_LIMIT.format(self.run_timeout)
                raise ControllerTimeout(f"controller {what} exceeded {whole}", what, t)
            if not limit or left < limit:
                limit, words, stated = left, _RUN_LIMIT, self.run_timeout
        start = time.perf_counter()
        token = _ALARM.arm(limit, what, t, words, stated) if limit else None
        error = None
        try:
            result = func(*args)
        except BaseException as exc:  # SystemExit, KeyboardInterrupt, GeneratorExit raised by the plugin too
            error = exc
        finally:
            if token is not None:
                token.returned = True  # before disarm() is entered (a signal is handled at a call's entry)
            fired = _ALARM.disarm(token)
            self.elapsed += time.perf_counter() - start
            self.calls += 1
        if fired:  # the limit passed, whatever the controller made of its exception
            raise token.timeout() from None
        if error is None:
            return result
        if isinstance(error, ControllerError):
            raise error
        if isinstance(error, KeyboardInterrupt) and interrupts.requested():
            raise error  # a real Ctrl-C (rcam-bench's own handler ran): the run is being interrupted
        when = f" at t = {t:.2f} s" if t is not None else ""
        raise ControllerError(
            f"controller {what} raised {type(error).__name__}: {error}{when}", what, t, _plugin_traceback(error)
        ) from None

    def timing(self):
        """A context for a flight's calls: their time limit costs one system
        call a step instead of four (see :class:`_Alarm`)."""
        return _ALARM.holding()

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

_BOOT = "import sys; sys.path.insert(0, sys.argv[2]); from rcam_bench.plugins._child import main; main(int(sys.argv[1]))"
_T = struct.Struct("<d")
_KINDS = {"confined", "identity", "error", "invalid"}
_ERRORS = {"PluginLoadError", "ControllerError", "InvalidControllerOutput"}
_PHASES = {"load", "construct", "reset", "step"}
_live_children: set[int] = set()


class ProtocolViolation(ControllerError):
    """The isolated process sent something that is not a valid message."""


PRIVATE_PREFIX = "rcam-bench-controller-"
"""An isolated controller's private folder in the temporary directory: this, the scorer's pid, a dash."""
STALE_AFTER = 24 * 3600.0
"""Age after which a private folder whose scorer is gone is removed by the next isolated run. [s]"""


def remove_stale_private_folders(now: float | None = None) -> list[str]:
    """Remove the private folders left by killed scorers (a SIGKILLed scorer
    cannot remove its controller's folder): this user's own folders, not
    symbolic links, whose scorer pid is not running and unchanged for a day
    (a scorer in another pid namespace sharing the folder keeps its own).
    Returns the folders removed."""
    from rcam_bench.model.backend import remove_unused

    orphans = [path for path in Path(tempfile.gettempdir()).glob(f"{PRIVATE_PREFIX}*-*") if _orphaned(path)]
    return [str(path) for path in remove_unused(orphans, None, used_at=lambda p: p.lstat().st_mtime, now=now,
                                                older_than=STALE_AFTER)]


def _orphaned(path: Path) -> bool:
    """Whether ``path`` is a private folder of this user whose scorer (the pid in its name) is gone."""
    try:
        st = path.lstat()
        pid = int(path.name[len(PRIVATE_PREFIX):].partition("-")[0])
    except (OSError, ValueError):
        return False
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid():
        return False
    try:
        os.kill(pid, 0)
        return False  # the scorer (or a process reusing its pid) is alive: leave it
    except ProcessLookupError:
        return True
    except OSError:
        return False


def _claimed_time(ts):
    """The sample time an isolated child claimed (see ``_child._claimed_time``): a
    float, or what it claimed that is no number as :class:`Unnumbered` (its repr, made
    printable), for the message that refuses it."""
    if ts in ("inf", "-inf", "nan"):
        return float(ts)
    value = claimed_sample_time(ts)  # JSON's numbers (a bool is none)
    if isinstance(value, float):
        return value
    text = ts.get("repr") if isinstance(ts, dict) else None
    return Unnumbered(claimed_text(text, QUALNAME_CHARS) or "?") if isinstance(text, str) else float("nan")


class IsolatedRunner(_Budget):
    """Runs the controller named by ``spec`` in its own confined process.

    This process never imports the plugin. The child (:mod:`rcam_bench.plugins._child`)
    is a fresh interpreter that confines itself before the import
    (:func:`rcam_bench.plugins.sandbox.confine`). Nothing it sends is
    unpickled: control messages are JSON packets whose every field is
    checked here, arrays live in one sealed memfd of fixed layout, and the
    increments are copied out of it and checked like any controller's.
    The identity's source and sha256 come from the file this process was
    given; what the plugin says of itself is recorded as claimed.

    Parameters
    ----------
    limits: :class:`~rcam_bench.plugins.sandbox.Limits` of the child.
    strict: refuse to run (:class:`~rcam_bench.errors.SandboxUnavailable`)
        where the kernel offers no Landlock, instead of warning.
    """

    def __init__(self, spec: str, params: dict | None = None, step_timeout: float | None = STEP_TIMEOUT,
                 run_timeout: float | None = RUN_TIMEOUT, start_timeout: float = 60.0,
                 reset_timeout: float | None = RESET_TIMEOUT, limits: Limits | None = None, strict: bool = False):
        super().__init__(step_timeout, run_timeout, reset_timeout)
        self.limits = limits or Limits()
        self.violations: list[str] = []
        self._closed = False
        self._io = None
        if strict and landlock.abi_version() < 1:
            raise SandboxUnavailable(
                "--isolate-strict: this kernel offers no Landlock, so the controller cannot be confined; "
                "run on Linux 5.13 or newer with Landlock enabled, or drop --isolate-strict")
        source, sha256 = resolve_source(spec)
        self.scorer = protect_scorer()
        self._own_limits = own_limits()
        remove_stale_private_folders()
        self._private = tempfile.mkdtemp(prefix=f"{PRIVATE_PREFIX}{os.getpid()}-")
        self._conn, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        package_root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        self._proc = subprocess.Popen(
            [sys.executable, "-I", "-c", _BOOT, str(child.fileno()), package_root],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, pass_fds=(child.fileno(),),
            env=child_environment(self._private), cwd=self._private, start_new_session=True,
        )
        child.close()
        _live_children.add(self._proc.pid)
        self._tick = start_time(self._proc.pid) or 0
        self._relays = [OutputRelay(self._proc.stdout, "stdout", self.limits.output),
                        OutputRelay(self._proc.stderr, "stderr", self.limits.output)]
        for r in self._relays:
            r.start()
        self._watch = threading.Thread(target=self._watchdog, daemon=True, name="rcam-bench-watchdog")
        self._watch.start()
        try:
            self._start(spec, params, source, sha256, start_timeout, strict)
        except BaseException:
            self.close()
            raise

    def _start(self, spec, params, source, sha256, start_timeout, strict) -> None:
        part, attr = _split_spec(spec)
        # The child runs in its private folder: a file is named to it by its absolute path.
        child_spec = (source + (f":{attr}" if attr else "")) if _is_file_spec(part) and source else spec
        self._conn.send(json.dumps({
            "spec": child_spec, "params": dict(params or {}), "sys_path": [p for p in sys.path if isinstance(p, str)],
            "private_dir": self._private, "limits": dataclasses.asdict(self.limits), "scorer_pid": os.getpid(),
        }).encode())
        confined = self._receive(start_timeout, "load", None, expect="confined")
        self.confinement = self._confinement(confined.get("confinement"))
        if strict and not self.confinement["landlock"]:
            raise SandboxUnavailable(f"--isolate-strict: Landlock could not be applied "
                                     f"({self.confinement['landlock_error']}); drop --isolate-strict to run anyway")
        claim = self._receive(start_timeout, "load", None, expect="identity")
        ts = claim.get("sample_time")
        self.identity = ControllerIdentity(
            spec=spec, name=claimed_text(claim.get("name"), NAME_CHARS) or Path(spec.split(":")[0]).stem,
            version=claimed_text(claim.get("version"), VERSION_CHARS) if claim.get("version") is not None else None,
            source=source, sha256=sha256, qualname=claimed_text(claim.get("qualname"), QUALNAME_CHARS),
            params=dict(params or {}),
            sample_time=_claimed_time(ts),
            doc=claimed_text(claim.get("doc"), DOC_CHARS, lines=True),
            claimed=("name", "version", "qualname", "sample_time", "doc"),
        )

    @staticmethod
    def _confinement(c) -> dict:
        """What the child applied, reported before any plugin code ran; kept to known keys."""
        c = c if isinstance(c, dict) else {}
        ll = c.get("landlock")
        out = {"landlock": None, "landlock_error": claimed_text(c.get("landlock_error"), 300) or None,
               "capabilities_dropped": c.get("capabilities_dropped") is True,
               "no_new_privs": c.get("no_new_privs") is True,
               "gid": c.get("gid") if isinstance(c.get("gid"), int) else None}
        if isinstance(ll, dict):
            out["landlock"] = {
                "abi": int(ll.get("abi", 0)) if isinstance(ll.get("abi"), int) else 0,
                "read_only": [claimed_text(p, 300) for p in ll.get("read_only", [])][:64],
                "writable": [claimed_text(p, 300) for p in ll.get("writable", [])][:8],
                "tcp_bind_connect_denied": ll.get("tcp_bind_connect_denied") is True,
                "signals_scoped": ll.get("signals_scoped") is True,
                "abstract_unix_sockets_scoped": ll.get("abstract_unix_sockets_scoped") is True,
            }
        return out

    @property
    def sample_time(self) -> float:
        return self.identity.sample_time

    def _watchdog(self) -> None:
        """Kill the child when it and its descendants hold too many threads or processes."""
        pid = self._proc.pid
        while self._proc.poll() is None and not self._closed:
            table = process_table()
            mine = [p for p in descendants(pid, table)]
            me = os.getpid()
            mine += [p for p, (pp, st) in table.items() if pp == me and st >= self._tick
                     and p not in _live_children and p not in mine]
            threads = thread_count(pid) + sum(thread_count(p) for p in mine)
            problem = None
            if threads > self.limits.threads:
                problem = f"the controller started {threads} threads (limit {self.limits.threads})"
            elif len(mine) > self.limits.processes:
                problem = f"the controller started {len(mine)} processes (limit {self.limits.processes})"
            if problem:
                self.violations.append(problem + ": it was killed")
                self._kill()
                kill_descendants(self._tick, exclude=_live_children - {pid})
                return
            time.sleep(0.05)

    def _kill(self) -> None:
        if self._proc.poll() is None:
            try:
                self._proc.kill()
            except OSError:
                pass
        try:
            self._proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pass

    def _died(self, what, t) -> ControllerError:
        self._kill()
        code = self._proc.returncode
        how = f"killed by signal {signal.Signals(-code).name}" if code is not None and code < 0 else \
            f"exit code {code}"
        if code is not None and -code == signal.SIGXCPU:
            how += f": its CPU-time limit of {self.limits.cpu_time} s"
        reason = f" ({self.violations[-1]})" if self.violations else ""
        return ControllerError(
            f"the isolated controller process died during {what} ({how}){reason}"
            + (f" at t = {t:.2f} s" if t is not None else ""), what, t)

    def _violation(self, what, t, problem) -> ProtocolViolation:
        self.violations.append(f"protocol violation: {problem}")
        self._kill()
        return ProtocolViolation(f"the isolated controller broke the message protocol during {what}: {problem}; "
                                 "its process was killed", what, t)

    def _wait(self, limit: float | None) -> bool:
        """Whether a reply is ready within ``limit`` seconds; also True as soon
        as the child is gone (its descendants may still hold the socket open)."""
        deadline = None if limit is None else time.perf_counter() + limit
        while True:
            left = 0.25 if deadline is None else min(0.25, deadline - time.perf_counter())
            if select.select([self._conn], [], [], max(left, 0.0))[0]:
                return True
            if self._proc.poll() is not None:
                return True
            if deadline is not None and time.perf_counter() >= deadline:
                return False

    def _receive(self, timeout, what, t, expect: str | None = None) -> dict:
        """The next reply: {} for OK, the checked JSON fields otherwise."""
        start = time.perf_counter()
        limit = timeout
        if what != "load" and self.run_timeout is not None:
            left = self.run_timeout - self.elapsed
            limit = min(limit, left) if limit else left
        ready = self._wait(limit)
        if what != "load":
            self.elapsed += time.perf_counter() - start
        self.calls += 1
        if not ready:
            self._kill()
            whole = self.run_timeout is not None and self.elapsed >= self.run_timeout - 1e-6
            limit, seconds = (_RUN_LIMIT, self.run_timeout) if whole else (_CALL_LIMIT, timeout)
            raise _timeout(what, t, limit, seconds, " (isolated process killed)")
        if self._proc.poll() is not None and not select.select([self._conn], [], [], 0.0)[0]:
            raise self._died(what, t)
        try:
            data, _, flags, _ = self._conn.recvmsg(MAX_PACKET)
        except OSError:
            data, flags = b"", 0
        if not data:
            raise self._died(what, t)
        if flags & socket.MSG_TRUNC:
            raise self._violation(what, t, f"a message longer than {MAX_PACKET} bytes")
        if data == OK and expect is None:
            return {}
        try:
            msg = json.loads(data.decode("utf-8"))
        except Exception:  # not JSON (a pickle, say), bad UTF-8, nesting that exhausts the parser
            raise self._violation(what, t, f"{len(data)} bytes that are not a JSON message "
                                           f"(starting {data[:16]!r})") from None
        kind = msg.get("kind") if isinstance(msg, dict) else None
        if kind not in _KINDS:
            raise self._violation(what, t, f"a message of unknown kind {claimed_text(kind, 40)!r}")
        if kind == "error":
            err, phase = msg.get("error"), msg.get("phase")
            if err not in _ERRORS or phase not in _PHASES or not isinstance(msg.get("message"), str):
                raise self._violation(what, t, "a malformed error message")
            message = claimed_text(msg["message"], 4000, lines=True)
            detail = claimed_text(msg.get("detail"), 20000, lines=True)
            self._kill()
            if err == "PluginLoadError":
                raise PluginLoadError(message)
            raise ControllerError(message, phase, t, detail)
        if kind == "invalid":
            raise InvalidControllerOutput(claimed_text(msg.get("message"), 2000), "step", t)
        if expect is None or kind != expect:
            raise self._violation(what, t, f"a {kind!r} message where {expect or 'OK'!r} was due")
        return msg

    def reset(self, n: int, info: ControllerInfo) -> None:
        self.n = n
        rows = (len(MEASUREMENTS), len(REFERENCES), len(INCREMENTS), len(INCREMENTS))
        # The flight plan travels in the memfd after the arrays: a packet has a
        # size limit that thousands of aircraft' plans exceed.
        plan = b"" if info.flight_plan is None else info.flight_plan.to_json()
        size = 8 * sum(rows) * n + len(plan)
        fd = os.memfd_create("rcam-bench-io", os.MFD_CLOEXEC | os.MFD_ALLOW_SEALING)
        try:
            os.ftruncate(fd, size)
            # The child cannot resize it: a shrunk mapping would fault (SIGBUS) in this process.
            fcntl.fcntl(fd, fcntl.F_ADD_SEALS, fcntl.F_SEAL_SHRINK | fcntl.F_SEAL_GROW | fcntl.F_SEAL_SEAL)
            self._io = mmap.mmap(fd, size)
            views, offset = [], 0
            for k in rows:
                views.append(np.ndarray((k, n), dtype=np.float64, buffer=self._io, offset=offset))
                offset += 8 * k * n
            self._meas, self._refs, self._out, trim_view = views
            trim_view[:] = np.asarray(info.trim_controls, dtype=np.float64)
            self._io[offset:offset + len(plan)] = plan
            socket.send_fds(self._conn, [json.dumps({
                "op": "reset", "n": n, "sample_time": float(info.sample_time),
                "evaluation_version": info.evaluation_version,
                "flight_plan": None if info.flight_plan is None else {"offset": offset, "bytes": len(plan)}}).encode()],
                [fd])
        finally:
            os.close(fd)
        self._receive(self.call_limit("reset"), "reset", None)

    def step(self, t: float, measurements: np.ndarray, references: np.ndarray) -> np.ndarray:
        self._meas[:] = measurements
        self._refs[:] = references
        try:
            self._conn.send(STEP + _T.pack(float(t)))
        except OSError:
            raise self._died("step", t) from None
        self._receive(self.call_limit("step"), "step", t)
        return np.array(self._out, dtype=np.float64, copy=True)

    def close(self) -> None:
        """End the child and every process it started (double forks and new
        sessions included), then remove its private folder."""
        if self._closed:
            return
        self._closed = True
        if self._proc.poll() is None:
            try:
                self._conn.send(json.dumps({"op": "close"}).encode())
                self._proc.wait(timeout=2)
            except (OSError, subprocess.TimeoutExpired):
                pass
        self._kill()
        left = kill_descendants(self._tick, exclude=_live_children)
        _live_children.discard(self._proc.pid)
        changed = restore_limits(self._own_limits)
        if changed:
            self.violations.append(f"the controller changed the scorer's resource limits ({'; '.join(changed)}): "
                                   "restored where the hard limits allow")
        if left and not any("processes (limit" in v for v in self.violations):
            pids = ", ".join(map(str, left[:10])) + (", ..." if len(left) > 10 else "")
            self.violations.append(f"the controller left {len(left)} process(es) running after its process ended "
                                   f"(pid {pids}): killed")
        for r in self._relays:
            r.join(timeout=5)
            r.stream.close()
        for r in self._relays:
            if r.dropped:
                sys.stderr.write(f"rcam-bench: the controller wrote {r.total} bytes to {r.label}; "
                                 f"{r.dropped} bytes beyond the {r.cap}-byte cap were dropped\n")
        self._conn.close()
        self._io = None
        shutil.rmtree(self._private, ignore_errors=True)

    def record(self) -> dict:
        """What protected this run, for results.json."""
        ll = self.confinement.get("landlock")
        return {
            "mode": "isolated",
            "landlock": ll,
            "landlock_error": self.confinement.get("landlock_error"),
            "capabilities_dropped": self.confinement.get("capabilities_dropped"),
            "no_new_privs": self.confinement.get("no_new_privs"),
            "gid": self.confinement.get("gid"),
            "limits": self.limits.to_dict(),
            "network": f"TCP bind and connect denied (Landlock ABI {ll['abi']})" if ll and
            ll.get("tcp_bind_connect_denied") else "not restricted",
            "scorer": {"dumpable": self.scorer.get("dumpable"), "child_subreaper": self.scorer.get("subreaper")},
            "output": {r.label: r.summary() for r in self._relays},
            "violations": list(self.violations),
        }

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


def make_runner(spec: str, params: dict | None = None, isolate: bool = False, limits: Limits | None = None,
                strict: bool = False, **kw):
    """An :class:`IsolatedRunner` or an :class:`InProcessRunner` for ``spec``."""
    if isolate or strict:
        return IsolatedRunner(spec, params, limits=limits, strict=strict, **kw)
    return InProcessRunner.load(spec, params, **kw)
