"""The two backends against each other: the same kernels, run by numpy over
rows and compiled by numba per aircraft, give the same physics; and an
aircraft's flight does not depend on the batch it flies in."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rcam_bench.environment import DrydenTurbulence, Environment, Windshear
from rcam_bench.errors import ParameterError
from rcam_bench.evaluation.simulator import fly, simulate
from rcam_bench.model import backend
from rcam_bench.model.equations import dynamics
from rcam_bench.model.parameters import DEG, Aircraft
from rcam_bench.model.plant import batch_outputs
from rcam_bench.model.trim import trim

ROOT = Path(__file__).resolve().parents[1]


def random_batch(n, seed=1):
    rng = np.random.default_rng(seed)
    x = np.empty((12, n))
    x[0:3] = rng.normal(0.0, 0.1, (3, n))
    x[3] = rng.uniform(-0.6, 0.6, n)
    x[4] = rng.uniform(-0.3, 0.3, n)
    x[5] = rng.uniform(-np.pi, np.pi, n)
    x[6] = rng.uniform(55.0, 95.0, n)
    x[7] = rng.normal(0.0, 4.0, n)
    x[8] = rng.uniform(-5.0, 15.0, n)   # alpha up to and past the lift curve's break
    x[9:11] = rng.normal(0.0, 1000.0, (2, n))
    x[11] = -rng.uniform(10.0, 1000.0, n)
    u = np.empty((11, n))
    u[0:3] = rng.uniform(-0.3, 0.3, (3, n))
    u[3:5] = rng.uniform(0.5 * DEG, 10.0 * DEG, (2, n))
    u[5:11] = rng.normal(0.0, 5.0, (6, n))
    ac = Aircraft.from_chord(mass=rng.uniform(100000, 150000, n), xcg=rng.uniform(0.15, 0.31, n),
                             ycg=rng.uniform(-0.03, 0.03, n), zcg=rng.uniform(0.0, 0.21, n))
    return x, u, ac


def test_derivatives_and_outputs_agree_to_1e12_on_random_states():
    x, u, ac = random_batch(2000)
    with backend.use("numpy"):
        xdot_np, y_np = dynamics(x, u, ac, outputs=True)
    with backend.use("numba"):
        xdot_nb, y_nb = dynamics(x, u, ac, outputs=True)
    assert np.all(np.isfinite(xdot_np))
    for a, b in ((xdot_np, xdot_nb), (y_np, y_nb)):
        scale = np.maximum(np.abs(a), 1e-3 * np.abs(a).max(axis=1, keepdims=True))
        assert np.max(np.abs(a - b) / scale) < 1e-12


def test_trim_residuals_agree_and_trims_are_equilibria_on_both_backends():
    """The trim equations are one kernel: its residuals agree across backends
    to 1e-12 on random unknowns, and each backend's trim is an equilibrium of
    the equations of motion it flies (the derivatives, not the residual the
    solver minimised)."""
    from rcam_bench.model.trim import _residual

    rng = np.random.default_rng(4)
    n = 500
    z = np.vstack([rng.uniform(-0.1, 0.25, n), rng.normal(0, 0.05, n), rng.uniform(-0.5, 0.5, n),
                   rng.uniform(-0.2, 0.3, n), rng.uniform(-np.pi, np.pi, n), rng.normal(0, 0.05, (3, n)),
                   rng.uniform(0.01, 0.15, n)])
    ac = Aircraft.from_chord(mass=rng.uniform(100000, 150000, n), xcg=rng.uniform(0.15, 0.31, n))
    args = (rng.uniform(60, 90, n), rng.uniform(-0.1, 0.05, n), rng.uniform(-np.pi, np.pi, n),
            rng.normal(0, 0.02, n), rng.normal(0, 6, (3, n)), rng.integers(0, 3, n))
    for lateral, th in (("zero_sideslip", None), ("zero_bank", None), ("zero_rudder", rng.uniform(0.02, 0.1, n))):
        with backend.use("numpy"):
            a = _residual(z, *args, lateral, ac, th)
        with backend.use("numba"):
            b = _residual(z, *args, lateral, ac, th)
        scale = np.maximum(np.abs(a), 1e-3 * np.abs(a).max(axis=1, keepdims=True))
        assert np.max(np.abs(a - b) / scale) < 1e-12
    for name in ("numpy", "numba"):
        with backend.use(name):
            point = trim(np.array([62.0, 75.0, 80.0]), np.array([0.0, -3.0 * DEG, -6.0 * DEG]), failed_engine=[0, 1, 0],
                         wind_e=np.array([[-5.0, 0.0, 3.0], [8.0, 0.0, -4.0], [0.0, 0.0, 0.0]]), track=1.0)
            xdot = dynamics(point.state, np.concatenate((point.controls, point.wind)), point.aircraft)
        assert np.max(np.abs(xdot[0:9])) < 1e-9


def test_path_references_agree_across_backends_and_follow_the_path():
    """The approach's references are one kernel (projection, plan lookup,
    references): numpy over rows and numba per aircraft agree to 1e-12
    along noisy flights over every segment, and on the path itself an
    aircraft sees no error and the plan's own point."""
    from rcam_bench.controller import REF
    from rcam_bench.evaluation.path import ApproachPath, PathReferences
    from rcam_bench.model.signals import Y

    path = ApproachPath()
    rng = np.random.default_rng(6)
    n = 40
    sources = {}
    for name in ("numpy", "numba"):
        src = PathReferences(path, 80.0)
        src.use_backend(name)
        src.reset(trim(np.full(n, 80.0), 0.0))
        sources[name] = src
    s = np.zeros(n)
    for k in range(420):
        s = s + rng.uniform(0.0, 90.0, n)
        x, y, _ = path.ground(s)
        h, _ = path.altitude(s)
        out = np.zeros((21, n))
        noise = 0.0 if k % 10 == 0 else 1.0
        out[Y["x"]], out[Y["y"]] = x + noise * rng.normal(0, 15, n), y + noise * rng.normal(0, 15, n)
        out[Y["z"]] = -(h + noise * rng.normal(0, 20, n))
        out[Y["uV"]], out[Y["vV"]] = rng.normal(70, 5, n), rng.normal(0, 10, n)
        a, b = sources["numpy"](0.0, out), sources["numba"](0.0, out)
        assert np.allclose(a, b, rtol=1e-12, atol=1e-9)
        if noise == 0.0:  # on the path: where it is, no error
            assert np.allclose(b[REF["s"]], s, atol=1e-6)
            assert np.max(np.abs(b[REF["e_lat"]])) < 1e-6 and np.max(np.abs(b[REF["e_vert"]])) < 1e-6
    assert sources["numba"].progress.max() > path.gate  # every segment flown


