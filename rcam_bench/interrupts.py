"""Interrupting a run (SIGINT, SIGTERM) without losing what was flown.

The command line installs :func:`install` for the length of a run. A first
signal is only recorded: the flight stops at its next controller sample,
every aircraft still flying ends with "interrupted", the flights not yet
started are not flown, and the results of what was flown are scored and
written with ``complete: false``. While the files are being written (the
report takes seconds) a first signal stops the writing instead, keeping
results.json. A second signal exits at once (code 128 + the signal).

Nothing of this runs from the library API unless the caller installs it.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from contextlib import contextmanager

_state = {"signal": None, "writing": False, "installed": False, "quiet": False}


def requested() -> bool:
    """Whether an interruption was asked for during this run."""
    return _state["signal"] is not None


def signal_number() -> int | None:
    return _state["signal"]


def exit_code() -> int:
    """130 for SIGINT, 143 for SIGTERM (128 + the signal)."""
    return 128 + int(_state["signal"] or signal.SIGINT)


def signal_name() -> str:
    return signal.Signals(_state["signal"]).name if _state["signal"] else ""


def _handler(signum, frame):
    if _state["signal"] is not None:
        sys.stderr.write(f"\nrcam-bench: {signal.Signals(signum).name} again: exiting now\n")
        sys.stderr.flush()
        os._exit(128 + signum)
    _state["signal"] = signum
    if not _state["quiet"]:
        what = ("stopping the writing and keeping results.json" if _state["writing"] else
                "stopping after this sample and keeping what was flown")
        sys.stderr.write(f"\nrcam-bench: {signal.Signals(signum).name}: {what} (again to exit at once)\n")
        sys.stderr.flush()
    if _state["writing"]:
        raise KeyboardInterrupt


def silence() -> None:
    """In a process forked from a run (the report's drawing pool): a signal acts as in the run, but
    only the run's own process says so."""
    _state["quiet"] = True


@contextmanager
def installed():
    """SIGINT and SIGTERM handled as above for the duration (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _handler) for s in (signal.SIGINT, signal.SIGTERM)}
    _state.update(signal=None, writing=False, installed=True)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _state["installed"] = False


@contextmanager
def writing():
    """While files are written, a first signal stops the writing (KeyboardInterrupt)."""
    _state["writing"] = True
    try:
        if requested():
            raise KeyboardInterrupt
        yield
    finally:
        _state["writing"] = False
