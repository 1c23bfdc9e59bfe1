"""The Python API as a script uses it: evaluate(..., isolate=True) from a
script without a __main__ guard, and Results.write(folder) writing what the
CLI writes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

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
