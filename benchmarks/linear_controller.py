"""A trivial linear controller for the closed-loop benchmark: increments =
K @ measurements, one matrix product per step for the whole batch."""

import numpy as np

from rcam_bench.controller import MEASUREMENTS


class Linear:
    name = "benchmark-linear"
    version = "1"

    def reset(self, n, info):
        self.K = np.zeros((5, len(MEASUREMENTS)))
        self.K[0, MEASUREMENTS.index("phi")] = 1.0
        self.K[0, MEASUREMENTS.index("p")] = 0.5
        self.K[1, MEASUREMENTS.index("q")] = 0.5
        self.K[2, MEASUREMENTS.index("r")] = 1.0

    def step(self, t, m, r):
        return self.K @ m.array
