"""The Gymnasium environment: it passes Gymnasium's checker; its vector
environment's transitions are the batched simulator's, bit for bit; its
rewards, terminations and truncations follow the documented rules on known
trajectories."""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import rcam_bench.gym as G  # noqa: E402
from rcam_bench.controller import MEASUREMENTS  # noqa: E402
from rcam_bench.errors import PluginLoadError  # noqa: E402
from rcam_bench.evaluation import scenarios as S  # noqa: E402
from rcam_bench.evaluation.evaluate import Flight, flight_setup  # noqa: E402
from rcam_bench.evaluation.kinds import FlightKind  # noqa: E402
from rcam_bench.evaluation.path import ApproachPath  # noqa: E402
from rcam_bench.evaluation.simulator import fly  # noqa: E402
from rcam_bench.model.signals import OUTPUTS  # noqa: E402
from rcam_bench.model.trim import stall_speed, trim  # noqa: E402
from rcam_bench.plugins.loader import load_controller  # noqa: E402

LQI = str(Path(__file__).resolve().parents[1] / "controllers" / "lqi.py")
MEAS = [OUTPUTS.index(k) for k in MEASUREMENTS]
# Gymnasium's advice on space bounds; the issue asks for the actuators' ranges, and
# the observations (positions, distances) have no physical bound.
ADVICE = ("we recommend using a symmetric and normalized space", "Box observation space m")


def test_check_env_passes_and_the_ids_are_registered():
    env = gymnasium.make("rcam_bench/Approach-v2", scenario="engine-failure")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    other = [str(w.message) for w in caught if not any(a in str(w.message) for a in ADVICE)]
    assert other == []
    envs = gymnasium.make_vec("rcam_bench/Approach-v2", num_envs=3, scenario="corners",
                              vectorization_mode="vector_entry_point")
    assert isinstance(envs.unwrapped, G.ApproachVectorEnv) and envs.observation_space.shape == (3, 25)
    assert envs.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.DISABLED
    # The action Box: table 2.3's position ranges about the trim at 80 m/s, 120 t, level.
    nominal = trim(80.0, 0.0).controls[:, 0]
    np.testing.assert_allclose(env.action_space.low, np.radians([-25, -25, -30, 0.5, 0.5]) - nominal, atol=1e-12)
    np.testing.assert_allclose(env.action_space.high, np.radians([25, 10, 30, 10, 10]) - nominal, atol=1e-12)


def _roll_out(envs, controller, steps):
    """Fly a controller through the vector environment: its observations and rewards."""
    obs, info = envs.reset(options={"aircraft": [0, 5, 10, 15]})
    controller.reset(len(obs), envs.unwrapped.controller_info)
    seen, rewards = [obs], []
    for _ in range(steps):
        m, r = G.channels(obs)
        obs, reward, terminated, truncated, info = envs.step(controller.step(info["t"], m, r).T)
        seen.append(obs)
        rewards.append(reward)
        if not info["active"].any():
            break
    return np.array(seen), np.array(rewards)


@pytest.mark.slow
def test_vector_environment_transitions_are_the_batched_simulators():
    envs = G.ApproachVectorEnv(num_envs=4, scenario="corners", t_final=12.0)
    seen, rewards = _roll_out(envs, load_controller(LQI)[0], 1000)
    # The same aircraft flown by the evaluation's simulator, with the controller in its place.
    path = ApproachPath()
    specs = S.path_batch(["corners"], path)
    setup = flight_setup([Flight(FlightKind.PATH, [specs[i] for i in (0, 5, 10, 15)])], path)
    setup["t_final"] = np.minimum(setup["t_final"], 12.0)
    rec = fly(controller=load_controller(LQI)[0], **setup)
    assert seen.shape == (601, 4, 25) and rec.end_reason == ["time limit"] * 4
    np.testing.assert_array_equal(seen[:, :, :15], rec.outputs[:, MEAS].transpose(0, 2, 1))
    np.testing.assert_array_equal(seen[:, :, 15:], rec.references.transpose(0, 2, 1))
    np.testing.assert_array_equal(envs.record().states, rec.states)
    # One aircraft alone, through the single environment: its values do not depend on the batch.
    env = G.ApproachEnv(scenario="corners", aircraft=10, t_final=12.0)
    obs, info = env.reset(seed=0)
    one = load_controller(LQI)[0]
    one.reset(1, env.controller_info)
    alone = [obs]
    for k in range(600):
        m, r = G.channels(obs)
        obs, reward, terminated, truncated, info = env.step(one.step(info["t"], m, r)[:, 0])
        alone.append(obs)
        assert reward == rewards[k, 2]
    assert truncated and not terminated and info["end_reason"] == "time limit"
    np.testing.assert_array_equal(np.array(alone), seen[:, 2])