def environment(n, seeds):
    steady = np.tile(np.array([[-8.0], [5.0], [0.0]]), (1, n))
    shear = Windshear(x_axis=2000.0, y_axis=0.0, course=0.0, circulation=np.where(np.arange(n) % 2, 20000.0, 0.0),
                      core_radius=300.0, spacing=1000.0, height=600.0)
    return Environment(n, steady_wind=steady, turbulence=DrydenTurbulence(seeds), windshear=shear)


def test_each_primitive_s_batch_form_gives_its_per_aircraft_form_s_values_bit_for_bit():
    """A primitive's two forms (numpy over rows, numba per aircraft) are the same
    operations: the batch form equals the scalar form, run aircraft by aircraft in
    Python, exactly (the compiled one flies the same bits: the backends' flights)."""
    rng = np.random.default_rng(3)
    x, k1, k2, k3, k4 = (rng.normal(0.0, 50.0, (17, 6)) for _ in range(5))
    cases = {"stage": (x, 0.005, k1), "rk4_sum": (x, k1, k2, k3, k4, 0.01 / 6.0)}
    for name, args in cases.items():
        batch_form, scalar_form = backend._SCALAR_FORMS[name]
        batch = np.full((17, 6), np.nan)
        batch_form(batch, *args)
        per = np.full((17, 6), np.nan)
        for a in range(6):
            column = np.empty(17)
            scalar_form(column, *(v[:, a] if isinstance(v, np.ndarray) else v for v in args))
            per[:, a] = column
        assert np.array_equal(batch, per) and np.isfinite(batch).all(), name


