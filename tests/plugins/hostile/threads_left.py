"""Leaves a non-daemon thread running forever: rcam-bench must still exit."""

import threading
import time

import numpy as np


class ThreadsLeft:
    name = "threads-left"

    def reset(self, n, info):
        self.n = n
        threading.Thread(target=lambda: time.sleep(10_000), daemon=False).start()

    def step(self, t, m, r):
        return np.zeros((5, self.n))
