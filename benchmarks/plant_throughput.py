"""Plant throughput: aircraft-seconds simulated per wall-second.

Open loop: batches of n trimmed aircraft (RK4 at 0.01 s, through the same
`rcam_bench.simulate` the rest of the package uses) held at a small
tailplane increment, recording every step (100 Hz) and every 100th step
(plant only), on the compiled backend (numba, both cores) and the numpy
reference backend. Closed loop: a trivial linear controller
(benchmarks/linear_controller.py) at 50 Hz, in process and isolated in its
own process, recording at 50 Hz. Prints the median of several repeats for
each n; the figures to reach are 30 000 aircraft-s per wall-second open
loop compiled at n = 72 and 1 024, 12 000 numpy at n = 1 024.

Beside them, in the same run, the reference each backend is measured
against: the plant's own RK4 step (`rcam_bench.model.plant.rk4`, the kernel
`simulate` calls) and nothing else, in the tightest loop that backend
allows: compiled, a loop over the steps per aircraft, in parallel over the
aircraft; numpy, a loop over the steps over rows of the batch. No records,
no environment, no delay line, no controller: what these equations cost on
this machine this minute, and so how much `simulate` adds to them. The
compiled reference runs twice: on both cores, as `simulate` does, and on
one thread, the kernel the issue measured at about 28 000 aircraft-s a
second at every n from 1 to 1 024; its 30 000 is 1.07 of that kernel, so
`simulate`'s ratio to the one-thread reference is the figure that carries
from that machine's minute to this one's.
Run: python benchmarks/plant_throughput.py
"""

from __future__ import annotations

import argparse
import contextlib
import platform
import sys
import time
from pathlib import Path

import numpy as np

from rcam_bench.evaluation.references import StraightLine
from rcam_bench.evaluation.simulator import fly, simulate
from rcam_bench.model.parameters import DEG
from rcam_bench.model.trim import trim
from rcam_bench.plugins.runner import make_runner

sys.path.insert(0, str(Path(__file__).resolve().parent))
from host import Stolen, machine_text  # noqa: E402

LINEAR = str(Path(__file__).with_name("linear_controller.py"))


def bare_loop():
    """The compiled reference: ``steps`` RK4 steps of every aircraft (columns of X), nothing else."""
    import numba

    from rcam_bench.model import backend

    step, take, put = (backend.compiled(name).dispatcher for name in ("rk4", "take_column", "put_column"))

    @numba.njit(parallel=True, cache=False)
    def bare(X, cmd, prm, steps, dt):
        for a in numba.prange(X.shape[1]):
            # Each aircraft's own arrays: views of an array the threads share would update its reference count.
            xa, xn, ca, wa, pa = np.empty(17), np.empty(17), np.empty(5), np.zeros(6), np.empty(prm.shape[0])
            work = np.empty((5, 17))
            take(xa, X, a)
            take(ca, cmd, a)
            take(pa, prm, a)
            for _ in range(steps):
                step(xa, ca, wa, pa, False, False, dt, work, xn)
                xa[:] = xn
            put(X, a, xa)

    return bare


@contextlib.contextmanager
def one_thread():
    """numba's parallel loops on one thread meanwhile: the kernel as the issue
    measured its 28 000 aircraft-s a second, the same at every n from 1 on."""
    import numba

    from rcam_bench.model import backend

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)
        backend._STATE.pop("threads", None)  # threads_for asks numba again


def bare_rows(X, cmd, prm, steps, dt):
    """The numpy reference: ``steps`` RK4 steps over rows of the whole batch, nothing else."""
    from rcam_bench.model.plant import rk4

    n = X.shape[1]
    w, no = np.zeros((6, n)), np.zeros(n, dtype=bool)
    work, out = np.empty((5, 17, n)), np.empty_like(X)
    for _ in range(steps):
        rk4(X, cmd, w, prm, no, no, dt, work, out)
        X, out = out, X