def test_open_loop_flights_agree_in_wind_shear_and_turbulence():
    n = 4
    point = trim(np.full(n, 75.0), -3.0 * DEG, altitude=600.0, mass=np.linspace(100000, 150000, n))
    fail = np.array([[10.0, np.inf, 5.0, np.inf], [np.inf] * 4])
    inc = np.zeros((5, n))
    inc[1] = -0.5 * DEG
    runs = {}
    for name in ("numpy", "numba"):
        runs[name] = simulate(point.state, point.controls, point.aircraft, 30.0, increments=inc,
                              wind=environment(n, np.arange(n) + 7), engine_failure_time=fail, backend=name)
    a, b = runs["numpy"], runs["numba"]
    assert a.end_reason == b.end_reason
    scale = np.maximum(np.abs(a.states), 1.0)
    assert np.max(np.abs(a.states - b.states) / scale) < 1e-9
    assert np.max(np.abs(a.winds - b.winds)) < 1e-9
    assert np.any(a.winds[:, 3:] != 0.0) and np.any(a.failed[-1, 0])


class Hold:
    """Proportional bank and pitch hold with a step in the elevator at 2 s."""
    sample_time = 0.02

    def reset(self, n, info):
        self.n = n

    def step(self, t, m, r):
        inc = np.zeros((5, m.n))
        inc[0] = 1.0 * m["phi"] + 0.5 * m["p"]
        inc[1] = 2.0 * m["q"] - (0.5 * DEG if t >= 2.0 else 0.0)
        return inc


@pytest.mark.parametrize("name", ["numpy", "numba"])
def test_one_batch_equals_separate_flights_bit_for_bit(name):
    n = 5
    point = trim(np.linspace(70.0, 90.0, n), 0.0, mass=np.linspace(100000, 150000, n), altitude=800.0)
    delays = np.array([0.0, 0.1, 0.03, 0.5, 0.2])
    fail = np.array([[6.0, np.inf, np.inf, 3.0, np.inf], [np.inf, np.inf, 4.0, np.inf, np.inf]])
    t_final = np.array([12.0, 9.0, 12.0, 10.5, 7.0])
    seeds = np.arange(n) + 3
    batch = fly(point, Hold(), t_final, wind=environment(n, seeds), delays=delays, engine_failure_time=fail,
                backend=name)
    for i in range(n):
        env = environment(n, seeds)
        one = fly(point.take(i), Hold(), t_final[i], delays=delays[i], engine_failure_time=fail[:, [i]],
                  wind=Environment(1, steady_wind=env.steady_wind[:, [i]],
                                   turbulence=DrydenTurbulence(seeds[[i]]),
                                   windshear=Windshear(**{f: getattr(env.windshear, f)[[i]] for f in (
                                       "x_axis", "y_axis", "course", "circulation", "core_radius", "spacing",
                                       "height")})),
                  backend=name)
        k = batch.end_index[i] + 1
        assert one.end_index[0] + 1 == k
        np.testing.assert_array_equal(one.states[:k, :, 0], batch.states[:k, :, i])
        np.testing.assert_array_equal(one.winds[:k, :, 0], batch.winds[:k, :, i])