def _expected_reward(rec, limits, penalty=1.0):
    """The documented reward, computed from the record: -dt sum((e/L)^2) - penalty * violations."""
    y, refs = rec.outputs[:, :, 0], rec.references[:, :, 0]
    e_lat, e_vert = refs[:, 2], refs[:, 3]
    dVA = y[:, OUTPUTS.index("VA")] - refs[:, 0]
    cost = (e_lat / limits[0]) ** 2 + (e_vert / limits[1]) ** 2 + (dVA / limits[2]) ** 2
    alpha, phi = y[:, OUTPUTS.index("alpha")], y[:, OUTPUTS.index("phi")]
    over_stall = y[:, OUTPUTS.index("VA")] / stall_speed(rec.aircraft.mass[0])
    violations = ((alpha > math.radians(12.0)).astype(int) + (np.abs(phi) > math.radians(35.0))
                  + (over_stall < 1.23) + (e_vert < -30.0))
    return -0.02 * cost - penalty * violations, violations


def test_rewards_and_a_divergence_on_a_known_trajectory():
    # Full right aileron held: the aircraft rolls past 35 deg (a safety violation), then past 90 deg.
    env = G.ApproachEnv(scenario="nominal")
    obs, info = env.reset(seed=3)
    assert info["aircraft"] == 0 and info["scenario"] == "nominal" and info["flight_plan"] is not None
    rewards, violations = [], []
    for _ in range(5000):
        obs, reward, terminated, truncated, info = env.step(np.array([-0.4, 0.0, 0.0, 0.0, 0.0]))
        rewards.append(reward)
        violations.append(info["safety_violations"])
        if terminated or truncated:
            break
    assert terminated and not truncated and info["end_reason"].startswith("diverged: |phi| > 90 deg")
    assert abs(obs[MEASUREMENTS.index("phi")]) > math.radians(90.0)  # the final observation is where it ended
    rec = env.record()
    expected, counted = _expected_reward(rec, (10.0, 10.0, 2.5))  # nominal: track.e_lat.straight, e_vert, dVA
    k = len(rewards)  # the last reward is of where it ended, past the last record
    assert len(expected) == k
    np.testing.assert_allclose(rewards[:-1], expected[1:], rtol=1e-12, atol=1e-15)
    assert violations[:-1] == list(counted[1:]) and max(violations) >= 1
    assert violations[-1] >= 1 and rewards[-1] <= -1.0  # past 35 deg of bank
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(5))


def test_truncation_non_finite_actions_and_synchronous_episodes():
    envs = G.ApproachVectorEnv(num_envs=2, scenario="crosswind", t_final=1.0)
    envs.reset(seed=0)
    first = envs.step(np.array([[np.nan, 0, 0, 0, 0], [0, 0, 0, 0, 0]]))
    _, reward, terminated, truncated, info = first
    assert terminated.tolist() == [True, False] and not truncated.any()
    assert info["end_reason"][0].startswith("controller: step returned non-finite increments (dA)")
    assert info["active"].tolist() == [False, True]
    with pytest.raises(ValueError, match="synchronous"):
        envs.reset(options={"reset_mask": np.array([True, False])})
    for k in range(49):
        _, reward, terminated, truncated, info = envs.step(np.zeros((2, 5)))
        assert reward[0] == 0.0 and not terminated[0] and not truncated[0]
    assert truncated.tolist() == [False, True] and info["end_reason"][1] == "time limit" and info["t"] == 1.0
    with pytest.raises(RuntimeError, match="every aircraft of the batch has ended"):
        envs.step(np.zeros((2, 5)))
    obs, _ = envs.reset(options={"reset_mask": np.array([True, False])})  # all over: a new batch
    assert obs.shape == (2, 25)


