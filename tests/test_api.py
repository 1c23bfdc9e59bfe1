"""The Python API as a script uses it: evaluate(..., isolate=True) from a
script without a __main__ guard, and Results.write(folder) writing what the
CLI writes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rcam_bench.cli import app

ROOT = Path(__file__).resolve().parents[1]
CLASSICAL = ROOT / "controllers" / "classical.py"


def test_an_isolated_evaluation_from_a_script_without_a_main_guard_runs_the_script_once(tmp_path):
    script = tmp_path / "gate.py"
    out = tmp_path / "api"
    script.write_text(
        "import rcam_bench\n"
        "print('script body', flush=True)\n"
        f"res = rcam_bench.evaluate({str(CLASSICAL)!r}, scenarios=['altitude-step'], isolate=True)\n"
        f"files = res.write({str(out)!r}, recording=False)\n"
        "print('exit', res.exit_code, sorted(files))\n"
        "raise SystemExit(res.exit_code)\n")
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.count("script body") == 1, proc.stdout
    assert "exit 0 ['analysis', 'histories', 'junit', 'report', 'results']" in proc.stdout
    data = json.loads((out / "results.json").read_text())
    assert data["isolation"]["mode"] != "in-process" and data["summary"]["passed"]


def test_results_write_produces_the_files_and_records_of_the_cli(tmp_path):
    import rcam_bench

    res = rcam_bench.evaluate(str(CLASSICAL), scenarios=["lateral-step"])
    files = res.write(tmp_path / "api")
    cli = CliRunner().invoke(app, ["evaluate", str(CLASSICAL), "--scenario", "lateral-step", "--out",
                                   str(tmp_path / "cli"), "--quiet"])
    assert cli.exit_code == 0, cli.output
    names = {p.name for p in (tmp_path / "cli").iterdir()}
    assert {p.name for p in (tmp_path / "api").iterdir()} == names
    assert {p.name for p in files.values()} == names
    a = json.loads((tmp_path / "api" / "results.json").read_text())
    b = json.loads((tmp_path / "cli" / "results.json").read_text())
    assert a["records"] == b["records"] and a["summary"] == b["summary"]
    # The folder is replaced whole: a second write leaves no file of the first behind.
    assert (tmp_path / "api" / "recording.rrd").is_file()
    res.write(tmp_path / "api", recording=False)
    assert not (tmp_path / "api" / "recording.rrd").exists()
    assert 'id="verdict"' in (tmp_path / "api" / "report.html").read_text()


def test_one_scenario_may_be_named_by_a_string():
    """``scenarios="altitude-step"`` flies that scenario; it had been read letter by letter ("unknown scenario 'a'")."""
    import rcam_bench

    res = rcam_bench.evaluate(str(ROOT / "controllers" / "template.py"), scenarios="altitude-step")
    assert {r["scenario"] for r in res.records} == {"altitude-step"} and res.records


def test_counts_and_seeds_may_be_numpy_integers_but_not_bools(tmp_path):
    """np.int64(2) from a script is the count 2 (the checks had refused it), and results.json is written
    with plain numbers; True is not a count."""
    import numpy as np
    import pytest

    import rcam_bench
    from rcam_bench.errors import RcamBenchError
    from rcam_bench.evaluation.output import write_results
    from rcam_bench.gym import ApproachVectorEnv

    template = str(ROOT / "controllers" / "template.py")
    kw = dict(scenarios=["monte-carlo"], chunk_size=1)
    plain = rcam_bench.evaluate(template, monte_carlo=2, seed=3, **kw)
    numpy = rcam_bench.evaluate(template, monte_carlo=np.int64(2), seed=np.uint32(3),
                                **{**kw, "chunk_size": np.int8(1)})
    assert numpy.records == plain.records and len(numpy.records) > 0
    data = write_results(numpy, tmp_path / "out")
    assert data["monte_carlo"]["N"] == 2 and type(data["monte_carlo"]["N"]) is int
    assert ApproachVectorEnv(num_envs=np.int64(2)).num_envs == 2
    for bad in (dict(monte_carlo=True), dict(seed=False), dict(chunk_size=True)):
        with pytest.raises(RcamBenchError, match="whole number"):
            rcam_bench.evaluate(template, **{**kw, **bad})
    with pytest.raises(ValueError, match="whole number"):
        ApproachVectorEnv(num_envs=True)


def test_arguments_of_the_wrong_kind_get_rcam_bench_s_own_message():
    """scenarios=123 or [None], criteria=123 and params="k_phi=2" from a script had ended in Python's
    TypeError or dict()'s ValueError; each is refused, before any flight, naming what to give."""
    import pytest

    import rcam_bench
    from rcam_bench.errors import PluginLoadError
    from rcam_bench.evaluation.criteria import CriteriaError
    from rcam_bench.evaluation.scenarios import ScenarioError

    template = str(ROOT / "controllers" / "template.py")
    for kw, error, says in ((dict(scenarios=123), ScenarioError, "scenarios: give scenario names"),
                            (dict(scenarios=["nominal", None]), ScenarioError, "received \"['nominal', None]\""),
                            (dict(criteria=123), CriteriaError, "criteria: give a criteria file's path"),
                            (dict(params="k_phi=2"), PluginLoadError, "params: give the controller's constructor "
                                                                      "arguments as a dict"),
                            # "no" had been taken as True
                            (dict(isolate="no"), PluginLoadError, "isolate: give True or False, received 'no'"),
                            (dict(strict=None), PluginLoadError, "strict: give True or False, received 'None'")):
        with pytest.raises(error) as caught:
            rcam_bench.evaluate(template, **kw)
        assert says in str(caught.value), str(caught.value)
    # any iterable of names still names scenarios: a set, a generator
    res = rcam_bench.evaluate(template, scenarios=(s for s in ["altitude-step"]))
    assert {r["scenario"] for r in res.records} == {"altitude-step"}
    # A path names the file as its text does (a Path had been taken for a controller object without step()).
    by_path = rcam_bench.evaluate(Path(template), scenarios=["altitude-step"])
    assert by_path.records == res.records and by_path.controller["source"] == template
    from rcam_bench.sweep import sweep

    with pytest.raises(PluginLoadError, match=r"^sweep: give the controller's spec .*; received WingsLevel$"):
        sweep(rcam_bench.plugins.loader.load_controller(template)[0], [("k_phi", [1.0])], scenarios=["altitude-step"])


