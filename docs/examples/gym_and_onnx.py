"""Training-free use of the Gymnasium environment and of ONNX policies.

1. Roll out the LQI reference controller (controllers/lqi.py) through the
   environment, one aircraft of a scenario, as an agent would act.
2. Roll out 16 aircraft of the corner scenario at once through the vector
   environment (one batch on the batched plant).
3. Export a small policy, the affine cascade of controllers/affine.py, to
   ONNX, and evaluate the .onnx file with ``rcam-bench evaluate``.

Run from the repository (needs ``pip install -e '.[gym,onnx]'``)::

    python docs/examples/gym_and_onnx.py
"""

import subprocess
import sys
import tempfile
from pathlib import Path

import gymnasium
import numpy as np

import rcam_bench.gym  # noqa: F401  (registers rcam_bench/Approach-v2)
from rcam_bench.gym import channels
from rcam_bench.plugins.loader import load_controller

ROOT = Path(__file__).resolve().parents[2]


def episode(env, controller):
    """One episode of a controller acting through the environment: (return, steps, info)."""
    obs, info = env.reset(seed=0)
    controller.reset(1, env.unwrapped.controller_info)  # the trim and the flight plan, as at an evaluation
    total, steps = 0.0, 0
    while True:
        m, r = channels(obs)
        action = controller.step(info["t"], m, r)[:, 0]
        obs, reward, terminated, truncated, info = env.step(action)
        total, steps = total + reward, steps + 1
        if terminated or truncated:
            return total, steps, info


lqi, _ = load_controller(str(ROOT / "controllers" / "lqi.py"))
env = gymnasium.make("rcam_bench/Approach-v2", scenario="crosswind")
total, steps, info = episode(env, lqi)
print(f"LQI, crosswind: return {total:.2f} over {steps} steps ({steps * 0.02:.1f} s), {info['end_reason']}")

envs = gymnasium.make_vec("rcam_bench/Approach-v2", num_envs=16, scenario="corners", t_final=60.0,
                          vectorization_mode="vector_entry_point")
obs, info = envs.reset(options={"aircraft": list(range(16))})
lqi.reset(16, envs.unwrapped.controller_info)
returns = np.zeros(16)
while info.get("active", np.ones(16, bool)).any():
    m, r = channels(obs)
    obs, reward, terminated, truncated, info = envs.step(lqi.step(info["t"], m, r).T)
    returns += reward
print(f"LQI, 16 corner aircraft, first 60 s: returns {returns.min():.2f} to {returns.max():.2f}")

with tempfile.TemporaryDirectory() as folder:
    policy = Path(folder) / "affine.onnx"
    subprocess.run([sys.executable, str(ROOT / "controllers" / "affine.py"), str(policy)], check=True)
    run = subprocess.run(["rcam-bench", "evaluate", str(policy), "--scenario", "nominal", "--no-report",
                          "--no-rerun", "--out", str(Path(folder) / "run")], capture_output=True, text=True)
    print(f"rcam-bench evaluate {policy.name} --scenario nominal: exit {run.returncode}")
    print("\n".join(run.stdout.strip().splitlines()[-2:]))
