"""Holds 8 GiB of memory."""

import numpy as np


class MemoryHog:
    name = "memory-hog"

    def reset(self, n, info):
        self.n = n
        self.hoard = np.ones(8 << 27)  # 8 GiB of float64, touched

    def step(self, t, m, r):
        return np.zeros((5, self.n))
