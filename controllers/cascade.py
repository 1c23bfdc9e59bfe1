"""A cascaded path-following autopilot and autothrottle: a working example.

It follows the evaluation's path with the measurements the contract gives
(q, nz, wV, V, VA, chi, phi, beta, p, r; pitch attitude and heading are
not measured) and the path's references and feed-forwards:

- vertical: altitude error -> flight-path command around the path's
  gamma_ref (with its gamma_dot_ref feed-forward) -> tailplane, with a
  pitch-rate damper and an integrator on the flight-path error;
- speed: throttles on the airspeed error (PI), with a feed-forward of the
  commanded flight-path angle (a steeper descent needs less thrust);
- lateral: cross-track error -> ground-track command -> bank command (plus
  the coordinated bank of the path's turn rate) -> aileron with a roll-rate
  damper; rudder as a yaw damper around the yaw rate of a coordinated turn
  at the current bank, plus a sideslip integrator, which also trims out an
  engine failure.

Every loop was sized by hand from the time constants of the RCAM's modes
(inner loops about three times faster than the loop around them); none is
tuned to the criteria. It is a readable starting point and an honest
baseline, not a controller that passes the evaluation.
"""

import numpy as np

from rcam_bench.controller import BaseController

G = 9.81


class Cascade(BaseController):
    name = "cascade"
    version = "0.1"
    sample_time = 0.02

    def __init__(self, k_h=0.002, k_hi=5e-5, k_gamma=1.5, k_gamma_i=0.3, k_q=0.8,
                 k_v=0.015, k_vi=0.0012, k_y=0.0016, k_chi=3.0, k_phi=2.0, k_p=0.6,
                 k_r=1.2, k_beta=1.0, k_beta_i=0.3):
        self.k = dict(k_h=k_h, k_hi=k_hi, k_gamma=k_gamma, k_gamma_i=k_gamma_i, k_q=k_q, k_v=k_v, k_vi=k_vi,
                      k_y=k_y, k_chi=k_chi, k_phi=k_phi, k_p=k_p, k_r=k_r, k_beta=k_beta, k_beta_i=k_beta_i)

    def reset(self, n, info):
        super().reset(n, info)
        self.i_h = np.zeros(n)
        self.i_gamma = np.zeros(n)
        self.i_v = np.zeros(n)
        self.i_beta = np.zeros(n)

    def step(self, t, m, r):
        k, dt = self.k, self.info.sample_time
        V = np.maximum(m["V"], 1.0)
        gamma = -np.arcsin(np.clip(m["wV"] / V, -1.0, 1.0))
        # Vertical: altitude -> flight path -> tailplane (positive dT pitches nose down).
        e_h = r["e_vert"]
        self.i_h = np.clip(self.i_h + np.where(np.abs(e_h) < 5.0, e_h, 0.0) * dt, -200.0, 200.0)
        gamma_c = r["gamma_ref"] - k["k_h"] * e_h - k["k_hi"] * self.i_h
        gamma_c = np.clip(gamma_c, r["gamma_ref"] - np.radians(2.0), r["gamma_ref"] + np.radians(2.0))
        e_gamma = gamma - gamma_c
        self.i_gamma = np.clip(self.i_gamma + e_gamma * dt, -0.5, 0.5)
        # Feed-forwards: the path's pitch-over, and the extra lift of a banked turn
        # (nz = 1/cos(phi) needs about -0.12 rad of tailplane per unit of extra nz).
        extra_nz = 1.0 / np.cos(np.clip(m["phi"], -1.2, 1.2)) - 1.0
        dT = k["k_q"] * m["q"] + k["k_gamma"] * e_gamma + k["k_gamma_i"] * self.i_gamma \
            - 2.0 * r["gamma_dot_ref"] - 0.12 * extra_nz
        # Speed: throttles, with the flight-path feed-forward of a 120 t aircraft.
        e_v = r["VA_ref"] - m["VA"]
        # Integrate only near the reference: a large step is flown on the
        # proportional path and the throttle's rate limit, without windup.
        self.i_v = np.clip(self.i_v + np.where(np.abs(e_v) < 1.5, e_v, 0.0) * dt, -60.0, 60.0)
        th = k["k_v"] * e_v + k["k_vi"] * self.i_v + 0.5 * gamma_c
        # Lateral: cross track -> track -> bank -> aileron (positive dA rolls left).
        chi_err = np.angle(np.exp(1j * (m["chi"] - r["chi_ref"])))
        chi_c_err = chi_err + np.arctan(k["k_y"] * r["e_lat"])
        phi_c = np.arctan(V * r["chi_dot_ref"] / G) - k["k_chi"] * chi_c_err
        phi_c = np.clip(phi_c, -np.radians(29.0), np.radians(29.0))
        dA = k["k_phi"] * (m["phi"] - phi_c) + k["k_p"] * m["p"]
        # Rudder: yaw damper about the turn's yaw rate, sideslip integrator
        # (positive dR yaws the nose left).
        self.i_beta = np.clip(self.i_beta + m["beta"] * dt, -1.0, 1.0)
        r_turn = G * np.sin(m["phi"]) / V  # the yaw rate of a coordinated turn at this bank
        dR = k["k_r"] * (m["r"] - r_turn) - k["k_beta"] * m["beta"] - k["k_beta_i"] * self.i_beta
        inc = np.empty((5, m.n))
        inc[0], inc[1], inc[2], inc[3], inc[4] = dA, dT, dR, th, th
        return inc
