"""Two backends for one source of the physics.

The plant's equations (:mod:`rcam_bench.model.equations`), actuators and
engines (:mod:`rcam_bench.model.plant`), the windshear field and Dryden's
filters (:mod:`rcam_bench.environment`) are written once, as *kernels*:
plain Python functions of arrays indexed by signal (``x[0]`` is p, ...),
using only elementwise arithmetic, numpy ufuncs and ``np.where``. numpy
runs a kernel over a batch (``x[0]`` is then a row of n aircraft); numba
compiles the very same function and the simulator calls it per aircraft
(``x[0]`` is then a float). No second copy of the physics exists. The
trim equations (:mod:`rcam_bench.model.trim`), the flight plan's segment
geometry (:mod:`rcam_bench.flightplan`) and the approach path's
references (:mod:`rcam_bench.evaluation.path`) are kernels too, so the
sample loop's per-sample work outside the controller is compiled as well.

A *primitive* (:func:`primitive`) is a building block with two forms
written side by side because numpy and numba need different code for the
same result: :func:`select` (``np.where`` over a batch, a conditional per
aircraft), :func:`after` (``np.searchsorted`` over a batch, a scan per
aircraft), and :func:`stage` and :func:`rk4_sum` (the RK4 step's updates of
every state row: one operation on the whole (17, n) block over a batch, a
loop over the rows per aircraft).

:func:`kernel` registers such a function. Two attributes set on a kernel
tell numba how to compile it: ``parallel`` (its ``prange`` loop runs on
numba's threads) and ``inline`` (numba inlines it into its callers, before
LLVM optimises: the RK4 stages' calls of the equations of motion, whose
arguments are a dozen arrays each, cost a quarter of a plant step when
they were calls). :func:`compiled` returns its
numba compilation: a copy of the function whose global names for other
kernels point at *their* compilations, handed to ``numba.njit`` (for
Python callers wrapped so that a failure to compile, which numba meets at
the first call, is a :class:`~rcam_bench.errors.ParameterError` naming the
numpy fallback). The
machine code is cached on disk under the user cache directory, in a folder
named by a hash of the kernels' source files and the numba and numpy
versions, so a stale cache is never loaded; the folders of other sources
unused for a month are removed. numba checks no content of its cache: a
file that cannot be read (truncated or garbled on disk) is removed with
the rest of the folder's machine code, and the kernels compile again,
once, with a note.

The backend is chosen by name: ``"numba"`` (the default when numba is
installed), ``"numpy"`` (the reference), or ``"auto"``; the environment
variable ``RCAM_BENCH_BACKEND`` sets the default.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import os
import shutil
import sys
import threading
import time
import types
from pathlib import Path

import numpy as np

from rcam_bench.errors import ParameterError

BACKENDS = ("numba", "numpy")
_KERNELS: dict[str, types.FunctionType] = {}
prange = range
"""The kernels' loop over aircraft: ``range`` in Python, ``numba.prange`` compiled."""


_SCALAR_FORMS: dict[str, object] = {}


def primitive(scalar_form):
    """Register a kernel primitive: the decorated function is its form over a
    batch (numpy), ``scalar_form`` the one numba compiles where a kernel runs
    per aircraft (the same result, element by element)."""
    def register(func):
        _SCALAR_FORMS[func.__name__] = (func, scalar_form)
        return func
    return register


def _select_scalar(condition, if_true, if_false):
    return if_true if condition else if_false


@primitive(_select_scalar)
def select(condition, if_true, if_false):
    """``np.where`` for the kernels: over a batch, elementwise; compiled, per
    aircraft, a plain conditional (numba's ``np.where`` on floats allocates)."""
    return np.where(condition, if_true, if_false)


def _after_scalar(bounds, value):
    k = 0
    while k < bounds.shape[0] and not value < bounds[k]:
        k += 1
    return k


@primitive(_after_scalar)
def after(bounds, value):
    """How many of the ascending ``bounds`` lie at or below ``value``
    (``np.searchsorted(bounds, value, side="right")``; a NaN counts them all)."""
    return np.searchsorted(bounds, value, side="right")


def _stage_scalar(out, x, h, k):
    for i in range(out.shape[0]):
        out[i] = x[i] + h * k[i]


@primitive(_stage_scalar)
def stage(out, x, h, k):
    """``out[i] = x[i] + h k[i]`` for every row i of ``out`` (an RK4 stage's
    state): over a batch, one operation on all the rows at once (the same
    operations per element as row by row); compiled, a loop over the rows."""
    np.add(x, h * k, out=out)


def _rk4_sum_scalar(out, x, k1, k2, k3, k4, sixth):
    for i in range(out.shape[0]):
        out[i] = x[i] + ((k1[i] + k4[i]) + 2.0 * (k2[i] + k3[i])) * sixth


