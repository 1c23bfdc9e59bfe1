"""The command line: JSON shapes, degrees at the edge, error exit codes."""

from __future__ import annotations

import json
import math

import pytest
from typer.testing import CliRunner

from rcam_bench.cli import app
from rcam_bench.model.signals import CONTROLS, INPUTS, OUTPUTS, STATES

runner = CliRunner()


def run(*args):
    return runner.invoke(app, list(args))


def test_trim_json_is_si_and_radians():
    res = run("trim", "--json")
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    assert set(d) >= {"state", "controls", "outputs"}
    assert list(d["state"]) == list(STATES)
    assert list(d["controls"]) == list(CONTROLS)
    assert list(d["outputs"]) == list(OUTPUTS)
    assert math.degrees(d["controls"]["dT"]) == pytest.approx(-8.10, abs=0.02)
    assert math.degrees(d["outputs"]["alpha"]) == pytest.approx(5.0, abs=0.02)


def test_trim_options_in_degrees():
    res = run("trim", "--json", "--va", "80", "--gamma", "-6", "--track", "90", "--wind", "-10.61,-10.61,0",
              "--mass", "150000", "--xcg", "0.31", "--zcg", "0.21")
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)["outputs"]
    assert math.degrees(out["gamma"]) == pytest.approx(-6.0, abs=1e-9)
    assert math.degrees(out["chi"]) == pytest.approx(90.0, abs=1e-9)
    assert out["VA"] == pytest.approx(80.0)


def test_turn_rate_option():
    d = json.loads(run("trim", "--json", "--va", "80", "--turn-rate", "3").output)
    assert math.degrees(d["turn_rate"]) == pytest.approx(3.0)
    assert math.degrees(d["state"]["phi"]) == pytest.approx(24.0, abs=1.0)


def test_trim_table_in_degrees():
    res = run("trim")
    assert res.exit_code == 0
    assert "dT" in res.output and "-8.10" in res.output and "deg" in res.output


def test_linearize_json():
    res = run("linearize", "--json")
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    assert d["states"] == list(STATES) and d["inputs"] == list(INPUTS) and d["outputs"] == list(OUTPUTS)
    assert len(d["A"]) == 12 and len(d["A"][0]) == 12
    assert len(d["B"]) == 12 and len(d["B"][0]) == 11
    assert len(d["C"]) == 21 and len(d["D"][0]) == 11
    q = d["states"].index("q")
    assert d["A"][q][q] == pytest.approx(-0.8598, rel=0.01)


def test_linearize_sub_model_table():
    res = run("linearize", "--part", "longitudinal")
    assert res.exit_code == 0
    assert "theta" in res.output and "dT" in res.output and "dA" not in res.output


def test_modes_json():
    res = run("modes", "--json", "--method", "report")
    assert res.exit_code == 0, res.output
    modes = {m["name"]: m for m in json.loads(res.output)}
    assert set(modes) == {"short period", "phugoid", "dutch roll", "heading", "roll", "spiral"}
    assert set(modes["phugoid"]) == {"name", "real", "imag", "damping", "frequency", "time_constant"}
    assert modes["phugoid"]["damping"] == pytest.approx(0.0671, rel=0.01)


def test_infeasible_trim_exits_2_with_one_line():
    res = run("trim", "--va", "40")
    assert res.exit_code == 2
    assert "lift limit" in res.output and "Traceback" not in res.output


def test_out_of_range_mass_exits_2():
    res = run("modes", "--mass", "-5")
    assert res.exit_code == 2
    assert "mass of aircraft 0 is -5 kg: it must be positive" in res.output


def test_malformed_wind_is_a_usage_error():
    res = run("trim", "--wind", "1,2")
    assert res.exit_code == 2
    assert "WX,WY,WZ" in res.output


def test_help_shows_the_units_in_brackets():
    res = run("trim", "--help")
    assert res.exit_code == 0
    assert "Airspeed [m/s]." in res.output and "Mass [kg]" in res.output
