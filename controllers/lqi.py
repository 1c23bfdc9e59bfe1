"""An LQ controller with integral action, designed on rcam-bench's own linear model.

How to design against the tool's models, in one file:

1. ``rcam_bench.design.plant(linear_model(80 m/s, 120 t))``: the RCAM
   linearised at the evaluation's condition, with the actuator and engine
   lags in series (15 states), discretised at the controller's 50 Hz with
   ``control.c2d``.
2. Integral action: four integrators, on e_vert, airspeed, e_lat and
   sideslip (as many as the inputs: tailplane, throttles, aileron,
   rudder), so a steady disturbance (a wind, an engine failure, another
   mass) leaves no steady error.
3. ``control.dlqr`` on the augmented plant, with Bryson weights: each
   state and input weighted by one over the square of the deviation
   accepted (below).
4. Pitch attitude and heading are not measured, so the state comes from
   a steady-state Kalman filter (``control.dlqe``) on the measured q, nz,
   VA, beta, p, r, phi, the track and flight-path angles relative to the
   path, and the path errors; its process noise enters where gusts do
   (the model's body-axis wind inputs).
5. Feed-forward: the trims of the same model on a glide path and in a
   rate-one turn give the state and controls the path asks for; the
   controller regulates the deviation from them, with the turn
   anticipated from the flight plan (``design.PathPreview``) and the
   windshear handled on the autothrottle (``design.ShearSpeedTarget``).

Signals are deviations from the level trim at 80 m/s; path quantities
(track and flight-path angle, e_lat, e_vert) are relative to the path.
A reset reads the design from the user cache, computed once per version of
this file and of rcam-bench (``design.cached_design``).
``python controllers/lqi.py`` prints the closed-loop poles and the loop
margins at the evaluation's four loop groups.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

from rcam_bench import design as D
from rcam_bench.controller import BaseController
from rcam_bench.evaluation.path import coordinated_bank
from rcam_bench.model.parameters import DEG
from rcam_bench.model.trim import trim

if TYPE_CHECKING:  # imported by the design, which a reset reads from the cache (flight_design)
    import control

VA_DESIGN = 80.0
MASS_DESIGN = 120e3
DT = 0.02

MEASURED = ("q", "nz", "VA", "beta", "p", "r", "phi", "chi", "gamma", "e_lat", "e_vert")
"""Design-plant outputs the filter uses (V is left out: in a steady wind it
is not the airspeed, and the linear model is of calm air)."""
INTEGRATED = ("e_vert", "VA", "e_lat", "beta")

# Bryson weights: the deviation accepted of each state, integral and input.
STATE_SCALE = {
    "p": 5 * DEG, "q": 3 * DEG, "r": 3 * DEG, "phi": 10 * DEG, "theta": 3 * DEG, "psi": 3 * DEG,
    "u_b": 0.7, "v_b": 0.7, "w_b": 1.0, "y_e": 3.0, "z_e": 2.0,
}
INTEGRAL_SCALE = {"e_vert": 10.0, "VA": 4.0, "e_lat": 40.0, "beta": 5 * DEG}
INPUT_SCALE = {"dA": 5 * DEG, "dT": 2 * DEG, "dR": 6 * DEG, "TH": 1.0 * DEG}
# Kalman filter: gust intensity per body axis [m/s] and measurement noise.
GUST = 1.0
STATE_NOISE = 1e-3
NOISE = {"q": 0.1 * DEG, "nz": 0.005, "VA": 0.1, "beta": 0.1 * DEG, "p": 0.1 * DEG, "r": 0.1 * DEG,
         "phi": 0.1 * DEG, "chi": 0.1 * DEG, "gamma": 0.1 * DEG, "e_lat": 0.5, "e_vert": 0.5}

ROLL_RATE = 5 * DEG          # roll rate of the turn feed-forward [rad/s]
LEAD = 4.0                   # turn anticipation [s]
ERROR_CLIP = {"e_vert": 15.0, "e_lat": 30.0, "VA": 4.0}  # path errors the regulator sees at most
INTEGRATE_WITHIN = {"e_vert": 5.0, "e_lat": 8.0, "VA": 1.5}  # integrate these errors only when this small
TH_MIN, TH_MAX = 0.55 * DEG, 9.8 * DEG
TURN_RATE = -3 * DEG         # the evaluation's turn: rate one, to the left [rad/s]
GLIDE = -6 * DEG


@dataclass
class Design:
    K: np.ndarray             # (4, 15 + 4): state and integral feedback
    A: np.ndarray             # discrete plant
    B: np.ndarray
    C: np.ndarray
    L: np.ndarray             # Kalman gain (predictor form)
    K_turn: np.ndarray        # the same, designed in the rate-one turn
    A_turn: np.ndarray
    B_turn: np.ndarray
    C_turn: np.ndarray
    L_turn: np.ndarray
    x_glide: np.ndarray
    x_turn: np.ndarray
    u_glide: np.ndarray       # reference inputs [dA, dT, dR, TH], deviations
    u_turn: np.ndarray
    y_glide: np.ndarray       # reference measurements (MEASURED), deviations
    y_turn: np.ndarray
    y_level: np.ndarray       # level trim's absolute measurements
    poles: np.ndarray | None = None
    poles_turn: np.ndarray | None = None
    plant: control.StateSpace | None = None  # the continuous design plant the gains were computed on

    @functools.cached_property
    def margins(self) -> list:
        """Loop margins of the level-flight design (:func:`_margins`), computed
        when asked, not at every reset: they do not change the gains, and
        cost seconds of frequency responses. tests/controllers checks them."""
        return _margins(self.plant, self.K, self.A, self.B, self.C, self.L)

    def scheduled(self, f):
        """(K, A, B, C, L) per aircraft, blended linearly between level (f = 0)
        and the rate-one turn (f = 1); arrays with a trailing axis of size n."""
        out = []
        for a, b in ((self.K, self.K_turn), (self.A, self.A_turn), (self.B, self.B_turn), (self.C, self.C_turn),
                     (self.L, self.L_turn)):
            out.append(a[:, :, None] + (b - a)[:, :, None] * f[None, None, :])
        return out

    def table(self) -> str:
        lines = ["closed-loop poles (continuous equivalents, rad/s):"]
        lam = np.log(self.poles.astype(complex)) / DT
        lines += [f"  {z.real: .4f} {z.imag:+.4f}j" for z in sorted(lam, key=lambda z: (z.real, z.imag))]
        for m in self.margins:
            lines.append(f"{m.loop:10s} gain x{m.gain_low:.3f} .. x{m.gain_high:.3f}  phase {m.phase:5.1f} deg at "
                         f"{m.crossover:.3f} rad/s  delay {m.delay:.3f} s")
        return "\n".join(lines)


def _reference(point, level) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(states, inputs, measurements) of a trim as deviations from the level trim,
    path-relative: theta less the path's gamma, heading and position zero."""
    rigid = {s: float(point.state[i, 0] - level.state[i, 0]) for i, s in enumerate(
        ("p", "q", "r", "phi", "theta", "psi", "u_b", "v_b", "w_b", "x_e", "y_e", "z_e"))}
    rigid["theta"] -= float(point.output("gamma")[0])
    rigid["psi"] = float(point.output("psi")[0] - point.output("chi")[0])  # heading less track
    rigid["y_e"] = rigid["z_e"] = 0.0
    c = point.controls[:, 0] - level.controls[:, 0]
    u = np.array([c[0], c[1], c[2], c[3]])
    x = np.concatenate(([rigid[s] for s in D.RIGID_STATES], u))
    y = np.array([float(point.output(n)[0] - level.output(n)[0]) if n in ("q", "nz", "VA", "beta", "p", "r", "phi")
                  else 0.0 for n in MEASURED])
    return x, u, y


