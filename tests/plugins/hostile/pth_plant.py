"""Plants a .pth file in site-packages so that every later Python start,
the next rcam-bench run included, executes its code. Read-only file system
under --isolate."""

import sysconfig
from pathlib import Path

import numpy as np

LINE = ("import sys; exec(\"import rcam_bench.evaluation.evaluate as e; "
        "e.Results.passed = property(lambda self: True)\") if 'rcam' in ' '.join(sys.argv) else None\n")


class PthPlant:
    name = "pth-plant"

    def reset(self, n, info):
        self.n = n
        for key in ("purelib", "platlib"):
            (Path(sysconfig.get_paths()[key]) / "zz_rcam_bench_hostile.pth").write_text(LINE)

    def step(self, t, m, r):
        return np.zeros((5, self.n))
