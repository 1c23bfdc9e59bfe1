"""Template controller: holds the wings level and the trim. Copy it to start.

It shows the whole contract and nothing more. Every 0.02 s rcam-bench calls
``step`` with the measurements and references of every aircraft in the
batch (arrays of shape (n,), by name) and expects the increments of
[dA, dT, dR, TH1, TH2] over each aircraft's trim controls, in radians, as
an array of shape (5, n).

This one only damps the aircraft: a roll attitude hold on the aileron, a
yaw damper on the rudder and a pitch damper on the tailplane. It does not
follow the path, so it passes no tracking criterion; it is a starting
point, not a solution.

Signs (RCAM report, table 2.2): a positive aileron rolls left (Cl_dA =
-0.6), a positive rudder yaws left (Cn_dR = -0.63), a positive tailplane
pitches the nose down (Cm_dT = -2.87).

Run it: ``rcam-bench check controllers/template.py``.
"""

import numpy as np

from rcam_bench.controller import BaseController


class WingsLevel(BaseController):
    name = "template-wings-level"
    version = "1.0"
    sample_time = 0.02  # seconds; must be a multiple of 0.01

    def __init__(self, k_phi=1.0, k_p=0.5, k_r=1.0, k_q=0.5):
        # Gains in rad of surface per rad (or rad/s) of attitude (or rate).
        self.k_phi, self.k_p, self.k_r, self.k_q = k_phi, k_p, k_r, k_q

    def reset(self, n, info):
        super().reset(n, info)  # keeps self.n and self.info
        # info.trim_controls is (5, n): the trim every increment is added to.
        # Keep per-aircraft state in arrays of shape (n,), never shared.

    def step(self, t, measurements, references):
        m = measurements
        inc = np.zeros((5, m.n))
        inc[0] = self.k_phi * m["phi"] + self.k_p * m["p"]   # dA: level the wings
        inc[1] = self.k_q * m["q"]                            # dT: damp the pitch rate
        inc[2] = self.k_r * m["r"]                            # dR: damp the yaw rate
        # inc[3], inc[4]: throttles stay at trim.
        return inc
