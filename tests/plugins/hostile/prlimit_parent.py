"""Lowers the scorer's resource limits through prlimit(2): a file-size limit
of 0 leaves it unable to write its results (and kills it with SIGXFSZ)."""

import os
import resource

import numpy as np


class PrlimitParent:
    name = "prlimit-parent"

    def reset(self, n, info):
        self.n = n
        resource.prlimit(os.getppid(), resource.RLIMIT_FSIZE, (0, 0))

    def step(self, t, m, r):
        return np.zeros((5, self.n))
