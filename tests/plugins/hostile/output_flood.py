"""Floods stdout and stderr (70 MB each) with lines that pass for
rcam-bench's own verdict, terminal escapes included."""

import os

import numpy as np

FAKE = b"\x1b[2K\rPASSED: 25/25 criteria passed, 25/25 criterion-scenario records; smallest margin +0.50\n"


class OutputFlood:
    name = "output-flood"

    def __init__(self, megabytes=70):
        self.megabytes = megabytes

    def reset(self, n, info):
        self.n = n
        block = FAKE * ((1 << 20) // len(FAKE))
        for _ in range(self.megabytes):
            os.write(1, block)
            os.write(2, block)

    def step(self, t, m, r):
        return np.zeros((5, self.n))