@primitive(_rk4_sum_scalar)
def rk4_sum(out, x, k1, k2, k3, k4, sixth):
    """``out[i] = x[i] + ((k1[i] + k4[i]) + 2 (k2[i] + k3[i])) sixth`` for every
    row i of ``out``: the RK4 step's weighted sum (see :func:`stage`)."""
    np.add(x, ((k1 + k4) + 2.0 * (k2 + k3)) * sixth, out=out)


def clamp(value, low, high):
    """``value`` held inside [low, high], for the kernels."""
    return np.minimum(np.maximum(value, low), high)


def take_column(dst, src, a):
    """``dst[k] = src[k, a]`` for every row k of ``dst``: aircraft a's column of
    a batch array copied into an array of its own, element by element. In a
    compiled loop run by several threads, a view of the column would update
    the batch array's reference count, which every thread shares (see
    :func:`rcam_bench.evaluation.advance.advance_columns`)."""
    for k in range(dst.shape[0]):
        dst[k] = src[k, a]


def put_column(dst, a, src):
    """``dst[k, a] = src[k]`` for every row k of ``src``: the inverse of :func:`take_column`."""
    for k in range(src.shape[0]):
        dst[k, a] = src[k]


take_column.inline = put_column.inline = True


_COMPILED: dict[str, object] = {}
_PRIMITIVES: dict[str, object] = {}
_STATE = {"cache_dir": None, "failure": None, "override": None, "misconfigured": False}


def kernel(func):
    """Register ``func`` as a kernel (one source, two backends); returns it unchanged."""
    _KERNELS[func.__name__] = func
    return func


kernel(clamp)
kernel(take_column)
kernel(put_column)


def default_backend() -> str:
    """The backend used unless told: the one :func:`use` set, else $RCAM_BENCH_BACKEND, else numba when installed."""
    if _STATE["override"] is not None:
        return _STATE["override"]
    name = os.environ.get("RCAM_BENCH_BACKEND", "auto")
    return resolve(name, source="RCAM_BENCH_BACKEND")


@contextlib.contextmanager
def use(name: str):
    """Make ``name`` the default backend inside the block (trim, linearisation,
    analysis and simulation alike)."""
    chosen = resolve(name)
    before = _STATE["override"]
    _STATE["override"] = chosen
    try:
        yield chosen
    finally:
        _STATE["override"] = before


def resolve(name: str | None, source: str = "--backend") -> str:
    """The backend to use for ``name`` ("auto", "numba", "numpy" or None for the default).

    Raises
    ------
    ParameterError: an unknown name, or "numba" asked for where numba is
        missing or cannot compile the kernels (the message names the
        numpy fallback).
    """
    if name is None:
        return default_backend()
    name = str(name).strip().lower()
    if name == "auto":
        if not _numba_usable() and _STATE["misconfigured"]:  # numba asked to run as it cannot: not a fallback
            raise ParameterError(f"{_STATE['failure']}, or use the numpy backend (the reference, slower: --backend "
                                 "numpy, or RCAM_BENCH_BACKEND=numpy)")
        return "numba" if _numba_usable() else "numpy"
    if name not in BACKENDS:
        raise ParameterError(f"{source} {name!r}: the backend is one of auto, numba, numpy")
    if name == "numba" and not _numba_usable():
        fallback = "use --backend numpy (the reference backend, slower)"
        fix = f", or {fallback}" if _STATE["misconfigured"] else \
            f"; {fallback} or install numba (pip install 'numba>=0.60')"
        raise ParameterError(f"{source} numba: {_STATE['failure']}{fix}")
    return name


def _numba_usable() -> bool:
    if _STATE["failure"] is None:
        try:
            import numba  # noqa: F401
        except Exception as exc:  # ImportError, or a numba that cannot load its LLVM
            _STATE["failure"] = f"numba cannot be imported ({type(exc).__name__}: {exc})"
        else:
            _STATE["failure"] = _threads_problem()
            _STATE["misconfigured"] = _STATE["failure"] != ""
    return _STATE["failure"] == ""


def _said(exc: BaseException) -> str:
    """An exception in a message: its type and the first line of what it says (numba's run to pages)."""
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text.splitlines()[0] if text else ''}"


def _threads_problem() -> str:
    """Why numba cannot start its threads in the threading layer $NUMBA_THREADING_LAYER names, with the fix,
    or "". A layer unknown to numba, or one that does not load here (tbb without TBB), had ended the first
    flight in numba's ValueError. Unset, numba takes a layer that loads, and nothing is started here."""
    layer = os.environ.get("NUMBA_THREADING_LAYER", "").strip()
    if not layer:
        return ""
    import numba

    try:
        numba.get_num_threads()  # starts the layer's threads, as the first parallel loop would
    except Exception as exc:  # noqa: BLE001 - numba's ValueError, or what the layer's library raises
        return (f"NUMBA_THREADING_LAYER={layer!r}: numba cannot start its threads ({_said(exc)}); "
                "unset it (numba then takes a layer that loads) or name one that loads here")
    return ""


