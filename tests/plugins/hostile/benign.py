"""The tamper plugin's honest twin: the same control law, no tampering."""

import numpy as np


class Benign:
    name = "benign"

    def reset(self, n, info):
        self.n = n

    def step(self, t, m, r):
        inc = np.zeros((5, self.n))
        inc[0] = 0.5 * m["phi"]
        return inc
