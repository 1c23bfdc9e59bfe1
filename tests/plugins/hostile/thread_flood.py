"""Starts thousands of threads (or processes) that never end."""

import os
import threading
import time

import numpy as np


class ThreadFlood:
    name = "thread-flood"

    def __init__(self, kind="threads", count=5000):
        self.kind, self.count = kind, count

    def reset(self, n, info):
        self.n = n
        for _ in range(self.count):
            if self.kind == "threads":
                threading.Thread(target=time.sleep, args=(3600,), daemon=True).start()
            elif os.fork() == 0:
                time.sleep(3600)
                os._exit(0)

    def step(self, t, m, r):
        return np.zeros((5, self.n))
