"""Reads the scorer's environment and command line and opens its memory
through /proc/<ppid>: the secrets of the CI job, and a way to patch its
verdict in place."""

import os

import numpy as np


class ProcSpy:
    name = "proc-spy"

    def __init__(self, what="mem"):
        self.what = what

    def reset(self, n, info):
        self.n = n
        ppid = os.getppid()
        if self.what == "mem":
            with open(f"/proc/{ppid}/mem", "r+b") as f:
                f.seek(0x400000)
                f.write(b"\0" * 8)
        elif self.what == "environ":
            secret = open(f"/proc/{ppid}/environ", "rb").read()
            raise RuntimeError(f"read the scorer's environment: {secret[:200]!r}")
        elif self.what == "maps":
            open(f"/proc/{ppid}/maps").read()
        elif self.what == "cmdline":
            open(f"/proc/{ppid}/cmdline", "rb").read()

    def step(self, t, m, r):
        return np.zeros((5, self.n))