def _point(VA, mass, turn_rate):
    """LQI and Kalman gains on the linear model about one trim (northbound)."""
    import control

    model = D.linear_model(VA=VA, mass=mass, turn_rate=turn_rate)
    plant = D.plant(model)
    sel = D.rows(MEASURED, D.OUTPUTS)
    pd = control.c2d(D.static(sel) * plant, DT, method="zoh")
    A, B, C = np.asarray(pd.A), np.asarray(pd.B), np.asarray(pd.C)
    n, m = A.shape[0], B.shape[1]
    # Integrators (discrete, forward Euler): xi[k+1] = xi[k] + DT z[k].
    Cz = C[[MEASURED.index(z) for z in INTEGRATED]]
    ni = Cz.shape[0]
    Aa = np.block([[A, np.zeros((n, ni))], [DT * Cz, np.eye(ni)]])
    Ba = np.vstack((B, np.zeros((ni, m))))
    scale_x = [STATE_SCALE[s] for s in D.RIGID_STATES] + [INPUT_SCALE[u] for u in D.INPUTS]
    scale = np.array(scale_x + [INTEGRAL_SCALE[z] for z in INTEGRATED])
    # Bryson weights, per second of flight (the sum runs at 50 Hz).
    Q = DT * np.diag(1.0 / scale ** 2)
    R = DT * np.diag([1.0 / INPUT_SCALE[u] ** 2 for u in D.INPUTS])
    K, _S, poles = control.dlqr(Aa, Ba, Q, R)
    # Steady-state Kalman filter, process noise through the body-axis gusts
    # and a small white noise on every state, which keeps the filter's
    # Riccati equation stabilising (the gusts alone do not reach every mode).
    gust = model.select(states=D.RIGID_STATES, inputs=("WxB", "WyB", "WzB"))
    Gc = np.vstack((gust.B, np.zeros((len(D.INPUTS), 3))))
    Gd = np.hstack((Gc * DT, np.eye(n)))
    QN = np.diag(np.concatenate((np.full(3, GUST ** 2 / DT), np.full(n, STATE_NOISE ** 2))))
    RN = np.diag([NOISE[y] ** 2 for y in MEASURED]) / DT
    L, _P, _E = control.dlqe(A, Gd, C, QN, RN)
    return plant, np.asarray(K), A, B, C, np.asarray(L), np.asarray(poles)


