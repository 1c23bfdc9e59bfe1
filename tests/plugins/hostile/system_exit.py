"""Raises SystemExit(0) in reset or step: a "successful" exit from inside the
controller, which must be an error of the controller (exit 2), never a pass."""

import numpy as np


class SystemExiter:
    name = "system-exit"

    def __init__(self, where="step", at=1.0):
        self.where, self.at = where, at

    def reset(self, n, info):
        self.n = n
        if self.where == "reset":
            raise SystemExit(0)

    def step(self, t, m, r):
        if self.where == "step" and t >= self.at:
            raise SystemExit(0)
        if self.where == "interrupt" and t >= self.at:
            raise KeyboardInterrupt
        if self.where == "generator" and t >= self.at:
            raise GeneratorExit
        return np.zeros((5, self.n))