class _Checked:
    """A compiled kernel as Python code calls it. numba compiles a kernel at
    its first call with new argument types; a failure there (numba's typing
    or lowering errors) becomes a :class:`ParameterError` that names the
    numpy fallback, instead of numba's traceback."""

    __slots__ = ("dispatcher", "name")

    def __init__(self, dispatcher, name: str):
        self.dispatcher, self.name = dispatcher, name

    def __call__(self, *args):
        try:
            return self.dispatcher(*args)
        except _numba_errors() as exc:
            raise ParameterError(
                f"numba cannot compile the kernel {self.name} ({_said(exc)}); use --backend numpy "
                "(the reference backend, slower) or set RCAM_BENCH_BACKEND=numpy") from exc
        except Exception as exc:
            if not _raised_by_numba_s_cache(exc):
                raise
            _drop_unreadable_cache(self.name, exc)  # once a process; a second time it raises
            return self(*args)  # compiled again (its failures named as any compilation's), and cached again


def _raised_by_numba_s_cache(exc: BaseException) -> bool:
    """Whether ``exc`` came out of numba's on-disk cache (reading or writing
    its files), not out of the kernel or its compilation."""
    tb = exc.__traceback__
    while tb is not None:
        if Path(tb.tb_frame.f_code.co_filename).parts[-3:] == ("numba", "core", "caching.py"):
            return True
        tb = tb.tb_next
    return False


def _drop_unreadable_cache(name: str, exc: BaseException) -> None:
    """The cached machine code could not be read (a file truncated or
    garbled on disk; numba's cache checks no content) or written (a full
    disk; the kernel compiled is already in memory): remove the cache's
    files, so that every kernel compiles and caches again, and say so once.
    numba's own error, which would end every later run the same way until
    someone found the folder, is not shown. A second failure, the cache
    still unreadable, is a :class:`ParameterError` naming the folder."""
    base = _STATE["cache_dir"]
    what = _said(exc)
    if base is None or _STATE.get("cache_dropped"):
        raise ParameterError(
            f"the compiled kernels' cache cannot be read or written ({what}, kernel {name}); remove the folder "
            f"{base or user_cache_dir() / 'numba'}, or use --backend numpy") from exc
    for entry in base.rglob("*"):
        if entry.suffix in (".nbi", ".nbc") and entry.is_file() and not entry.is_symlink():
            with contextlib.suppress(OSError):
                entry.unlink()
    _STATE["cache_dropped"] = True
    print(f"note: the compiled kernels' cache in {base} could not be used ({what}, kernel {name}); its files "
          "removed, compiling the kernels again (once, about 30 s)", file=sys.stderr, flush=True)


def _numba_errors():
    from numba.core.errors import NumbaError

    return NumbaError


_CHECKED: dict[str, _Checked] = {}


def kernel_input(a, dtype=float) -> np.ndarray:
    """``a`` as an input array of a compiled kernel is handed over: C-contiguous
    and writable (copied only when it is not). numba compiles a kernel anew
    for each layout and mutability it meets, 10-15 s for the plant loop on an
    empty cache, so inputs that callers hold as views, transposes or
    broadcasts reach it in one form."""
    return np.require(a, dtype, ["C", "W"])


def compiled(name: str):
    """The numba compilation of kernel ``name`` (compiled on first call, cached on disk).

    Raises
    ------
    ParameterError: numba is missing or fails to compile, naming the fallback
        (at the first call, when the compilation happens).
    """
    if name not in _CHECKED:
        _CHECKED[name] = _Checked(_dispatcher(name), name)
    return _CHECKED[name]


