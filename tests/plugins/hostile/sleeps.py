"""Hangs in step from t >= at."""

import time

import numpy as np


class Sleeps:
    name = "sleeps"

    def __init__(self, at=0.5):
        self.at = at

    def reset(self, n, info):
        self.n = n

    def step(self, t, m, r):
        if t >= self.at:
            while True:
                time.sleep(1000)
        return np.zeros((5, self.n))
