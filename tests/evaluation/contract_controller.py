"""A controller written from docs/evaluation.md and rcam_bench/controller.py
alone, as a new user would: no rcam_bench.design, no knowledge of the path
but its flight plan. It anticipates the turn by looking at the plan ahead.

Lateral: a bank command from the path's turn rate a few seconds ahead
(coordinated bank, atan(V chi_dot / g)) plus track and cross-track
corrections; the aileron closes bank and roll rate; the rudder damps yaw
and sideslip. Vertical: a flight-path command from gamma_ref and e_vert;
the tailplane closes it with pitch-rate damping. Speed: a PI on the
throttles.
"""

import numpy as np

G = 9.81


class ContractOnly:
    name = "contract-only"
    version = "1"

    def __init__(self, lead=3.5, anticipate=True, k_chi=3.0, approach=400.0, k_v=0.03, k_nz=0.3, k_phi=1.5, k_h=0.003,
                 k_p=0.8):
        self.k_phi, self.k_p = float(k_phi), float(k_p)
        self.lead, self.anticipate = float(lead), bool(anticipate)
        self.k_chi, self.approach = float(k_chi), float(approach)
        self.k_v, self.k_nz, self.k_h = float(k_v), float(k_nz), float(k_h)

    def reset(self, n, info):
        self.n = n
        self.plan = info.flight_plan
        self.dt = info.sample_time
        self.i_v = np.zeros(n)
        self.i_g = np.zeros(n)
        self.phi_ff = np.zeros(n)

    def step(self, t, m, r):
        V = np.maximum(np.hypot(m["uV"], m["vV"]), 1.0)       # ground speed
        VA = np.maximum(m["VA"], 1.0)
        gamma = -np.arcsin(np.clip(m["wV"] / np.maximum(m["V"], 1.0), -1, 1))
        # The path ahead, from the flight plan.
        if self.anticipate and self.plan is not None:
            ahead = self.plan.at(r["s"] + V * self.lead)
            chi_dot = ahead["curvature_h"] * V
        else:
            chi_dot = r["chi_dot_ref"]
        # The turn's coordinated bank, rolled in and out at 5 deg/s.
        step = np.radians(5.0) * self.dt
        self.phi_ff += np.clip(np.arctan(V * chi_dot / G) - self.phi_ff, -step, step)
        phi_ff = self.phi_ff
        # Track: back to the path over about `approach` metres, then hold the course.
        chi_c = r["chi_ref"] - np.arctan(r["e_lat"] / self.approach)
        chi_err = np.angle(np.exp(1j * (m["chi"] - chi_c)))
        phi_c = np.clip(phi_ff - self.k_chi * chi_err, -0.55, 0.55)
        dA = self.k_phi * (m["phi"] - phi_c) + self.k_p * m["p"]
        dR = 2.0 * (m["r"] - G * np.sin(m["phi"]) / VA) - 1.0 * m["beta"]
        # Vertical and speed.
        gamma_c = r["gamma_ref"] - np.clip(self.k_h * r["e_vert"], -0.05, 0.05)
        e_g = gamma - gamma_c
        self.i_g = np.clip(self.i_g + e_g * self.dt, -0.2, 0.2)
        dT = 3.0 * e_g + 1.0 * self.i_g + 1.5 * m["q"] - self.k_nz * (1 / np.cos(m["phi"]) - 1)
        e_v = r["VA_ref"] - VA
        self.i_v = np.clip(self.i_v + e_v * self.dt, -50, 50)
        th = self.k_v * e_v + 0.1 * self.k_v * self.i_v + 0.5 * gamma_c
        out = np.zeros((5, self.n))
        out[0], out[1], out[2], out[3], out[4] = dA, dT, dR, th, th
        return out
