"""rcam-bench check: the contract checker from the command line."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from rcam_bench.cli import app

REPO = Path(__file__).resolve().parents[2]
"""The repository: tests name its files from here, whatever the working folder."""

runner = CliRunner()


def check(*args):
    return runner.invoke(app, ["check", *args])


def test_template_passes():
    res = check(str(REPO / "controllers/template.py"))
    assert res.exit_code == 0, res.output
    assert "passed: no contract violations found" in res.output
    assert "time per step call: median" in res.output


def test_template_passes_isolated():
    res = check(str(REPO / "controllers/template.py"), "--isolate", "--duration", "2")
    assert res.exit_code == 0, res.output


def test_shared_state_between_aircraft_is_found(hostile):
    res = check(hostile("coupled"))
    assert res.exit_code == 1
    assert "PROBLEM: state shared between aircraft: aircraft 0's dA increment changed" in res.output


def test_each_violation_is_reported_in_plain_words(hostile):
    cases = {
        ("bad_output", "kind=\"dtype\""): "step returned an array of dtype int64",
        ("bad_output", "kind=\"nan\""): "aircraft 0: step returned non-finite increments (dT)",
        ("raises", "where=\"reset\""): "controller reset raised ValueError: boom in reset",
        ("not_controller", None): "no controller class in",
        ("import_error", None): "No module named 'rcam_bench_does_not_exist'",
    }
    for (stem, param), text in cases.items():
        args = [hostile(stem)] + (["--param", param] if param else [])
        res = check(*args)
        assert res.exit_code == 1, (stem, res.output)
        assert text in res.output, (stem, res.output)


def test_slow_step_is_reported(tmp_path):
    path = tmp_path / "slow.py"
    path.write_text("import time\nimport numpy as np\nclass Slow:\n    def reset(self, n, info): self.n = n\n"
                    "    def step(self, t, m, r):\n        time.sleep(0.03)\n        return np.zeros((5, self.n))\n")
    res = check(str(path), "--duration", "0.5")
    assert res.exit_code == 1
    assert "longer than the 20 ms sample time" in res.output
