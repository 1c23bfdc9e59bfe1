"""Open-loop plant throughput: aircraft-seconds simulated per wall-second.

Flies batches of n trimmed aircraft open loop (RK4 at 0.01 s, states
recorded every step, the same `rcam_bench.model.plant.simulate` the rest
of the package uses) with a small tailplane and aileron doublet so that
the actuators and the lift curve do real work, and prints the median of
several repeats for each n. Run: python benchmarks/plant_throughput.py
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from rcam_bench.model.parameters import DEG
from rcam_bench.evaluation.simulator import simulate
from rcam_bench.model.trim import trim


def doublet(n):
    def increments(t):
        inc = np.zeros((5, n))
        s = 1.0 if (t % 4.0) < 2.0 else -1.0
        inc[0] = 0.5 * DEG * s
        inc[1] = 0.5 * DEG * s
        return inc

    return increments


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 16384])
    parser.add_argument("--sim-seconds", type=float, default=None, help="simulated time per run (default: scaled to n)")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    print(f"{'n':>7} {'sim s':>6} {'median wall s':>14} {'aircraft-s / wall-s':>20} {'min..max':>22}")
    for n in args.sizes:
        t_sim = args.sim_seconds or (20.0 if n <= 64 else 5.0 if n <= 1024 else 1.0)
        tr = trim(np.linspace(70.0, 90.0, n), 0.0, mass=np.linspace(100000.0, 150000.0, n))
        rates = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            simulate(tr.state, tr.controls, tr.aircraft, t_sim, dt=0.01, increments=doublet(n))
            wall = time.perf_counter() - t0
            rates.append(n * t_sim / wall)
        rates = np.array(rates)
        med = np.median(rates)
        print(f"{n:>7} {t_sim:>6.1f} {n * t_sim / med:>14.3f} {med:>20.0f} {rates.min():>10.0f}..{rates.max():<10.0f}")


if __name__ == "__main__":
    main()
