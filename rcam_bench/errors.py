"""The exceptions rcam-bench raises on bad input, and the checks of input that several modules share.

Every message names what was expected, what arrived and, where one exists,
the fix. The CLI catches :class:`RcamBenchError`, prints its message on one
line and exits with code 2. :func:`whole` (counts and seeds), :func:`look_up`
(input paths), :func:`shown_path`, :func:`shown_text` and :func:`shown_number` (long names,
values and numbers of any size in messages) and :func:`digits_text` (integers
longer than Python reads) serve every module that checks such input;
:func:`numpy_setting_problem` is the command line's check before numpy loads.
"""

from __future__ import annotations

import sys


def numpy_setting_problem() -> str | None:
    """Why numpy cannot be imported with this environment's NUMPY_MADVISE_HUGEPAGE (rcam_bench sets it
    unless it is set; numpy reads it as a whole number at its import, and raised its ValueError there), with
    the fix, or None. For the command line to say before it imports numpy."""
    import os

    value = os.environ.get("NUMPY_MADVISE_HUGEPAGE")
    try:
        if value is not None:
            int(value)  # as numpy reads it
    except ValueError:
        return (f"NUMPY_MADVISE_HUGEPAGE={shown_text(value)}: numpy reads it as 0 or 1 (huge pages off, on; "
                "rcam-bench sets 0 where it is unset); give 0 or 1, or unset it")
    return None


class RcamBenchError(Exception):
    """Base class of every error rcam-bench raises on bad input.

    ``cli_message``, where set, is the message for the command line: it
    names command-line options rather than Python arguments.
    """

    cli_message: str | None = None


class ParameterError(RcamBenchError, ValueError):
    """An aircraft parameter is not physical or lies outside table 2.1."""


class StateError(RcamBenchError, ValueError):
    """A state, input or command array has the wrong shape or is not finite."""


class TrimInfeasibleError(RcamBenchError):
    """No equilibrium exists for the request within the aircraft's limits.

    ``limits`` lists the names of the limits that stopped the trim
    (for example ``"throttle max"`` or ``"CLmax"``).
    """

    def __init__(self, message: str, limits: tuple[str, ...] = ()):
        super().__init__(message)
        self.limits = tuple(limits)


class PluginLoadError(RcamBenchError):
    """A controller plugin could not be found, imported or built."""


class ControllerError(RcamBenchError):
    """A controller failed during a flight: it raised, hung or broke the contract.

    Attributes
    ----------
    phase: "construct", "reset" or "step".
    t: simulation time of the failing call (None outside step). [s]
    detail: the plugin's traceback or the violated rule, for the record.
    """

    def __init__(self, message: str, phase: str, t: float | None = None, detail: str = ""):
        super().__init__(message)
        self.phase = phase
        self.t = t
        self.detail = detail


class InvalidControllerOutput(ControllerError):
    """step returned something other than a finite float array of shape (5, n)."""


class ControllerTimeout(ControllerError):
    """A controller call exceeded its time limit."""


class SandboxUnavailable(RcamBenchError):
    """--isolate-strict was asked for where the controller cannot be confined."""


def whole(value) -> int | None:
    """``value`` as an int where it is a whole number (an int or a numpy integer, not a bool), else None.

    The checks of counts and seeds share it: ``np.int64(8)`` from a script is the count 8 (they had
    refused it), and what they keep is a plain int that JSON can write."""
    import numbers

    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        return None
    return int(value)


def real(value) -> float | None:
    """``value`` as a float where it is a real number (an int, a float or a numpy scalar, not a bool; an int
    too large for a float as inf), else None. What :func:`whole` is to counts, this is to times, limits and
    penalties: each check then asks only its own range."""
    import numbers

    import numpy as np

    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        return None
    try:
        return float(value)
    except OverflowError:
        return float("inf")


def digits_text() -> str:
    """What a JSON or TOML parser's ValueError for a long integer means, for a message: Python reads
    integers of at most ``sys.get_int_max_str_digits()`` digits (the parser's own error advises
    raising that limit, which is not the user's to do); a decoding error is not a ValueError of this
    kind and is caught before it."""
    return f"a whole number of more than {sys.get_int_max_str_digits()} digits, more than Python reads"


def shown_number(value: float, digits: int) -> str:
    """A number as a message shows it: ``digits`` decimals, or three significant digits where those
    would run to many figures or show none (1e300 had printed its 301 digits, 1e-10 m/s as 0.0)."""
    return f"{value:.{digits}f}" if value == 0 or 10.0**-digits <= abs(value) < 1e6 else f"{value:.3g}"


def shown_path(path) -> str:
    """A path as a message shows it: whole up to 300 characters, else its start and end."""
    text = str(path)
    return text if len(text) <= 300 else f"{text[:200]}...{text[-60:]}"


def shown_text(value) -> str:
    """A value given on the command line as a message quotes it (its repr), shortened as :func:`shown_path`
    shortens a path: a --param of thousands of characters had been echoed whole."""
    return shown_path(repr(value))


def look_up(path, what: str, fix: str, error: type[RcamBenchError] = RcamBenchError) -> tuple[bool, bool]:
    """(is a directory, is a file) of a path given as input; ``error`` naming ``what`` and ``fix`` where
    the system cannot look it up: a name too long raises ENAMETOOLONG from ``is_file``, which had
    surfaced as a traceback, or as a failure to write the output. A path that is there but is neither
    (a device, a pipe, a socket: /dev/null had been "not found") raises ``error`` saying so."""
    try:
        is_dir, is_file = path.is_dir(), path.is_file()
        special = not (is_dir or is_file) and path.exists()
    except OSError as exc:
        raise error(f"{what} {shown_path(path)!r} cannot be looked up: {exc.strerror or exc}; {fix}") from None
    if special:
        raise error(f"{what} {shown_path(path)!r} is not a regular file (a device, a pipe or a socket); {fix}")
    return is_dir, is_file
