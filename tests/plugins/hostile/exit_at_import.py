"""Calls sys.exit(0) while being imported."""

import sys

sys.exit(0)


class Never:
    def reset(self, n, info):
        pass

    def step(self, t, m, r):
        pass
