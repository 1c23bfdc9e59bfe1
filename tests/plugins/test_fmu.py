"""FMU controllers: a real FMU, compiled here from C against fmpy's FMI
headers, flies like the same controller written in Python; FMUs that break
the convention are refused with one line before any flight."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fmpy")

import fmu_build  # noqa: E402
from flights import increments  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from rcam_bench.cli import app  # noqa: E402
from rcam_bench.errors import PluginLoadError  # noqa: E402
from rcam_bench.evaluation.evaluate import evaluate  # noqa: E402
from rcam_bench.plugins.loader import load_controller  # noqa: E402

TWIN = str(Path(__file__).with_name("fmu_twin.py"))


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fmus")
    return {v: str(fmu_build.build(folder, v)) for v in ("2.0", "3.0")}


@pytest.fixture(scope="module")
def twin():
    return increments(TWIN)[0]


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_fmu_flies_like_the_same_controller_in_python(fmus, twin, version):
    fmu, runner = increments(fmus[version])
    assert fmu.shape == twin.shape and fmu.shape[0] == 3501
    assert np.abs(fmu).max() > 1e-3  # it commands something
    np.testing.assert_allclose(fmu, twin, rtol=1e-9, atol=1e-12)
    ident = runner.identity
    assert ident.name == "pi_cascade" and ident.version == "1.0" and ident.sample_time == 0.02
    assert ident.source == str(Path(fmus[version]).resolve()) and len(ident.sha256) == 64


def test_parameters_reach_the_fmu_and_isolation_changes_nothing(fmus, twin):
    gains = {"k_v": 0.03, "k_phi": 2.5}
    fmu, _ = increments(fmus["3.0"], params=gains)
    np.testing.assert_allclose(fmu, increments(TWIN, params=gains)[0], rtol=1e-9, atol=1e-12)
    assert np.abs(fmu - twin).max() > 1e-4  # the gains changed the flight
    isolated, runner = increments(fmus["3.0"], params=gains, isolate=True)
    assert runner.record()["mode"] == "isolated" and runner.identity.sha256 is not None
    assert np.array_equal(isolated, fmu)


def test_a_doStep_failing_in_flight_is_a_controller_error(fmus):
    res = evaluate(fmus["2.0"], scenarios=["nominal"], params={"fail_at": 1.0})
    (err,) = res.errors
    assert err["phase"] == "step" and err["t"] == pytest.approx(1.0)
    assert "raised FMUError: fmi2DoStep returned status error for aircraft 0 (stepping) at t = 1.00 s" in err["message"]
    assert res.exit_code == 2  # the run is incomplete


def _edited(folder, version, name, edit=None, binary=True):
    vars_ = fmu_build.variables()
    if edit:
        edit(vars_)
    return str(fmu_build.build(folder, version, vars_, name=name, binary=binary))


def _drop(name):
    return lambda vs: vs.remove(next(v for v in vs if v["name"] == name))


def _set(which, **kw):
    return lambda vs: next(v for v in vs if v["name"] == which).update(kw)


BROKEN = [
    ("no-output", _drop("TH2"), {}, "has no output 'TH2'"),
    ("causality", _set("dT", causality="parameter", start=0.0), {}, "variable 'dT' has causality 'parameter'"),
    ("unknown-input", _set("k_h", causality="input", name="theta"), {}, "input 'theta' is none of the contract's"),
    ("degrees", _set("phi", unit="deg"), {}, "input 'phi' is declared in 'deg'; the contract gives it in 'rad'"),
    ("integer", _set("dR", type="Integer", unit=None, start=None, variability="discrete"), {},
     "output 'dR' is of type Integer"),
    ("invalid-xml", _set("dT", start=None, causality="parameter"), {}, 'invalid: Variable "dT" (line 35) has no start'),
    ("fails-at-once", None, {"fail_at": 0.0}, "the trial step failed: fmi2DoStep returned status error"),
    ("unknown-param", None, {"k_vv": 1.0}, "has no parameter 'k_vv'; did you mean 'k_v'?"),
    ("bad-param", None, {"k_v": "fast"}, "parameter 'k_v' is Real; --param k_v='fast' is not one"),
]


@pytest.mark.parametrize("name, edit, params, message", BROKEN, ids=[b[0] for b in BROKEN])
def test_fmus_that_break_the_convention_get_one_line(tmp_path, name, edit, params, message):
    path = _edited(tmp_path, "2.0", name, edit)
    with pytest.raises(PluginLoadError, match=None) as info:
        load_controller(path, params)
    assert message in str(info.value) and "\n" not in str(info.value)
    args = ["evaluate", path, "--scenario", "nominal", "--no-report", "--no-rerun", "--out", str(tmp_path / "o")]
    for k, v in params.items():
        args += ["--param", f"{k}={v}"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2, res.output
    assert message in res.output.splitlines()[0]


def test_fmus_that_cannot_run_here(tmp_path):
    no_binary = _edited(tmp_path, "3.0", "no-binary", binary=False)
    with pytest.raises(PluginLoadError, match="cannot be loaded here: .*binaries"):
        load_controller(no_binary, {})
    not_zip = tmp_path / "not.fmu"
    not_zip.write_text("hello")
    with pytest.raises(PluginLoadError, match="cannot be read"):
        load_controller(str(not_zip), {})
    with pytest.raises(PluginLoadError, match="holds one controller"):
        load_controller(str(not_zip) + ":Thing", {})


def test_a_missing_extra_names_the_pip_command(fmus, monkeypatch):
    monkeypatch.setitem(sys.modules, "fmpy", None)
    with pytest.raises(PluginLoadError, match=r"pip install 'rcam-bench\[fmu\]'"):
        load_controller(fmus["2.0"], {})


def test_check_flies_an_fmu(fmus):
    res = CliRunner().invoke(app, ["check", fmus["3.0"]])
    assert res.exit_code == 0, res.output
    assert "controller 'pi_cascade' version 1.0, sample time 0.02 s" in res.output
    assert "passed: no contract violations found" in res.output
