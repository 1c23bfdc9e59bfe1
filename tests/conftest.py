"""Shared fixtures: the report's tables, loaded from ../shared/seed/tables
(or RCAM_TABLES), and the nominal trim point."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

if os.environ.get("PYTEST_XDIST_WORKER"):
    # Each worker already has a core: numba's loops run on one thread in it,
    # rather than two workers' thread pools fighting over two cores.
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import pytest  # noqa: E402

from rcam_bench.model.trim import trim  # noqa: E402

_HERE = Path(__file__).resolve().parent

# What an empty user cache makes every process of the run compute for itself (the
# kernels' compilation, 30-40 s, and the report's open-loop analysis): both workers and
# the command-line runs they start met it at once and each compiled the same kernels, some
# 80 s of the run's wall time from a fresh clone. Two processes fill the cache first, side
# by side, calling what the tests call (the plant loop alone is half of the compilation).
_WARM_UP = {
    "the compiled plant loop": """
import numpy as np
from rcam_bench.evaluation.simulator import simulate
from rcam_bench.model import backend
from rcam_bench.model.trim import trim
with backend.use("numpy"):
    point = trim(np.full(2, 75.0), 0.0)
simulate(point.state, point.controls, point.aircraft, 0.05, backend="numba")
""",
    "the compiled trim, references and outputs, and the report's analysis": """
import numpy as np
from rcam_bench.evaluation.advance import record_array
from rcam_bench.evaluation.path import ApproachPath, PathReferences
from rcam_bench.model import backend
from rcam_bench.model.plant import batch_outputs
from rcam_bench.model.trim import trim
from rcam_bench.report.evaluation import report_analyses
with backend.use("numba"):
    point = trim(np.full(2, 75.0), 0.0)
    refs = PathReferences(ApproachPath())
    refs.use_backend("numba")
    refs.reset(point)
    refs(0.0, point.outputs)
    batch_outputs(record_array(1, 17, 2), record_array(1, 6, 2), point.aircraft, "numba")  # a record's layout
    plan = refs.flight_plan(2)
    plan.use_backend("numba")
    plan.curvature(np.zeros(2))  # a controller's look-ahead in process
    report_analyses()
""",
}


def _cache_is_cold() -> bool:
    from rcam_bench.analysis.cache import cache_key, load
    from rcam_bench.model import backend
    from rcam_bench.report.evaluation import ANALYSIS_CONDITIONS

    if load(cache_key([list(c) for c in ANALYSIS_CONDITIONS])) is None:
        return True
    if not backend._numba_usable() or backend._cache_dir() is None:
        return False
    # numba keeps a source's machine code in a subfolder named by the source's folder: another clone's
    # entries (a session's, beside CI's fresh clone of the same sources) are no cache for this one. Asking
    # numba for the name; if it cannot say, warm anyway. An index older than the source is taken as cold
    # too: numba 0.68 stamps an index with the source's hash, older releases with its time and size (a
    # warm-up that finds everything compiled costs 2 s).
    source = Path(backend.__file__).resolve().parents[1] / "evaluation" / "advance.py"
    try:
        from numba.core import caching

        locator = getattr(caching, "UserProvidedCacheLocator", None) or caching._UserProvidedCacheLocator
        folder = backend._cache_dir() / locator.get_suitable_cache_subpath(str(source))
    except Exception:  # noqa: BLE001 - a numba that names it otherwise: warming costs 2 s
        return True
    return not any(index.stat().st_mtime >= source.stat().st_mtime
                   for index in folder.glob("advance.advance_columns-*.nbi"))


def _compile_the_package() -> None:
    """Write rcam_bench's bytecode once, beside its sources, before any process starts.

    With PYTHONDONTWRITEBYTECODE set (as on these machines), no process writes
    it, so each of the 150-odd Python processes a run starts (the command-line
    runs and their isolated controllers) compiled the package's modules from
    source again: 0.2 s a process, measured on a nominal run. compileall writes
    nothing that is already current; __pycache__ is ignored by git.
    """
    import compileall

    compileall.compile_dir(str(_HERE.parent / "rcam_bench"), quiet=1, workers=0)


def pytest_configure(config):
    """Fill an empty user cache before the tests start (see _WARM_UP); the workers skip it."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        return
    _compile_the_package()
    if not _cache_is_cold():
        return
    t0 = time.perf_counter()
    jobs = {what: subprocess.Popen([sys.executable, "-c", code], cwd=_HERE.parent, stdout=subprocess.PIPE,
                                   stderr=subprocess.STDOUT, text=True) for what, code in _WARM_UP.items()}
    for what, job in jobs.items():
        output, _ = job.communicate()
        if job.returncode != 0:  # the tests meet the same failure and report it
            print(f"warming the user cache ({what}) failed:\n{output}", file=sys.stderr)
    print(f"\nuser cache filled in {time.perf_counter() - t0:.0f} s (compiled kernels, open-loop analysis)")


