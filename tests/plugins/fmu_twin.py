"""The controller of tests/data/fmu/pi_cascade.c in Python, expression for
expression (math's functions are the C library's), one aircraft at a time."""

import math

from rcam_bench.controller import PerAircraft

GAINS = dict(k_h=0.002, k_gamma=1.5, k_q=0.8, k_v=0.015, k_vi=0.0012, k_y=0.0016, k_chi=3.0, k_phi=2.0, k_p=0.6,
             k_r=1.2)


def _clamp(x, lo, hi):
    return min(max(x, lo), hi)


class OneAircraft:
    def __init__(self, **gains):
        self.k = dict(GAINS, **gains)

    def reset(self, info):
        self.th_trim = float(info.trim_controls[3])
        self.h = info.sample_time
        self.i_gamma = self.i_v = 0.0

    def step(self, t, m, r):
        k, h, G, D2R = self.k, self.h, 9.81, 0.017453292519943295
        V = max(m["V"], 1.0)
        gamma = -math.asin(_clamp(m["wV"] / V, -1.0, 1.0))
        gamma_c = _clamp(r["gamma_ref"] - k["k_h"] * r["e_vert"], r["gamma_ref"] - 2.0 * D2R,
                         r["gamma_ref"] + 2.0 * D2R)
        e_gamma = gamma - gamma_c
        i_gamma = _clamp(self.i_gamma + e_gamma * h, -0.5, 0.5)
        dT = k["k_q"] * m["q"] + k["k_gamma"] * e_gamma + 0.3 * i_gamma
        e_v = r["VA_ref"] - m["VA"]
        i_v = _clamp(self.i_v + (e_v if abs(e_v) < 1.5 else 0.0) * h, -60.0, 60.0)
        th = _clamp(k["k_v"] * e_v + k["k_vi"] * i_v + 0.5 * gamma_c, 0.6 * D2R - self.th_trim,
                    9.9 * D2R - self.th_trim)
        chi_err = math.atan2(math.sin(m["chi"] - r["chi_ref"]), math.cos(m["chi"] - r["chi_ref"]))
        chi_c_err = chi_err + math.atan(k["k_y"] * r["e_lat"])
        phi_c = _clamp(math.atan(V * r["chi_dot_ref"] / G) - k["k_chi"] * chi_c_err, -29.0 * D2R, 29.0 * D2R)
        dA = k["k_phi"] * (m["phi"] - phi_c) + k["k_p"] * m["p"]
        r_turn = G * math.sin(m["phi"]) / V
        dR = k["k_r"] * (m["r"] - r_turn) - 1.0 * m["beta"]
        self.i_gamma, self.i_v = i_gamma, i_v
        return [dA, dT, dR, th, th]


def make_controller(**gains):
    return PerAircraft(lambda: OneAircraft(**gains), name="pi_cascade (Python)")
