"""An affine controller, u = W (x - offset) / scale + b: a policy of the features
at the sample, which ONNX can hold (``python controllers/affine.py out.onnx``
writes it; docs/toolchains.md).

It is a linearised cascade (bank from the track and cross-track errors,
flight path from the vertical error, airspeed on the throttles, a yaw
damper) with no integrators and no state: a steady wind or an engine
failure leaves a steady error, so it flies the path but does not pass the
evaluation. The weights are held in float32, as the ONNX model holds them,
so the Python class and its export compute with the same numbers; the
export's float32 arithmetic agrees with this class to about 1e-6 rad.
"""

import numpy as np

from rcam_bench.controller import MEASUREMENTS, REFERENCES, BaseController

FEATURES = ("q", "wV", "VA", "chi", "phi", "beta", "p", "r", "VA_ref", "e_vert", "e_lat", "chi_ref", "gamma_ref",
            "chi_dot_ref")
OFFSET = np.array([0, 0, 80.0, np.pi / 2, 0, 0, 0, 0, 80.0, 0, 0, np.pi / 2, 0, 0])
SCALE = np.array([0.1, 5.0, 5.0, 0.2, 0.2, 0.05, 0.1, 0.05, 5.0, 10.0, 50.0, 0.2, 0.05, 0.02])


def _weights():
    """W in the physical features (5, 14): rows dA, dT, dR, TH1, TH2."""
    f = {k: i for i, k in enumerate(FEATURES)}
    W = np.zeros((5, len(FEATURES)))
    k_phi, k_p, k_chi, k_y = 1.2, 0.6, 1.0, 0.0016
    # dA = k_phi (phi - phi_c) + k_p p, phi_c = (80/g) chi_dot_ref - k_chi (chi - chi_ref + k_y e_lat)
    W[0, f["phi"]], W[0, f["p"]] = k_phi, k_p
    W[0, f["chi_dot_ref"]] = -k_phi * 80.0 / 9.81
    W[0, f["chi"]], W[0, f["chi_ref"]], W[0, f["e_lat"]] = k_phi * k_chi, -k_phi * k_chi, k_phi * k_chi * k_y
    # dT = k_q q + k_gamma (gamma - gamma_c), gamma = -wV / 80, gamma_c = gamma_ref - k_h e_vert
    k_q, k_gamma, k_h = 0.8, 1.5, 0.002
    W[1, f["q"]], W[1, f["wV"]], W[1, f["gamma_ref"]], W[1, f["e_vert"]] = k_q, -k_gamma / 80.0, -k_gamma, k_gamma * k_h
    # dR = k_r r - beta
    W[2, f["r"]], W[2, f["beta"]] = 1.2, -1.0
    # TH = k_v (VA_ref - VA) + 0.5 gamma_c
    for row in (3, 4):
        W[row, f["VA_ref"]], W[row, f["VA"]] = 0.015, -0.015
        W[row, f["gamma_ref"]], W[row, f["e_vert"]] = 0.5, -0.5 * k_h
    return W


W_PHYSICAL = _weights()
W_SCALED = (W_PHYSICAL * SCALE).astype(np.float32)  # what the model holds, in the scaled features
BIAS = np.array([0.0, 0.0, 0.0, 0.002, 0.002], dtype=np.float32)


class Affine(BaseController):
    name = "affine"
    version = "1"

    def step(self, t, m, r):
        every = np.concatenate([m.array, r.array])
        x = every[[(MEASUREMENTS + REFERENCES).index(k) for k in FEATURES]]
        return W_SCALED.astype(np.float64) @ ((x - OFFSET[:, None]) / SCALE[:, None]) + BIAS.astype(np.float64)[:, None]


def export(path):
    """Write this controller as an ONNX policy (needs rcam-bench[onnx])."""
    from rcam_bench.plugins.onnx_policy import export_affine

    return export_affine(path, W_SCALED, BIAS, FEATURES, OFFSET, SCALE, name="affine", version="1")


if __name__ == "__main__":
    import sys

    print(export(sys.argv[1] if len(sys.argv) > 1 else "affine.onnx"))
