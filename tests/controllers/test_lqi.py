"""controllers/lqi.py: its design on rcam-bench's linear model."""

from __future__ import annotations

import control
import numpy as np
import pytest

from rcam_bench import design as D
from rcam_bench.model.trim import trim

G = 9.81


@pytest.fixture(scope="module")
def lqi(lqi_module):
    return lqi_module, lqi_module.design()


@pytest.mark.parametrize("turn", [False, True])
def test_lqi_closes_a_stable_loop_with_a_stable_filter(lqi, turn):
    mod, d = lqi
    turn_rate = mod.TURN_RATE if turn else 0.0
    K, A, B, C, L = (d.K_turn, d.A_turn, d.B_turn, d.C_turn, d.L_turn) if turn else (d.K, d.A, d.B, d.C, d.L)
    assert np.max(np.abs(np.linalg.eigvals(A - L @ C))) < 1.0
    plant = control.c2d(D.plant(D.linear_model(VA=80.0, turn_rate=turn_rate)), mod.DT)
    cl = D.closed_loop(plant, mod.controller_system(K, A, B, C, L))
    assert D.is_stable(cl)
    # Separation: the loop's poles are the regulator's and the filter's.
    expected = np.concatenate(((d.poles_turn if turn else d.poles), np.linalg.eigvals(A - L @ C)))
    found = cl.poles()
    for z in expected:
        assert np.min(np.abs(found - z)) < 1e-6


def test_lqi_margins_at_the_loop_groups(lqi):
    mod, d = lqi
    assert {m.loop for m in d.margins} == set(D.LOOP_GROUPS)
    for m in d.margins:
        assert m.gain_high >= 2.0 and m.gain_low <= 0.5, m
        assert m.phase >= 35.0 and m.delay >= 0.25, m
    # The aileron's upper gain margin is where a scaled loop goes unstable.
    m = {m.loop: m for m in d.margins}["aileron"]
    plant = control.c2d(D.plant(D.linear_model(VA=80.0)), mod.DT)
    ctrl = mod.controller_system(d.K, d.A, d.B, d.C, d.L)
    j = D.INPUTS.index("dA")

    def scaled(k):
        s = np.eye(len(D.INPUTS))
        s[j, j] = k
        return D.closed_loop(plant, control.ss([], [], [], s, mod.DT) * ctrl)

    assert D.is_stable(scaled(0.97 * m.gain_high))
    assert not D.is_stable(scaled(1.03 * m.gain_high))


def test_lqi_references_obey_the_kinematics_and_the_energy_balance(lqi):
    mod, d = lqi
    level = trim(80.0, 0.0, track=0.0)
    x = {s: d.x_turn[i] + float(level.state[i, 0]) for i, s in enumerate(D.RIGID_STATES) if s not in ("y_e", "z_e")}
    theta = x["theta"]  # level turn: the path's gamma is zero
    # Euler kinematics of a steady turn at the heading rate TURN_RATE.
    assert x["r"] == pytest.approx(mod.TURN_RATE * np.cos(theta) * np.cos(x["phi"]), rel=1e-3)
    assert x["q"] == pytest.approx(mod.TURN_RATE * np.cos(theta) * np.sin(x["phi"]), rel=1e-3)
    # Glide path at constant speed: each engine gives up m g sin(gamma) / 2 of thrust
    # (T = TH m120 g per engine), less a small change of drag.
    th = d.u_glide[D.INPUTS.index("TH")]
    assert th == pytest.approx(np.sin(mod.GLIDE) / 2.0, rel=0.02)