@pytest.mark.parametrize("record_every, with_environment", [(2, True), (1, True), (2, False)])
def test_the_outputs_the_compiled_loop_records_are_those_of_its_records_bit_for_bit(record_every, with_environment):
    """At a record per controller sample the compiled loop writes each record's outputs as it flies, copied from
    what it measured for the controller; they are the outputs of the recorded states in the recorded winds, as
    the records' own computation gives them, for aircraft flying, ended by their time limit or by a divergence.
    At more records than samples they are computed from the records afterwards."""
    pytest.importorskip("numba")
    n = 4
    point = trim(np.linspace(70.0, 85.0, n), 0.0, mass=np.linspace(100000, 150000, n), altitude=800.0)
    state = point.state.copy()
    state[3, 2], state[0, 2] = 80.0 * DEG, 0.6  # aircraft 2 rolls past 90 deg within a second: diverged
    t_final = np.array([6.0, 4.1, 6.0, 6.0])  # aircraft 1 ends at its time limit, its later records frozen
    wind = environment(n, np.arange(n) + 11) if with_environment else np.tile([[4.0], [-3.0], [1.0], [0], [0], [0]],
                                                                              n)
    rec = fly(point, Hold(), t_final, state=state, wind=wind, delays=np.array([0.0, 0.1, 0.0, 0.03]),
              engine_failure_time=np.array([[3.0, np.inf, np.inf, np.inf], [np.inf] * 4]),
              record_every=record_every, backend="numba")
    assert rec.end_reason[2].startswith("diverged") and rec.end_index[1] < rec.end_index[0]
    # Written while flying at a record per sample (Hold samples at 0.02 s), else computed from the records.
    assert (rec._outputs is not None) == (record_every == 2)
    again = batch_outputs(rec.states, rec.winds, rec.aircraft, "numba")
    np.testing.assert_array_equal(rec.outputs, again)
    scale = np.maximum(np.abs(again), 1.0)
    assert np.max(np.abs(batch_outputs(rec.states, rec.winds, rec.aircraft, "numpy") - again) / scale) < 1e-12
    if with_environment:
        assert np.any(rec.winds[:, 3:] != 0.0)


def test_numba_missing_is_a_clear_error_naming_the_fallback(monkeypatch):
    monkeypatch.setitem(backend._STATE, "failure", "numba cannot be imported (ImportError: No module named 'numba')")
    with pytest.raises(ParameterError, match=r"use --backend numpy"):
        backend.resolve("numba")
    assert backend.resolve("auto") == "numpy"


def _untypable(x):
    return x.no_such_attribute  # numba cannot type it: an array has no such attribute


def test_a_kernel_numba_fails_to_compile_is_a_clear_error_naming_the_fallback():
    pytest.importorskip("numba")
    backend.kernel(_untypable)
    try:
        with pytest.raises(ParameterError, match=r"numba cannot compile the kernel _untypable \(TypingError: .*\); "
                                                 r"use --backend numpy"):
            backend.compiled("_untypable")(np.zeros(3))
    finally:
        for table in (backend._KERNELS, backend._COMPILED, backend._CHECKED):
            table.pop("_untypable", None)


def test_every_kernel_of_the_package_is_in_a_file_that_names_the_compiled_cache():
    import importlib
    import pkgutil

    import rcam_bench

    for info in pkgutil.walk_packages(rcam_bench.__path__, "rcam_bench."):
        try:
            importlib.import_module(info.name)
        except ImportError:  # an extra that is not installed registers no kernel
            continue
    package = Path(rcam_bench.__file__).parent
    files = {str(Path(sys.modules[f.__module__].__file__).resolve().relative_to(package))
             for f in backend._KERNELS.values() if f.__module__.startswith("rcam_bench.")}
    assert len(files) > 5 and files <= set(backend.KERNEL_SOURCES), files - set(backend.KERNEL_SOURCES)


_CACHE_DIR_AFTER = """
import importlib, sys
importlib.import_module(sys.argv[1])
from rcam_bench.model import backend
print(backend._cache_dir())
"""


def test_the_compiled_cache_folder_does_not_depend_on_what_a_process_imported_first(tmp_path):
    """A process that only trims and one that flies share their compiled kernels."""
    env = dict(os.environ, RCAM_BENCH_CACHE=str(tmp_path))
    folders = {subprocess.run([sys.executable, "-c", _CACHE_DIR_AFTER, module], capture_output=True, text=True,
                              env=env, timeout=120, check=True).stdout.strip()
               for module in ("rcam_bench.model.trim", "rcam_bench.evaluation.evaluate")}
    assert len(folders) == 1 and str(tmp_path) in folders.pop()


