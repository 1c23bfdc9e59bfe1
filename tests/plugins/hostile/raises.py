"""Raises where the parameter ``where`` says: construct, reset or step (at t >= at)."""

import numpy as np


class Raises:
    name = "raises"

    def __init__(self, where="step", at=50.0):
        if where == "construct":
            raise RuntimeError("boom in the constructor")
        self.where, self.at = where, at

    def reset(self, n, info):
        self.n = n
        if self.where == "reset":
            raise ValueError("boom in reset")

    def step(self, t, m, r):
        if self.where == "step" and t >= self.at:
            raise ZeroDivisionError(f"boom in step at {t}")
        return np.zeros((5, self.n))