def test_an_object_cannot_be_isolated_and_a_time_limit_must_be_one():
    """evaluate(obj, isolate=True) had flown the whole evaluation and then ended in an AttributeError of the
    in-process runner; step_timeout=-1 in the interval timer's OSError, nan in a ValueError. Each is refused
    before any flight, naming what to give."""
    import importlib.util

    import rcam_bench
    from rcam_bench.errors import ParameterError, PluginLoadError

    spec = importlib.util.spec_from_file_location("template_for_api", ROOT / "controllers" / "template.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    controller = next(v for v in vars(module).values() if isinstance(v, type) and hasattr(v, "step")
                      and v.__module__ == module.__name__)()
    for kw in (dict(isolate=True), dict(strict=True)):
        with pytest.raises(PluginLoadError, match="an isolated controller is loaded from its spec"):
            rcam_bench.evaluate(controller, scenarios=["nominal"], **kw)
    for limit in (-1, 0, float("nan"), float("inf"), 1e300, True, "2"):
        with pytest.raises(ParameterError, match=r"step_timeout: give a time limit of more than 0 and at most"):
            rcam_bench.evaluate(controller, scenarios=["nominal"], step_timeout=limit)


def test_rcam_bench_turns_numpys_huge_pages_off_unless_told_and_keeps_an_explicit_choice():
    # numpy reads NUMPY_MADVISE_HUGEPAGE once, at its import: rcam_bench sets it before importing numpy
    # (rcam_bench/__init__.py says why), and an explicit setting wins.
    probe = ("import rcam_bench, numpy\n"
             "from numpy._core import multiarray as m\n"
             "print(m._get_madvise_hugepage() if hasattr(m, '_get_madvise_hugepage') else 'unknown')\n")
    seen = {}
    for setting in (None, "1", "0"):
        env = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}
        if setting is not None:
            env["NUMPY_MADVISE_HUGEPAGE"] = setting
        proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, env=env)
        assert proc.returncode == 0, proc.stderr
        seen[setting] = proc.stdout.strip()
    if "unknown" in seen.values():
        pytest.skip("this numpy does not say whether it asks for huge pages")
    assert seen == {None: "False", "1": "True", "0": "False"}