_DERIVATIVES = """
import numpy as np
from rcam_bench.model import backend
from rcam_bench.model.equations import dynamics
from rcam_bench.model.trim import trim
with backend.use("numpy"):
    point = trim(np.array([70.0, 80.0]), 0.0)
with backend.use("numba"):
    print(dynamics(point.state + 0.01, np.concatenate((point.controls, point.wind)), point.aircraft).tobytes().hex())
"""


def _derivatives_run(cache: Path):
    return subprocess.run([sys.executable, "-c", _DERIVATIVES], capture_output=True, text=True,
                          env=dict(os.environ, RCAM_BENCH_CACHE=str(cache)), timeout=180)


@pytest.fixture(scope="module")
def compiled_once(tmp_path_factory):
    """A user cache that one run filled from empty (compiling the derivatives' kernel), and what it printed."""
    pytest.importorskip("numba")
    cache = tmp_path_factory.mktemp("compiled-once")
    first = _derivatives_run(cache)
    assert first.returncode == 0 and first.stderr == "", first.stderr[-2000:]
    assert sorted(cache.rglob("*.nbc")), "the run compiled into the empty cache"
    return cache, first


@pytest.mark.parametrize("damage", ["machine code truncated", "index overwritten"])
def test_an_unreadable_compiled_cache_is_compiled_again_with_one_note(tmp_path, compiled_once, damage):
    """numba's cache checks no content: a cached kernel truncated or garbled
    on disk made every later run end in numba's traceback. Now the run
    compiles again (the same numbers, to the bit), says so in one line, and
    leaves a cache the next run reads silently."""
    shutil.copytree(compiled_once[0], tmp_path, dirs_exist_ok=True)  # each damage on its own copy

    def run():
        return _derivatives_run(tmp_path)

    first = compiled_once[1]
    suffix = ".nbc" if damage.startswith("machine") else ".nbi"
    damaged = sorted(tmp_path.rglob(f"*{suffix}"))
    assert damaged
    for f in damaged:
        f.write_bytes(f.read_bytes()[:100] if suffix == ".nbc" else b"not numba's index" * 10)
    second = run()
    assert second.returncode == 0, second.stderr[-2000:]
    assert second.stdout == first.stdout
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("note: the compiled kernels' cache in ") \
        and "could not be used" in lines[0] and "compiling the kernels again" in lines[0], second.stderr[-2000:]
    third = run()
    assert third.returncode == 0 and third.stderr == "" and third.stdout == first.stdout, third.stderr[-2000:]


def test_a_cache_that_stays_unreadable_is_one_line_naming_the_folder_and_other_errors_pass_through(
        tmp_path, monkeypatch, capsys):
    """The recovery runs once a process: a cache still failing after its
    files went is a ParameterError naming the folder and the numpy
    fallback; an exception that did not come out of numba's cache (the
    kernel's own) is not caught."""
    from rcam_bench.errors import ParameterError

    ns = {}
    exec(compile("def load(): raise EOFError('Ran out of input')", str(Path("site", "numba", "core", "caching.py")),
                 "exec"), ns)
    calls = []

    def unreadable(*args):
        calls.append(args)
        ns["load"]()

    (tmp_path / "model_1").mkdir()
    (tmp_path / "model_1" / "equations.rates_columns-1.py311.nbi").write_bytes(b"garbled")
    monkeypatch.setitem(backend._STATE, "cache_dir", tmp_path)
    monkeypatch.setitem(backend._STATE, "cache_dropped", False)
    with pytest.raises(ParameterError, match=r"^the compiled kernels' cache cannot be read or written \(EOFError: "
                       r"Ran out of input, kernel k\); remove the folder .*, or use --backend numpy$"):
        backend._Checked(unreadable, "k")(1.0)
    assert len(calls) == 2 and not list(tmp_path.rglob("*.nbi"))
    assert capsys.readouterr().err.count("note: the compiled kernels' cache in") == 1

    def own_error(*args):
        raise ValueError("the kernel's own")

    monkeypatch.setitem(backend._STATE, "cache_dropped", False)
    with pytest.raises(ValueError, match="the kernel's own"):
        backend._Checked(own_error, "k")(1.0)
    assert backend._STATE["cache_dropped"] is False