def test_a_batch_too_large_to_hold_is_refused_before_it_is_built():
    """num_envs = 10**6 had built its batch until the kernel's OOM killer ended
    the process (global OOM on a 24 GB machine)."""
    from rcam_bench.campaign import FLYING_BYTES, memory_room

    most = memory_room() // (2 * FLYING_BYTES)
    with pytest.raises(ValueError, match=rf"num_envs {10**9}: .* about 10485.8 TB .* give num_envs up to {most}$"):
        G.ApproachVectorEnv(num_envs=10**9)
    # What a batch keeps of each aircraft, its records over the scenario's time limit, is within FLYING_BYTES.
    envs = G.ApproachVectorEnv(num_envs=2)
    envs.reset(seed=0)
    loop = envs._batch.loop
    kept = sum(r.nbytes for r in (loop.plant.rec_X, loop.plant.rec_inc, loop.plant.rec_cmd, loop.plant.rec_w,
                                  loop.plant.rec_fail, loop.plant.rec_y, loop.rec_ref))
    assert 2**20 < kept / 2 <= FLYING_BYTES, kept / 2  # 7.6 MB for the nominal approach (5.1 without outputs)


@pytest.mark.parametrize("action, received", [
    (np.zeros(5, dtype=complex), r"\(5,\) of dtype complex128"),  # had flown, its imaginary part dropped
    (np.zeros(5, dtype=bool), r"\(5,\) of dtype bool"),
    (np.array([0.0, 0.0, 0.0, 0.0, None]), r"\(5,\) of dtype object"),
    ([0.0, [0.0, 1.0], 0.0, 0.0, 0.0], "a ragged sequence"),
    ("zeros", "a string"),
    (np.zeros(4), r"\(4,\)"),
])
def test_an_action_that_is_not_five_real_increments_is_refused_by_name(action, received):
    env = G.ApproachEnv()
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's ComplexWarning included: refused before any cast
        with pytest.raises(ValueError, match=r"action: expected 5 increments dA, dT, dR, TH1, TH2 \[rad\] "
                                             rf"\(shape \(5,\)\), received {received}$"):
            env.step(action)
    assert env.step([0.0] * 5)[0].shape == env.observation_space.shape  # the episode goes on


def test_a_vector_action_in_the_batch_s_transpose_is_refused():
    """(5, n) reshaped to (n, 5) would have scrambled the aircraft's increments silently."""
    env = G.ApproachVectorEnv(num_envs=3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"expected 3 x 5 increments .* received \(5, 3\)$"):
        env.step(np.zeros((5, 3)))
    assert env.step(np.zeros(15))[0].shape == (3, env.single_observation_space.shape[0])


def test_bad_arguments_and_a_missing_extra(monkeypatch):
    with pytest.raises(S.ScenarioError, match="unknown scenario 'nominl'; did you mean 'nominal'"):
        G.ApproachEnv(scenario="nominl")
    for seed in ("x", -1, 1.5, True):
        with pytest.raises(S.ScenarioError, match=rf"seed {seed!r}: the Monte-Carlo seed must be a whole number"):
            G.ApproachEnv(scenario="monte-carlo", seed=seed)
    for penalty in (float("nan"), -1.0, "1"):
        with pytest.raises(ValueError, match=rf"safety_penalty {penalty!r}: expected a finite number >= 0"):
            G.ApproachEnv(safety_penalty=penalty)
    with pytest.raises(ValueError, match="options: expected a dict .* received a str"):
        G.ApproachEnv().reset(options="aircraft=0")
    with pytest.raises(ValueError, match="scenario corners has aircraft 0 to 15"):
        G.ApproachEnv(scenario="corners").reset(options={"aircraft": 16})
    monkeypatch.setitem(sys.modules, "gymnasium", None)
    monkeypatch.delitem(sys.modules, "rcam_bench.gym")
    with pytest.raises(PluginLoadError, match=r"pip install 'rcam-bench\[gym\]'"):
        import rcam_bench.gym  # noqa: F401


def test_importing_rcam_bench_after_gymnasium_registers_the_id_and_rcam_bench_alone_imports_no_gymnasium():
    import subprocess

    code = ("import gymnasium, rcam_bench; env = gymnasium.make('rcam_bench/Approach-v2', scenario='crosswind'); "
            "print(type(env.unwrapped).__name__, env.reset(seed=0)[0].shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["ApproachEnv", "(25,)"]
    code = "import sys, rcam_bench, rcam_bench.cli; print('gymnasium' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout == "False\n"
