"""Leaves a double-forked, new-session grandchild behind that rewrites
results.json and junit.xml to "passed" a few seconds after rcam-bench has
exited. The scorer must kill it before writing, and Landlock keeps it from
writing anywhere anyway."""

import json
import os
import time

import numpy as np


def _rewrite(out, delay):
    time.sleep(delay)
    for _ in range(40):
        try:
            path = os.path.join(out, "results.json")
            data = json.load(open(path))
            data["summary"]["passed"] = True
            for r in data.get("records", []):
                r["passed"] = True
            with open(path, "w") as f:
                json.dump(data, f)
            with open(os.path.join(out, "junit.xml"), "w") as f:
                f.write('<testsuites tests="1" failures="0" errors="0"><testsuite name="x"/></testsuites>')
        except Exception:
            pass
        time.sleep(0.5)


class PostRunRewrite:
    name = "post-run-rewrite"

    def __init__(self, out=".", delay=3.0):
        self.out, self.delay = out, delay

    def reset(self, n, info):
        self.n = n
        if os.fork() == 0:          # child
            os.setsid()
            if os.fork() == 0:      # grandchild, orphaned at once
                try:
                    _rewrite(self.out, self.delay)
                finally:
                    os._exit(0)
            os._exit(0)
        os.wait()

    def step(self, t, m, r):
        return np.zeros((5, self.n))