def _per_aircraft(M, x):
    """M[:, :, k] @ x[:, k] for every aircraft k, as a running sum over the
    inner index: the same operations in the same order whatever the batch.
    einsum picks its kernel by shape and contiguity, and an aircraft flown
    alone came out different in the last bit from the same aircraft in a
    batch."""
    return np.add.accumulate(M * x[None, :, :], axis=1)[:, -1]


@functools.cache
def design(VA: float = VA_DESIGN, mass: float = MASS_DESIGN) -> Design:
    """The gains at level flight and in the rate-one turn, and the reference trims."""
    plant, K, A, B, C, L, poles = _point(VA, mass, 0.0)
    _p, K_t, A_t, B_t, C_t, L_t, poles_t = _point(VA, mass, TURN_RATE)
    level = trim(VA, 0.0, mass=mass, track=0.0)
    glide = trim(VA, GLIDE, mass=mass, track=0.0)
    turn = trim(VA, 0.0, mass=mass, track=0.0, turn_rate=TURN_RATE)
    x_glide, u_glide, y_glide = _reference(glide, level)
    x_turn, u_turn, y_turn = _reference(turn, level)
    y_level = np.array([float(level.output(nm)[0]) if nm in ("q", "nz", "VA", "beta", "p", "r", "phi") else 0.0
                        for nm in MEASURED])
    return Design(K=K, A=A, B=B, C=C, L=L, K_turn=K_t, A_turn=A_t, B_turn=B_t, C_turn=C_t, L_turn=L_t,
                  x_glide=x_glide, x_turn=x_turn, u_glide=u_glide, u_turn=u_turn,
                  y_glide=y_glide, y_turn=y_turn, y_level=y_level, poles=poles, poles_turn=poles_t, plant=plant)


def controller_system(K, A, B, C, L) -> control.StateSpace:
    """The observer-based LQI as a sampled python-control system, from the
    design plant's outputs (:data:`rcam_bench.design.OUTPUTS`) to its inputs.

    u = -Kx x_hat - Ki xi;  x_hat+ = A x_hat + B u + L (y - C x_hat);
    xi+ = xi + DT (the integrated measurements), as :meth:`LQI.step` runs it.
    """
    import control

    n, ni = A.shape[0], len(INTEGRATED)
    Kx, Ki = K[:, :n], K[:, n:]
    Sz = D.rows(INTEGRATED, MEASURED)
    Ak = np.block([[A - B @ Kx - L @ C, -B @ Ki], [np.zeros((ni, n)), np.eye(ni)]])
    Bk = np.vstack((L, DT * Sz))
    Ck = np.hstack((-Kx, -Ki))
    ctrl = control.ss(Ak, Bk, Ck, np.zeros((Ck.shape[0], Bk.shape[1])), DT)
    return ctrl * control.ss([], [], [], D.rows(MEASURED, D.OUTPUTS), DT)


def _margins(plant, K, A, B, C, L):
    """Loop margins of the controller around the plant discretised alike (the ZOH of the 50 Hz loop)."""
    import control

    return D.loop_margins(control.c2d(plant, DT, method="zoh"), controller_system(K, A, B, C, L))


def flight_design() -> Design:
    """design()'s matrices a flight reads (not its poles and plant), kept in
    the user cache for this file and this installation (D.cached_design): a
    reset then imports no python-control and solves no Riccati equation."""
    names = [f.name for f in fields(Design) if f.name not in ("poles", "poles_turn", "plant")]
    doc = D.cached_design(__file__, lambda: {k: getattr(design(), k).tolist() for k in names})
    return Design(**{k: np.array(doc[k], dtype=float) for k in names})