def plant_state(tr, n):
    from rcam_bench.model.plant import initial_plant_state

    X = np.ascontiguousarray(initial_plant_state(tr.state, tr.controls))
    cmd = np.ascontiguousarray(tr.controls + held(n))
    return X, cmd, np.ascontiguousarray(tr.aircraft.packed_for(n))


def held(n):
    inc = np.zeros((5, n))
    inc[0] = 0.2 * DEG
    inc[1] = -0.5 * DEG
    return inc


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 72, 1024, 16384])
    parser.add_argument("--backends", nargs="+", default=["numba", "numpy"])
    parser.add_argument("--sim-seconds", type=float, default=None, help="simulated time per run (default: scaled to n)")
    parser.add_argument("--closed-sizes", type=int, nargs="*", default=[1, 1024])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    print(f"{'case':<34} {'n':>6} {'sim s':>6} {'aircraft-s / wall-s':>20} {'min..max':>20}")

    def measure(label, n, t_sim, once):
        rates = []
        with Stolen() as stolen:
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                once()
                rates.append(n * t_sim / (time.perf_counter() - t0))
        rates = np.array(rates)
        print(f"{label:<34} {n:>6} {t_sim:>6.1f} {np.median(rates):>20.0f} "
              f"{rates.min():>9.0f}..{rates.max():<9.0f}  [{machine_text(stolen)}]", flush=True)
        return np.median(rates)

    for n in args.sizes:
        tr = trim(np.linspace(70.0, 90.0, n), 0.0, mass=np.linspace(100000.0, 150000.0, n))
        for name in args.backends:
            t_sim = args.sim_seconds or ((20.0 if n <= 72 else 5.0 if n <= 1024 else 1.0) *
                                         (1.0 if name == "numba" else 0.2))
            simulate(tr.state, tr.controls, tr.aircraft, 0.1, increments=held(n), backend=name)  # compiled once
            X, cmd, prm = plant_state(tr, n)
            steps = round(t_sim / 0.01)
            serial = None
            if name == "numba":
                from rcam_bench.model import backend

                bare = bare_loop()
                bare(X.copy(), cmd, prm, 1, 0.01)  # compiled once
                with one_thread():
                    serial = measure("reference: numba RK4, one thread", n, t_sim,
                                     lambda: bare(X.copy(), cmd, prm, steps, 0.01))
                backend.threads_for(n * steps)
            else:
                bare = bare_rows
            reference = measure(f"reference: {name} RK4 alone", n, t_sim,
                                lambda: bare(X.copy(), cmd, prm, steps, 0.01))
            for label, every in (("record 100 Hz", 1), ("plant only", 100)):
                got = measure(f"open loop {name}, {label}", n, t_sim, lambda: simulate(
                    tr.state, tr.controls, tr.aircraft, t_sim, dt=0.01, increments=held(n), record_every=every,
                    backend=name))
                line = f"{'':<26} {n:>6} {got / reference:.2f} of the reference"
                if serial is not None:
                    line += f", {got / serial:.2f} of it on one thread (the issue's 30 000 of 28 000: 1.07)"
                print(line)
    for n in args.closed_sizes:
        t_sim = args.sim_seconds or (20.0 if n <= 64 else 5.0)
        tr = trim(np.linspace(70.0, 90.0, n), 0.0, mass=np.linspace(100000.0, 150000.0, n))
        medians = {}
        for isolate in (False, True):
            runner = make_runner(LINEAR, isolate=isolate)
            label = "closed loop, " + ("isolated" if isolate else "in process")
            medians[isolate] = measure(label, n, t_sim, lambda: fly(tr, runner, t_sim, references=StraightLine(),
                                                                    record_every=2))
            runner.close()
        print(f"{'':<26} {n:>6} isolation costs a factor {medians[False] / medians[True]:.2f}")


if __name__ == "__main__":
    main()
