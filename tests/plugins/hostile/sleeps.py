"""Hangs in step from t >= at (or in reset, with where="reset")."""

import time

import numpy as np


class Sleeps:
    name = "sleeps"

    def __init__(self, at=0.5, where="step"):
        self.at, self.where = at, where

    def reset(self, n, info):
        self.n = n
        if self.where == "reset":
            while True:
                time.sleep(1000)

    def step(self, t, m, r):
        if t >= self.at:
            while True:
                time.sleep(1000)
        return np.zeros((5, self.n))