def test_cli_without_numba_exits_2_in_one_line_and_auto_falls_back(tmp_path):
    fake = tmp_path / "numba"
    fake.mkdir()
    (fake / "__init__.py").write_text("raise ImportError('numba is broken here')\n")
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    cmd = [sys.executable, "-m", "rcam_bench.cli"]
    bad = subprocess.run(cmd + ["evaluate", str(ROOT / "controllers/classical.py"), "--backend", "numba", "--out",
                                str(tmp_path / "out")], capture_output=True, text=True, env=env, timeout=120, cwd=ROOT)
    assert bad.returncode == 2
    lines = bad.stderr.strip().splitlines()
    assert len(lines) == 1 and "numba" in lines[0] and "--backend numpy" in lines[0], bad.stderr
    ok = subprocess.run(cmd + ["trim", "--va", "75"], capture_output=True, text=True, env=env, timeout=120, cwd=ROOT)
    assert ok.returncode == 0, ok.stderr


@pytest.mark.parametrize("layer", ["bogus", "tbb"])
def test_a_threading_layer_numba_cannot_start_is_one_line_naming_the_fix_before_anything_flies(tmp_path, layer):
    """NUMBA_THREADING_LAYER naming a layer numba does not know, or one that does not load (tbb without TBB,
    as here), had ended the first flight in numba's traceback. It is bad input, said when the backend is
    chosen (auto too: numba asked to run as it cannot is not a reason to fall back quietly); the numpy
    backend runs with it set."""
    pytest.importorskip("numba")
    if layer == "tbb":
        try:
            import tbb  # noqa: F401
            pytest.skip("TBB is installed: the layer loads")
        except ImportError:
            pass
    env = {**os.environ, "NUMBA_THREADING_LAYER": layer}
    env.pop("RCAM_BENCH_BACKEND", None)
    cmd = [sys.executable, "-m", "rcam_bench.cli"]
    for args in (["trim", "--va", "75"], ["evaluate", str(ROOT / "controllers/template.py"), "--backend", "numba",
                                          "--scenario", "altitude-step", "--no-report", "--no-rerun", "--out",
                                          str(tmp_path / "out")]):
        bad = subprocess.run(cmd + args, capture_output=True, text=True, env=env, timeout=120, cwd=tmp_path)
        lines = bad.stderr.strip().splitlines()
        assert bad.returncode == 2 and len(lines) == 1, bad.stderr[-2000:]
        assert f"NUMBA_THREADING_LAYER={layer!r}: numba cannot start its threads" in lines[0], lines[0]
        assert "--backend numpy" in lines[0] and "Traceback" not in bad.stderr
        assert not (tmp_path / "out").exists()
    ok = subprocess.run(cmd + ["trim", "--va", "75"], capture_output=True, text=True, timeout=120, cwd=tmp_path,
                        env={**env, "RCAM_BENCH_BACKEND": "numpy"})
    assert ok.returncode == 0 and "VA" in ok.stdout, ok.stderr[-2000:]


def test_the_compiled_plant_loop_is_one_compilation_for_every_batch_size_and_wind():
    """numba compiles a kernel anew for each array layout it is handed (10-15 s
    for the plant loop on an empty cache): one aircraft or many, with or
    without an environment, the loop is handed the same layouts."""
    pytest.importorskip("numba")
    for n, with_environment in ((1, False), (3, False), (1, True), (4, True)):
        point = trim(np.full(n, 75.0), 0.0)
        wind = Environment(n, steady_wind=np.tile([[3.0], [-2.0], [0.0]], n)) if with_environment else None
        record = simulate(point.state, point.controls, point.aircraft, 0.05, wind=wind, backend="numba")
        assert np.isfinite(record.states).all()
    signatures = backend._dispatcher("advance_columns").signatures
    assert len(signatures) == 1, signatures
