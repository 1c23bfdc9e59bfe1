import numpy as np


class Alpha:
    def reset(self, n, info):
        self.n = n

    def step(self, t, m, r):
        return np.zeros((5, self.n))


class Beta(Alpha):
    pass
