"""Returns a malformed value from t >= at, chosen by ``kind``."""

import numpy as np


class BadOutput:
    name = "bad-output"

    def __init__(self, kind="nan", at=1.0, aircraft=None):
        self.kind, self.at, self.aircraft = kind, at, aircraft

    def reset(self, n, info):
        self.n = n

    def step(self, t, m, r):
        good = np.zeros((5, self.n))
        if t < self.at:
            return good
        if self.kind in ("nan", "inf"):
            bad = good.copy()
            cols = slice(None) if self.aircraft is None else self.aircraft
            bad[1, cols] = np.nan if self.kind == "nan" else np.inf
            return bad
        if self.kind == "shape":
            return np.zeros((self.n, 5))
        if self.kind == "dtype":
            return np.zeros((5, self.n), dtype=int)
        if self.kind == "complex":
            return np.zeros((5, self.n), dtype=complex)
        if self.kind == "list":
            return good.tolist()
        if self.kind == "none":
            return None
        if self.kind == "masked":  # one value masked: converted, it would fly as the 0 under its mask
            return np.ma.masked_array(good, mask=np.eye(5, self.n, dtype=bool) & (np.arange(5) == 1)[:, None])
        raise AssertionError(self.kind)