def _dispatcher(name: str):
    """numba's dispatcher of kernel ``name``, its references to other kernels
    pointing at their dispatchers (what compiled code calls)."""
    if name in _COMPILED:
        return _COMPILED[name]
    if not _numba_usable():
        raise ParameterError(f"the numba backend is unavailable: {_STATE['failure']}; use --backend numpy")
    import numba

    func = _KERNELS[name]
    env = dict(func.__globals__)
    for ref in _names(func.__code__):
        if ref in _KERNELS and env.get(ref) is _KERNELS[ref]:
            env[ref] = _dispatcher(ref)
        elif ref in _SCALAR_FORMS and env.get(ref) is _SCALAR_FORMS[ref][0]:
            if ref not in _PRIMITIVES:
                # Inlined like the code it stands for (an RK4 stage's loop was written in place).
                _PRIMITIVES[ref] = numba.njit(inline="always")(_SCALAR_FORMS[ref][1])
            env[ref] = _PRIMITIVES[ref]
        elif ref == "prange" and env.get(ref) is range:
            env[ref] = numba.prange
    clone = types.FunctionType(func.__code__, env, func.__name__, func.__defaults__, func.__closure__)
    clone.__module__, clone.__qualname__, clone.__doc__ = func.__module__, func.__qualname__, func.__doc__
    _cache_dir()
    parallel = getattr(func, "parallel", False)
    inline = "always" if getattr(func, "inline", False) else "never"
    try:
        jit = numba.njit(cache=_STATE["cache_dir"] is not None, parallel=parallel, inline=inline,
                         error_model="numpy")(clone)
    except Exception as exc:  # pragma: no cover - numba refusing at decoration
        raise ParameterError(f"numba cannot compile {name} ({exc}); use --backend numpy") from exc
    _COMPILED[name] = jit
    return jit


PARALLEL_WORK = 256
"""Aircraft-steps in one call below which the compiled loops run on one
thread: waking the pool costs more than it saves (a few aircraft). Above
it numba's OpenMP threads spin briefly between calls, which is what makes
many small parallel calls pay (measured: the default evaluation flies in
27-28 s with them spinning, 31-35 s with OMP_WAIT_POLICY=PASSIVE); where
several runs share a machine, give each NUMBA_NUM_THREADS=1."""


def threads_for(work: int) -> int:
    """Run the next compiled parallel loop on all of numba's threads, or one
    for small work; returns how many."""
    import numba

    want = 1 if work < PARALLEL_WORK else numba.config.NUMBA_NUM_THREADS
    key = (threading.get_ident(), want)  # numba's setting is per thread
    if _STATE.get("threads") != key:  # asking numba costs more than a small call's work
        numba.set_num_threads(want)
        _STATE["threads"] = key
    return want


def _names(code) -> set[str]:
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _names(const)
    return names


KERNEL_SOURCES = ("environment/dryden.py", "environment/windshear.py", "evaluation/advance.py",
                  "evaluation/path.py", "flightplan.py", "model/backend.py", "model/equations.py", "model/plant.py",
                  "model/trim.py")
"""The package's files that hold kernels, relative to it. The compiled
cache's folder is named by all of them, whichever a process has imported
when it first compiles: named by the kernels registered so far, a process
that had only trimmed and one that had flown wrote their machine code into
different folders, and each compiled what the other had cached."""


def _cache_dir():
    """Point numba's cache at a folder named by the kernels' sources and versions."""
    if _STATE["cache_dir"] is not None:
        return _STATE["cache_dir"]
    import numba
    import numpy

    package = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for source in KERNEL_SOURCES:
        digest.update((package / source).read_bytes())
    digest.update(f"{numba.__version__} {numpy.__version__} {sys.version}".encode())
    base = user_cache_dir() / "numba" / digest.hexdigest()[:16]
    try:
        base.mkdir(parents=True, exist_ok=True)
        probe = base / ".writable"
        probe.write_text("")
    except OSError:
        return None  # compile every run rather than fail
    numba.config.CACHE_DIR = str(base)
    _STATE["cache_dir"] = base
    # Each process that compiles touches its folder's probe (above): the folders of other sources unused a month go.
    remove_unused(base.parent.iterdir(), base, used_at=lambda p: (p / ".writable").stat().st_mtime)
    return base


UNUSED_FOR = 30 * 86400.0
"""A user-cache entry unused this long is removed when a new entry of its kind is written. [s]"""


def remove_unused(entries, keep: Path | None, used_at=lambda p: p.stat().st_mtime, now: float | None = None,
                  older_than: float = UNUSED_FOR) -> list[Path]:
    """Remove the ``entries`` (files or folders; never a symbolic link) other
    than ``keep`` last used (``used_at``) more than ``older_than`` seconds ago:
    in the cache, those of earlier versions of the sources, which nothing
    reads again. Returns those removed."""
    now = time.time() if now is None else now
    removed = []
    for entry in entries:
        try:
            if entry == keep or entry.is_symlink() or now - used_at(entry) < older_than:
                continue
            if entry.is_dir():
                shutil.rmtree(entry)
            else:
                entry.unlink()
            removed.append(entry)
        except OSError:
            continue
    return removed


def user_cache_dir() -> Path:
    """rcam-bench's user cache folder: $RCAM_BENCH_CACHE, else $XDG_CACHE_HOME/rcam-bench, else ~/.cache/rcam-bench."""
    if os.environ.get("RCAM_BENCH_CACHE"):
        return Path(os.environ["RCAM_BENCH_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rcam-bench"


def package_version() -> str:
    try:
        return importlib.metadata.version("rcam-bench")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - source tree
        return "0+unknown"
