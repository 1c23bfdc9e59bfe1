"""Shares information between aircraft: rolls every aircraft on the batch's mean bank."""

import numpy as np


class Coupled:
    name = "coupled"

    def reset(self, n, info):
        self.n = n

    def step(self, t, m, r):
        inc = np.zeros((5, self.n))
        inc[0] = 1.0 * np.mean(m["phi"]) + 0.5 * m["p"]
        return inc
