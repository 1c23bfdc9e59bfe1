"""controllers/cascade.py, the bundled baseline: its figures belong to it, not to the engine's tests (a
retune changes these, never the engine's)."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import jsonschema
import pytest
from typer.testing import CliRunner

from rcam_bench.cli import app

REPO = Path(__file__).resolve().parents[2]
runner = CliRunner()


def schema():
    return json.loads(resources.files("rcam_bench.evaluation").joinpath("results.schema.json").read_text())


@pytest.mark.slow
def test_cascade_flies_the_whole_evaluation(tmp_path):
    """The bundled cascade autopilot completes every scenario; the figures
    are those quoted in the README (it is a baseline, not a passing design)."""
    out = tmp_path / "cascade"
    res = runner.invoke(app, ["evaluate", str(REPO / "controllers/cascade.py"), "--out", str(out), "--quiet", "--no-report",
                              "--no-rerun", "--monte-carlo", "16"])
    data = json.loads((out / "results.json").read_text())
    jsonschema.validate(data, schema())
    assert res.exit_code == 1 and data["summary"]["complete"]
    worst = data["summary"]["worst_by_criterion"]
    assert worst["safety.completes"]["passed"]       # every path aircraft reaches the gate
    assert worst["turb.rms.e_lat"]["passed"] and worst["track.e_vert"]["passed"]
    assert not worst["track.e_lat.turn"]["passed"]    # no look-ahead into the turn
    assert worst["margin.delay"]["value"] >= 0.2
