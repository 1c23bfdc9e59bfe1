"""Drawing the report's figures on every core.

Each figure is an independent job (a callable that returns its PNG); a
report's 40 of them are matplotlib's Python, one core each. On Linux they
are drawn by a pool of forked processes, which inherit the flights and the
scorer's signals without copying them, and send back only the PNGs; the
report is the same bytes whichever process drew a figure, and in the order
of the jobs. Elsewhere, on one core, or when the pool breaks (a child killed
for memory), they are drawn here, one after another.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import warnings
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

_JOBS: list = []


def workers() -> int:
    """Processes to draw with: the cores this process may use, at most 4."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    return max(1, min(4, cores))


def _child() -> None:
    # numba's OpenMP runtime does not survive a fork: any physics a figure
    # asks for in the child runs on the numpy backend (figures read records).
    os.environ["RCAM_BENCH_BACKEND"] = "numpy"
    # A Ctrl-C reaches every process of the terminal's group: the run says once what it does.
    from rcam_bench import interrupts

    interrupts.silence()


def _draw(i: int) -> str:
    return _JOBS[i]()


def render(jobs, processes: int | None = None, meanwhile=None) -> list[str]:
    """Run every job (a callable returning a figure's PNG as text); returns their results in order.

    ``meanwhile``, if given, is called once in this process while the pool
    draws (the recording is written so), or after the jobs when they are
    drawn here. If it raises, or a signal interrupts the wait, the figures
    not yet started are cancelled."""
    global _JOBS
    jobs = list(jobs)
    n = workers() if processes is None else processes
    if n <= 1 or len(jobs) < 2 or sys.platform != "linux" or "fork" not in multiprocessing.get_all_start_methods():
        return _here(jobs, meanwhile)
    _JOBS = jobs
    ran = False
    try:
        with warnings.catch_warnings():
            # Python >= 3.12 warns that forking a threaded process may deadlock: the children
            # only draw, and numba's threads are not used in them (see _child).
            warnings.simplefilter("ignore", DeprecationWarning)
            with ProcessPoolExecutor(min(n, len(jobs)), mp_context=multiprocessing.get_context("fork"),
                                     initializer=_child) as pool:
                # The first submit forks every process, before ``meanwhile`` starts any thread here.
                futures = [pool.submit(_draw, i) for i in range(len(jobs))]
                try:
                    if meanwhile is not None:
                        ran = True
                        meanwhile()
                    return [f.result() for f in futures]
                except BaseException:  # an error, a signal (KeyboardInterrupt): no figure more is started
                    pool.shutdown(wait=True, cancel_futures=True)
                    raise
    except BrokenProcessPool:
        return _here(jobs, None if ran else meanwhile)
    finally:
        _JOBS = []


def _here(jobs, meanwhile) -> list[str]:
    out = [job() for job in jobs]
    if meanwhile is not None:
        meanwhile()
    return out
