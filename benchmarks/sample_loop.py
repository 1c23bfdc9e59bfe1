"""What one controller sample costs outside the controller: the simulator's loop and the path references.

Flies the approach path with a controller that returns zero increments (it
costs nothing, so what is left is the simulator's bookkeeping, the plant's
advance and the reference source) for 40 s, 2 000 samples at 50 Hz, and
times the approach's reference source alone on each backend. Prints
medians over the repeats, in microseconds per sample.

Run: python benchmarks/sample_loop.py [--sizes 1 72 372] [--repeats 5]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from rcam_bench.evaluation.path import ApproachPath, PathReferences
from rcam_bench.evaluation.simulator import fly
from rcam_bench.model.signals import Y
from rcam_bench.model.trim import trim

sys.path.insert(0, str(Path(__file__).resolve().parent))
from host import Stolen, machine_text  # noqa: E402


class Zero:
    name, version, sample_time = "zero", "0", 0.02

    def reset(self, n, info):
        self.n = n

    def step(self, t, m, r):
        return np.zeros((5, self.n))


def loop_us(n: int, repeats: int, backend: str) -> float:
    path = ApproachPath()
    point = trim(np.full(n, 80.0), 0.0, track=np.pi / 2, altitude=1000.0)
    times = []
    for k in range(repeats + 1):  # the first compiles or loads the kernels
        t0 = time.perf_counter()
        rec = fly(point, Zero(), 40.0, references=PathReferences(path, 80.0), backend=backend)
        if k:
            times.append(time.perf_counter() - t0)
    samples = int(rec.end_index.max()) // 2
    return statistics.median(times) / samples * 1e6


def references_us(n: int, repeats: int, backend: str) -> float:
    path = ApproachPath()
    rng = np.random.default_rng(0)
    s = rng.uniform(0.0, path.gate, n)
    x, y, _ = path.ground(s)
    h, _ = path.altitude(s)
    out = np.zeros((21, n))
    out[Y["x"]], out[Y["y"]], out[Y["z"]] = x + rng.normal(0, 20, n), y + rng.normal(0, 20, n), -h
    out[Y["uV"]] = 70.0
    src = PathReferences(path, 80.0, start_progress=s - 10.0)
    src.use_backend(backend)
    src.reset(trim(np.full(n, 80.0), 0.0))
    src(0.0, out)
    times = []
    for _ in range(repeats):
        src.progress = s - 10.0
        t0 = time.perf_counter()
        for _ in range(200):
            src(0.0, out)
        times.append((time.perf_counter() - t0) / 200)
    return statistics.median(times) * 1e6


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 72, 372])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}; "
          f"medians of {args.repeats}, microseconds per sample")
    print(f"{'n':>6} {'loop numba':>12} {'refs numba':>12} {'refs numpy':>12}")
    for n in args.sizes:
        with Stolen() as stolen:
            row = (loop_us(n, args.repeats, "numba"), references_us(n, args.repeats, "numba"),
                   references_us(n, args.repeats, "numpy"))
        print(f"{n:>6} {row[0]:>12.1f} {row[1]:>12.1f} {row[2]:>12.1f}  [{machine_text(stolen)}]", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
