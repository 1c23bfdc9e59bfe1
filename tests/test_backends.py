"""The two backends against each other: the same kernels, run by numpy over
rows and compiled by numba per aircraft, give the same physics; and an
aircraft's flight does not depend on the batch it flies in."""

from __future__ import annotations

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


def environment(n, seeds):
    steady = np.tile(np.array([[-8.0], [5.0], [0.0]]), (1, n))
    shear = Windshear(x_axis=2000.0, y_axis=0.0, course=0.0, circulation=np.where(np.arange(n) % 2, 20000.0, 0.0),
                      core_radius=300.0, spacing=1000.0, height=600.0)
    return Environment(n, steady_wind=steady, turbulence=DrydenTurbulence(seeds), windshear=shear)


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


def test_numba_missing_is_a_clear_error_naming_the_fallback(monkeypatch):
    monkeypatch.setitem(backend._STATE, "failure", "numba cannot be imported (ImportError: No module named 'numba')")
    with pytest.raises(ParameterError, match=r"use --backend numpy"):
        backend.resolve("numba")
    assert backend.resolve("auto") == "numpy"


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
