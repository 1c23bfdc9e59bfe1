"""A reference controller's design, kept in the user cache: the same floats
as designing it, read without python-control, and redesigned whenever the
controller's file or rcam-bench changes or the entry is damaged."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from rcam_bench import design as D
from rcam_bench.model.backend import user_cache_dir

CONTROLLERS = Path(__file__).resolve().parents[2] / "controllers"

RESET = """
import json, sys
import numpy as np
from rcam_bench.plugins.loader import load_controller
from rcam_bench.controller import ControllerInfo
controller, _ = load_controller(sys.argv[1])
controller.reset(2, ControllerInfo(n=2, sample_time=0.02, trim_controls=np.zeros((5, 2)),
                                   evaluation_version="v", flight_plan=None))
print(json.dumps({"control": "control" in sys.modules, "gains": controller.gains, "ff": controller.ff}))
"""


def reset_in_a_process(cache: Path, controller: Path) -> dict:
    """A controller's reset in a new process whose user cache is ``cache``
    (its compiled kernels those of this run's cache: nothing compiles again)."""
    cache.mkdir(exist_ok=True)
    if not (cache / "numba").exists():
        (cache / "numba").symlink_to(user_cache_dir() / "numba", target_is_directory=True)
    env = dict(os.environ, RCAM_BENCH_CACHE=str(cache))
    out = subprocess.run([sys.executable, "-c", RESET, str(controller)], env=env, capture_output=True, text=True,
                         timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_reset_reads_the_design_it_computed_once_and_imports_no_python_control(tmp_path, classical_module):
    first = reset_in_a_process(tmp_path, CONTROLLERS / "classical.py")
    assert first["control"]  # designed: python-control was needed
    (entry,) = (tmp_path / "design").glob("*.json")
    second = reset_in_a_process(tmp_path, CONTROLLERS / "classical.py")
    assert not second["control"]  # read back: no python-control, no loop closed
    designed = classical_module.design()
    # The very floats of the design, both times (JSON keeps a double exactly).
    assert first["gains"] == second["gains"] == designed.gains
    assert first["ff"] == second["ff"] == designed.feedforward
    assert {k: float(v) for k, v in designed.gains.items()}["k_phi"] > 0


def test_a_changed_controller_file_is_designed_again(tmp_path):
    source = (CONTROLLERS / "classical.py").read_text()
    copy = tmp_path / "classical_copy.py"
    copy.write_text(source)
    cache = tmp_path / "cache"
    base = reset_in_a_process(cache, copy)
    # The same design with another crossover: the cached gains must not be reused.
    copy.write_text(source.replace('"pitch_rate": 3.0', '"pitch_rate": 2.5'))
    changed = reset_in_a_process(cache, copy)
    assert changed["control"] and len(list((cache / "design").glob("*.json"))) == 2
    assert changed["gains"]["k_q"] != base["gains"]["k_q"]
    assert changed["gains"]["k_r"] == base["gains"]["k_r"]  # the yaw damper is closed first, as before


@pytest.mark.parametrize("damage", ["tampered", "truncated"])
def test_a_damaged_design_entry_is_recomputed(tmp_path, monkeypatch, damage):
    monkeypatch.setenv("RCAM_BENCH_CACHE", str(tmp_path))
    calls = []

    def compute():
        calls.append(1)
        return {"gains": {"k": 0.1 + 0.2}}

    source = CONTROLLERS / "classical.py"
    assert D.cached_design(source, compute) == {"gains": {"k": 0.30000000000000004}}
    (entry,) = (tmp_path / "design").glob("*.json")
    doc = json.loads(entry.read_text())
    if damage == "tampered":  # a gain changed, its sha256 not
        doc["payload"]["gains"]["k"] = 3.0
        entry.write_text(json.dumps(doc))
    else:
        entry.write_text(entry.read_text()[:40])
    assert D.cached_design(source, compute) == {"gains": {"k": 0.30000000000000004}}
    assert len(calls) == 2
    assert D.cached_design(source, compute)["gains"]["k"] == 0.1 + 0.2 and len(calls) == 2  # rewritten whole


def test_an_unwritable_cache_designs_every_time(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("RCAM_BENCH_CACHE", str(blocker))  # a file where the folder should be
    calls = []
    for _ in range(2):
        design = D.cached_design(CONTROLLERS / "lqi.py", lambda: calls.append(1) or {"x": [1.5, 2.5]})
        assert design == {"x": [1.5, 2.5]}
    assert len(calls) == 2


def test_a_design_that_is_not_json_says_so(tmp_path, monkeypatch):
    import numpy as np

    monkeypatch.setenv("RCAM_BENCH_CACHE", str(tmp_path))
    with pytest.raises(TypeError, match=r"must be plain JSON .*tolist\(\).*ndarray"):
        D.cached_design(CONTROLLERS / "lqi.py", lambda: {"K": np.eye(2)})
    assert not list(tmp_path.glob("design/*.json"))  # nothing stored