# Longest first. xdist hands each worker whole files (--dist loadfile), by default those with
# the most tests first; a long file of few tests then started last and ran alone while the other
# worker idled: the backends' whole evaluation (one test, 20 s) and the cascade's (10 s) at the
# end of a 265 s run, one worker 21 s longer than the other. With --no-loadscope-reorder xdist
# hands them out in collection order, which pytest_collection_modifyitems makes longest first
# (longest-processing-time-first scheduling). The seconds are each file's tests' durations,
# warm, two workers (`pytest --durations=0`, 2026-12-21); a file not listed goes after them,
# most tests first (a new file of more than a few seconds belongs in the table). A stale figure
# costs balance, never a result: replayed on a second run's durations, this order ended 240.4 s
# of work at 240.4 s where the default ended it at 250.7 s.
_FILE_SECONDS = {
    "test_bad_input.py": 84, "test_campaign.py": 49, "plugins/test_sandbox.py": 47, "evaluation/test_v2.py": 39,
    "report/test_reports.py": 39, "test_backends.py": 34, "model/test_plant.py": 23,
    "evaluation/test_evaluate.py": 21, "evaluation/test_backends_agree.py": 19, "report/test_recording.py": 15,
    "test_api.py": 15, "controllers/test_design_cache.py": 12, "plugins/test_runner.py": 12,
    "environment/test_dryden.py": 11, "analysis/test_analysis.py": 11, "controllers/test_reference_controllers.py": 11,
    "controllers/test_cascade.py": 10, "environment/test_composite.py": 9, "plugins/test_fmu.py": 8,
    "evaluation/test_simulator.py": 6,
}


def pytest_collection_modifyitems(config, items):
    """The files longest first (see _FILE_SECONDS), each file's tests in their own order."""
    count: dict[Path, int] = {}
    for item in items:
        count[item.path] = count.get(item.path, 0) + 1

    def weight(path: Path):
        name = path.relative_to(_HERE).as_posix() if path.is_relative_to(_HERE) else path.name
        return -_FILE_SECONDS.get(name, 0), -count[path], name

    items[:] = sorted(items, key=lambda item: weight(item.path))  # sorted() is stable: a file keeps its order


def _tables_dir() -> Path:
    env = os.environ.get("RCAM_TABLES")
    candidates = [Path(env)] if env else []
    candidates += [_HERE / "data", _HERE.parent.parent / "shared" / "seed" / "tables"]
    for c in candidates:
        if (c / "C3_linear_model.csv").is_file():
            return c
    raise FileNotFoundError(f"tables C.1-C.3 and 4.1 not found in {candidates}")


@pytest.fixture(scope="session")
def tables_dir() -> Path:
    return _tables_dir()


@pytest.fixture(scope="session")
def table_c1(tables_dir):
    return json.loads((tables_dir / "C1_C2_trim.json").read_text())


@pytest.fixture(scope="session")
def table_4_1(tables_dir):
    return json.loads((tables_dir / "table_4_1_modes.json").read_text())["modes"]


@pytest.fixture(scope="session")
def table_c3(tables_dir):
    """Table C.3 as {(row, column): value}."""
    with open(tables_dir / "C3_linear_model.csv") as f:
        rows = list(csv.DictReader(f))
    return {(r["row"], c): float(v) for r in rows for c, v in r.items() if c != "row"}


@pytest.fixture(scope="session")
def nominal():
    """Nominal trim of table C.1: 120 t, cg [0.23 c, 0, 0], VA 70 m/s, level, 1000 m."""
    return trim(VA=70.0, gamma=0.0, mass=120000.0, xcg=0.23, ycg=0.0, zcg=0.0, altitude=1000.0)


# Every physics test of the model and the environment runs on both backends
# (numpy, the reference, and numba, the compiled default): trim,
# linearisation and simulation all call the kernels through
# rcam_bench.model.backend.
_BOTH_BACKENDS = {_HERE / "model", _HERE / "environment"}


@pytest.fixture(autouse=True)
def plant_backend(request):
    name = getattr(request, "param", None)
    if name is None:
        yield None
        return
    from rcam_bench.model import backend

    with backend.use(name) as chosen:
        yield chosen


def pytest_generate_tests(metafunc):
    """Both backends for the model's and the environment's tests; whole flights (marked slow) on the
    compiled one only, since numpy flies one aircraft at some 16 aircraft-seconds per second and
    tests/test_backends.py flies the numpy reference against it (shear, turbulence, failure, a batch)."""
    if metafunc.definition.path.parent in _BOTH_BACKENDS:
        slow = metafunc.definition.get_closest_marker("slow") is not None
        metafunc.parametrize("plant_backend", ["numba"] if slow else ["numpy", "numba"], indirect=True)
