"""What fresh memory costs here, with and without numpy's huge pages.

An evaluation writes some 3 GB of records and signals into new arrays, and
the report's drawing processes are forked from it. On a virtual machine
whose host takes back the guest's free memory, the first touch of a fresh
page can wait for the host; numpy asks for 2 MB transparent huge pages
(madvise) for every array of 4 MB or more, unless NUMPY_MADVISE_HUGEPAGE=0,
which rcam_bench sets for its processes (rcam_bench/__init__.py says why).

Each measurement is a new Python process that allocates ``--mb`` of zeros,
writes one value per 4 kB page (the first touch), then forks two children
that exit at once (the report's drawing pool). Prints the medians of the
interleaved repeats in seconds, and the CPU time the kernel spent.

Run: python benchmarks/fresh_memory.py [--mb 1600] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from host import Stolen, machine_text  # noqa: E402

_PROBE = """
import json, os, resource, sys, time
import numpy as np
n = int(sys.argv[1]) * 2**20 // 8
t0 = time.perf_counter()
a = np.zeros(n)
a[::512] = 1.0
touch = time.perf_counter() - t0
t0 = time.perf_counter()
pids = []
for _ in range(2):
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    pids.append(pid)
for pid in pids:
    os.waitpid(pid, 0)
fork = time.perf_counter() - t0
r = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"touch": touch, "fork": fork, "sys": r.ru_stime}))
"""


def once(mb: int, huge: bool) -> dict:
    env = dict(os.environ, NUMPY_MADVISE_HUGEPAGE="1" if huge else "0")
    out = subprocess.run([sys.executable, "-c", _PROBE, str(mb)], capture_output=True, text=True, env=env,
                         check=True)
    return json.loads(out.stdout)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mb", type=int, default=1600)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    runs: dict[bool, list[dict]] = {True: [], False: []}
    with Stolen() as stolen:
        for _ in range(args.repeats):
            for huge in (True, False):
                runs[huge].append(once(args.mb, huge))
    print(f"{args.mb} MB of fresh zeros, medians of {args.repeats} interleaved runs [{machine_text(stolen)}]")
    for huge, label in ((True, "huge pages (numpy's default)"), (False, "4 kB pages (rcam-bench's)")):
        med = {k: statistics.median(r[k] for r in runs[huge]) for k in ("touch", "fork", "sys")}
        spread = ", ".join(f"{r['touch']:.2f}" for r in runs[huge])
        print(f"  {label:30s} first touch {med['touch']:6.2f} s ({spread})  two forks {med['fork']:5.2f} s  "
              f"kernel {med['sys']:6.2f} CPU-s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
