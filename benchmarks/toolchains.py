"""Controllers from other toolchains: the cost of one controller sample, and
the Gymnasium environment's rate.

- FMU: the PI cascade of tests/data/fmu/pi_cascade.c, built here as FMI 2.0
  and 3.0 FMUs (tests/plugins/fmu_build.py), one instance per aircraft;
- ONNX: the affine cascade of controllers/affine.py, exported;
- Python: the same affine cascade as a Python controller, for scale;
- Gymnasium: the vector environment of n Monte-Carlo aircraft, actions
  held at zero, 10 s per episode (aircraft-s per wall-second).

Prints the median of repeated calls for each n.
Run: python benchmarks/toolchains.py
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "plugins"))

from rcam_bench.controller import MEASUREMENTS, REFERENCES, Channels, ControllerInfo  # noqa: E402
from rcam_bench.plugins.loader import load_controller  # noqa: E402


def per_sample(controller, n: int, repeats: int) -> float:
    """Median wall time of one step of n aircraft. [s]"""
    trim = np.zeros((5, n))
    trim[3:] = 0.08
    controller.reset(n, ControllerInfo(n=n, sample_time=0.02, trim_controls=trim))
    rng = np.random.default_rng(0)
    m = Channels(MEASUREMENTS, rng.normal(0.0, 0.1, (len(MEASUREMENTS), n)))
    r = Channels(REFERENCES, rng.normal(0.0, 0.1, (len(REFERENCES), n)))
    times = []
    for k in range(repeats):
        t0 = time.perf_counter()
        controller.step(0.02 * k, m, r)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[1, 72, 372])
    ap.add_argument("--repeats", type=int, default=200)
    args = ap.parse_args(argv)
    import fmu_build

    with tempfile.TemporaryDirectory() as folder:
        specs = {f"FMU (FMI {v})": str(fmu_build.build(folder, v)) for v in ("2.0", "3.0")}
        affine = str(ROOT / "controllers" / "affine.py")
        import importlib.util

        spec = importlib.util.spec_from_file_location("affine_controller", affine)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        specs["ONNX (affine)"] = str(module.export(Path(folder) / "affine.onnx"))
        specs["Python (affine)"] = affine
        print("one controller sample, median of", args.repeats)
        print(f"{'controller':<18}" + "".join(f"{f'n = {n}':>22}" for n in args.n))
        for label, path in specs.items():
            controller, _ = load_controller(path)
            cells = []
            for n in args.n:
                dt = per_sample(controller, n, args.repeats)
                cells.append(f"{dt * 1e3:8.3f} ms {dt / n * 1e6:7.2f} us/ac")
            print(f"{label:<18}" + "".join(f"{c:>22}" for c in cells))

    import rcam_bench.gym as G

    print("\nGymnasium vector environment, Monte-Carlo aircraft, 10 s episodes, actions 0")
    for n in args.n:
        envs = G.ApproachVectorEnv(num_envs=n, scenario="monte-carlo", t_final=10.0)
        envs.reset(seed=0)
        steps, t0 = 0, time.perf_counter()
        while True:
            _, _, _, _, info = envs.step(np.zeros((n, 5)))
            steps += 1
            if not info["active"].any():
                break
        wall = time.perf_counter() - t0
        print(f"  n = {n:4d}: {wall / steps * 1e3:7.3f} ms per step, {n * steps * 0.02 / wall:9.0f} aircraft-s per s")


if __name__ == "__main__":
    main()