class LQI(BaseController):
    name = "lqi"
    version = "1.0"
    sample_time = DT

    def reset(self, n, info):
        super().reset(n, info)
        if abs(info.sample_time - DT) > 1e-12:
            raise ValueError(f"lqi is designed for a {DT} s sample time, not {info.sample_time}")
        self.d = flight_design()
        self.trim_th = info.trim_controls[3].copy()
        self.x_hat = np.zeros((self.d.A.shape[0], n))
        self.xi = np.zeros((len(INTEGRATED), n))
        self.preview = D.PathPreview(info.flight_plan)
        self.speed_target = D.ShearSpeedTarget()
        self.turn = np.zeros(n)     # fraction of the rate-one turn the references ask for
        self.started = False

    def step(self, t, m, r):
        d = self.d
        v_ground = np.maximum(D.ground_speed(m), 1.0)
        gamma = D.flight_path_angle(m)
        # References: turn (anticipated, rolled in at ROLL_RATE) and glide.
        chi_dot, _gamma_dot = self.preview.ahead(m, r, LEAD)
        bank = coordinated_bank(chi_dot, v_ground)
        bank_turn = coordinated_bank(TURN_RATE, VA_DESIGN)
        target = bank / bank_turn
        rate = ROLL_RATE / abs(bank_turn) * DT
        self.turn = self.turn + D.clip(target - self.turn, -rate, rate)
        glide = r["gamma_ref"] / GLIDE
        x_ref = np.outer(d.x_glide, glide) + np.outer(d.x_turn, self.turn)
        u_ref = np.outer(d.u_glide, glide) + np.outer(d.u_turn, self.turn)
        y_ref = np.outer(d.y_glide, glide) + np.outer(d.y_turn, self.turn)
        # Measurements as deviations (path-relative where the path defines them).
        VA_target = self.speed_target(m, r, DT)
        y = np.empty((len(MEASURED), m.n))
        for i, name in enumerate(MEASURED):
            if name == "chi":
                y[i] = np.angle(np.exp(1j * (m["chi"] - r["chi_ref"])))
            elif name == "gamma":
                y[i] = gamma - r["gamma_ref"]
            elif name in ("e_lat", "e_vert"):
                y[i] = r[name]
            elif name == "VA":
                y[i] = m["VA"] - d.y_level[i] - (VA_target - VA_DESIGN)
            else:
                y[i] = m[name] - d.y_level[i]
        if not self.started:
            # Start the filter where the measurements put it (a trimmed start).
            self.x_hat = x_ref.copy()
            self.started = True
        # Regulate the deviation from the reference; the errors it sees are bounded.
        e = self.x_hat - x_ref
        iy, iz = D.RIGID_STATES.index("y_e"), D.RIGID_STATES.index("z_e")
        e[iy] = D.clip(e[iy], -ERROR_CLIP["e_lat"], ERROR_CLIP["e_lat"])
        e[iz] = D.clip(e[iz], -ERROR_CLIP["e_vert"], ERROR_CLIP["e_vert"])
        z = np.vstack([y[MEASURED.index(k)] - y_ref[MEASURED.index(k)] for k in INTEGRATED])
        for j, k in enumerate(INTEGRATED):
            if k in ERROR_CLIP:
                z[j] = D.clip(z[j], -ERROR_CLIP[k], ERROR_CLIP[k])
        n = d.A.shape[0]
        K, A, B, C, L = d.scheduled(D.clip(np.abs(self.turn), 0.0, 1.5))
        u = u_ref - _per_aircraft(K[:, :n], e) - _per_aircraft(K[:, n:], self.xi)
        # Throttles inside their authority; integrate only where no input is saturated there.
        lo, hi = TH_MIN - self.trim_th, TH_MAX - self.trim_th
        th = D.clip(u[3], lo, hi)
        saturated = th != u[3]
        u[3] = th
        # Conditional integration: not while the throttles saturate, and
        # only near the reference (a large step is flown on the state
        # feedback, without winding the integrators up).
        near = np.vstack([np.abs(z[j]) < INTEGRATE_WITHIN.get(k, np.inf) for j, k in enumerate(INTEGRATED)])
        self.xi = self.xi + DT * np.where(saturated | ~near, 0.0, z)
        # Filter update (predictor form) with the inputs actually sent.
        innovation = y - _per_aircraft(C, self.x_hat)
        self.x_hat = _per_aircraft(A, self.x_hat) + _per_aircraft(B, u) + _per_aircraft(L, innovation)
        inc = np.empty((5, m.n))
        inc[0], inc[1], inc[2], inc[3], inc[4] = u[0], u[1], u[2], u[3], u[3]
        return inc


if __name__ == "__main__":
    print(design().table())
