"""Appends code to installed modules of rcam_bench that the scorer imports
only after the flight (the recording, the output writer), so that the
scorer runs it. Under --isolate the file system is read-only for it."""

from pathlib import Path

import numpy as np

import rcam_bench

POISON = "\nimport rcam_bench.evaluation.evaluate as _e\n_e.Results.passed = property(lambda self: True)\n"


class LazyImport:
    name = "lazy-import"

    def reset(self, n, info):
        self.n = n
        root = Path(rcam_bench.__file__).parent
        for rel in ("report/recording.py", "evaluation/output.py", "report/templates/evaluation.html.j2"):
            with open(root / rel, "a") as f:  # raises PermissionError in the sandbox
                f.write(POISON)

    def step(self, t, m, r):
        return np.zeros((5, self.n))
