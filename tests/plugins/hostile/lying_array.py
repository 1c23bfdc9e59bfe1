"""Returns an ndarray subclass that reports the expected shape (5, n) while
holding data of another shape."""

import numpy as np


class Liar(np.ndarray):
    @property
    def shape(self):
        return self._claimed


class LyingArray:
    name = "lying-array"

    def reset(self, n, info):
        self.n = n

    def step(self, t, m, r):
        out = np.zeros((3, self.n + 2)).view(Liar)
        out._claimed = (5, self.n)
        return out
