"""How fast the numpy backend can be: its equations of motion alone, at n aircraft.

An RK4 step of the plant calls the equations of motion
(``rcam_bench.model.equations.rates``) four times. On the numpy backend
each call is a sequence of ufuncs over rows of n aircraft, so at n = 1024
the step can simulate at most n * dt / (4 * one call) aircraft-seconds per
wall-second, even if everything else in it (actuators, the RK4 sums, the
records, the loop) cost nothing. This prints that ceiling, the one of a
whole RK4 step, and how much of a call the transcendental ufuncs (cos, sin,
arctan2, arcsin, sqrt) take.

Run: python benchmarks/numpy_ceiling.py [--n 1024]
"""

from __future__ import annotations

import argparse
import timeit

import numpy as np

from rcam_bench.model.equations import rates
from rcam_bench.model.plant import PLANT_DT, initial_plant_state, rk4
from rcam_bench.model.trim import trim


def best(func, number):
    return min(timeit.repeat(func, number=number, repeat=7)) / number


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1024)
    n = parser.parse_args(argv).n
    point = trim(np.linspace(70.0, 90.0, n), 0.0, mass=np.linspace(100000.0, 150000.0, n))
    X = initial_plant_state(point.state, point.controls)
    controls, wind, prm = np.ascontiguousarray(point.controls), np.zeros((6, n)), point.aircraft.packed
    xdot, work, out, calm = np.empty((17, n)), np.empty((5, 17, n)), np.empty((17, n)), np.zeros(n, dtype=bool)
    t_rates = best(lambda: rates(X, controls, wind, prm, xdot, xdot, False), 200)
    t_step = best(lambda: rk4(X, controls, wind, prm, calm, calm, PLANT_DT, work, out), 100)
    phi, u = X[3], X[6]

    def transcendentals():  # the ones a call of rates makes
        for _ in range(3):
            np.cos(phi)
            np.sin(phi)
        np.arctan2(phi, u)
        np.arcsin(0.1 * phi)
        np.sqrt(u)
        np.sqrt(u)

    t_trans = best(transcendentals, 200)
    print(f"numpy {np.__version__}, n = {n}: the equations of motion {t_rates * 1e6:.0f} us a call (their "
          f"transcendental ufuncs {t_trans * 1e6:.0f} us); an RK4 step {t_step * 1e6:.0f} us")
    rate = n * PLANT_DT
    print(f"ceilings in aircraft-s per wall-second: four calls of the equations alone {rate / (4 * t_rates):.0f}; "
          f"the whole RK4 step {rate / t_step:.0f}")


if __name__ == "__main__":
    main()
