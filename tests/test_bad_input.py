"""Every bad input and interruption gets one clear line, and nothing is lost.

Table-driven: each row runs the command line as a user would (a fresh
process), then checks the exit code, the one error line (no traceback)
and what is on disk afterwards.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

import jsonschema
import pytest

ROOT = Path(__file__).parents[1]
HOSTILE = ROOT / "tests" / "plugins" / "hostile"
TEMPLATE = str(ROOT / "controllers" / "template.py")
QUICK = ["--scenario", "altitude-step", "--no-report", "--no-rerun"]
DEEP = "[" * 50_000 + "]" * 50_000
"""A --param value nested deeper than Python's JSON parser goes (it had ended in its RecursionError)."""
LONG = "1" * 5000
"""An integer of more digits than Python converts (sys.get_int_max_str_digits(), 4300)."""


def cli(*args, timeout=180, **kw):
    return subprocess.run([sys.executable, "-m", "rcam_bench.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, check=False, **kw)


def schema():
    return json.loads(resources.files("rcam_bench.evaluation").joinpath("results.schema.json").read_text())


def one_error_line(run) -> str:
    assert "Traceback" not in run.stderr + run.stdout, run.stderr[-3000:]
    errors = [ln for ln in run.stderr.splitlines() if ln.startswith("error")]
    assert len(errors) >= 1, run.stderr[-2000:]
    return errors[0]


def _criteria(path: Path, replace=None, raw: bytes | None = None) -> Path:
    if raw is not None:
        path.write_bytes(raw)
        return path
    text = (ROOT / "criteria" / "default.toml").read_text()
    for a, b in (replace or {}).items():
        assert a in text
        text = text.replace(a, b, 1)
    path.write_text(text)
    return path


# (id, arguments (with {tmp} for the test's folder), exit code, what the error line says)
ROWS = [
    ("out-is-a-file", ["evaluate", TEMPLATE, *QUICK, "--out", "{tmp}/afile"], 2, "is a file, not a folder"),
    ("out-unwritable", ["evaluate", TEMPLATE, *QUICK, "--out", "/proc/rcam-bench/out"], 2,
     "cannot write the output folder"),
    ("out-foreign-folder", ["evaluate", TEMPLATE, *QUICK, "--out", "{tmp}/foreign"], 2,
     "holds other files and no results.json"),
    ("criteria-not-utf8", ["evaluate", TEMPLATE, *QUICK, "--criteria", "{latin1}", "--out", "{tmp}/o"], 2,
     "is not UTF-8 text"),
    ("criteria-never-passes", ["evaluate", TEMPLATE, *QUICK, "--criteria", "{negative}", "--out", "{tmp}/o"], 2,
     "can never pass"),
    ("criteria-other-version", ["evaluate", TEMPLATE, *QUICK, "--criteria", "{v1}", "--out", "{tmp}/o"], 2,
     "written for evaluation 'rcam-bench-v1'"),
    ("criteria-malformed", ["evaluate", TEMPLATE, *QUICK, "--criteria", "{malformed}", "--out", "{tmp}/o"], 2,
     "line 7"),
    # A campaign whose draws and values alone would not fit: refused before a single aircraft is drawn.
    ("monte-carlo-huge", ["evaluate", TEMPLATE, "--monte-carlo", "1000000000", "--out", "{tmp}/o"], 2,
     "--monte-carlo 1000000000: the campaign would keep about 8.2 TB"),
    # A local cluster of more workers than this machine can hold: refused before any process starts.
    ("monte-carlo-workers-beyond-memory", ["evaluate", TEMPLATE, "--scenario", "monte-carlo", "--monte-carlo",
                                           "100000", "--chunk-size", "1", "--workers", "100000", "--out", "{tmp}/o"],
     2, "--workers 100000: 100000 worker processes flying 1 aircraft at a time would need about 108.4 TB"),
    # 10^9 values had ended in the kernel's OOM killer (numpy drew the axis before the grid's size was checked);
    # 10^6 tells the check apart without that risk if it regresses (the old message named the grid's points).
    # control characters had reached the terminal raw and made junit.xml ill-formed
    ("criteria-id-with-control-characters", ["evaluate", TEMPLATE, "--criteria", "{control}", *QUICK, "--out",
                                             "{tmp}/o"], 2,
     "line 18 (criterion 'x\\x01y\\x1b[2J'): id 'x\\x01y\\x1b[2J' must be"),
    ("criteria-nested-too-deep", ["evaluate", TEMPLATE, "--criteria", "{deep}", *QUICK, "--out", "{tmp}/o"], 2,
     "not valid criteria TOML: it nests deeper than the parser goes"),
    ("compare-nested-too-deep", ["compare", "{tmp}/deep-run", "{tmp}/deep-run", "--out", "{tmp}/c"], 2,
     "results.json' is not valid results JSON: it nests deeper than the parser goes"),
    # An integer longer than Python reads (4300 digits): the parsers' ValueError had been a traceback.
    ("criteria-integer-too-long", ["evaluate", TEMPLATE, "--criteria", "{long}", *QUICK, "--out", "{tmp}/o"], 2,
     "not valid criteria TOML: it holds a whole number of more than 4300 digits"),
    ("compare-integer-too-long", ["compare", "{tmp}/long-run", "{tmp}/long-run", "--out", "{tmp}/c"], 2,
     "results.json' is not valid results JSON: it holds a whole number of more than 4300 digits"),
    ("compare-binary-results", ["compare", "{tmp}/binary-run", "{tmp}/binary-run", "--out", "{tmp}/c"], 2,
     "results.json' is not UTF-8 text (byte 0xff at offset 0): give evaluation folders or results.json files"),
    ("param-integer-too-long", ["evaluate", TEMPLATE, "--param", "k_phi=" + LONG, *QUICK, "--out", "{tmp}/o"], 2,
     "--param k_phi: its value is a whole number of more than 4300 digits"),
    ("param-integer-too-long-isolated", ["evaluate", TEMPLATE, "--param", "k_phi=" + LONG, *QUICK, "--isolate",
                                         "--out", "{tmp}/o"], 2,
     "--param k_phi: its value is a whole number of more than 4300 digits"),
    ("param-nested-too-deep", ["evaluate", TEMPLATE, "--param", f"k_phi={DEEP}", *QUICK, "--out", "{tmp}/o"], 2,
     "--param k_phi: its value nests deeper than rcam-bench reads JSON"),
    ("sweep-param-nested-too-deep", ["sweep", TEMPLATE, "--param", f"k_phi=1,{DEEP}", "--scenario", "altitude-step",
                                     "--out", "{tmp}/o"], 2, "--param k_phi: its value nests deeper"),
    ("sweep-axis-beyond-a-grid", ["sweep", TEMPLATE, "--param", "k_phi=1:2:1000000", "--scenario", "nominal",
                                  "--out", "{tmp}/o"], 2, "1000000 values, more than a whole grid may have"),
    ("sweep-workers-beyond-memory", ["sweep", TEMPLATE, "--param", "k_phi=0.5,1.5", "--scenario", "monte-carlo",
                                     "--monte-carlo", "100000", "--chunk-size", "1", "--workers", "100000",
                                     "--out", "{tmp}/o"],
     2, "--workers 100000: 100000 worker processes flying 1 aircraft at a time would need about 108.4 TB"),
    ("monte-carlo-negative", ["evaluate", TEMPLATE, "--monte-carlo", "-1", "--out", "{tmp}/o"], 2,
     "--monte-carlo -1: N must be 0"),
    ("monte-carlo-dropped", ["evaluate", TEMPLATE, "--monte-carlo", "8", "--scenario", "nominal", "--out", "{tmp}/o"],
     2, "--monte-carlo 8 has no effect"),
    ("seed-negative", ["evaluate", TEMPLATE, "--seed", "-1", "--out", "{tmp}/o"], 2,
     "--seed -1: the Monte-Carlo seed must be a whole number >= 0"),
    ("monte-carlo-zero-but-asked", ["evaluate", TEMPLATE, "--scenario", "monte-carlo", "--monte-carlo", "0",
                                    "--out", "{tmp}/o"], 2, "flies nothing"),
    ("criteria-is-a-directory", ["evaluate", TEMPLATE, *QUICK, "--criteria", "{tmp}", "--out", "{tmp}/o"], 2,
     "is a directory; give the path of a .toml file"),
    ("module-name-empty", ["evaluate", ":WingsLevel", *QUICK, "--out", "{tmp}/o"], 2,
     "controller module '' is not a module name; give path/to/file.py"),
    ("module-name-relative-isolated", ["evaluate", ".controllers:WingsLevel", *QUICK, "--isolate", "--out", "{tmp}/o"],
     2, "controller module '.controllers' is not a module name"),
    # An empty --out (an unset shell variable, say) had been taken as none: the files went to reports/ unsaid.
    ("out-empty", ["evaluate", TEMPLATE, *QUICK, "--out", ""], 2,
     "--out '' names no folder; give a folder path, or leave --out out for the default folder under reports/"),
    ("analyze-out-empty", ["analyze", "--out", " "], 2, "--out ' ' names no folder"),
    ("plugin-is-a-directory", ["evaluate", "{tmp}/x.py", *QUICK, "--out", "{tmp}/o"], 2, "is a directory"),
    # A path that is there but is no file: a device or a pipe had been "not found".
    ("plugin-is-a-pipe", ["evaluate", "{tmp}/fifo.py", *QUICK, "--out", "{tmp}/o"], 2,
     "/fifo.py' is not a regular file (a device, a pipe or a socket); give the path of a .py"),
    ("criteria-is-a-device", ["evaluate", TEMPLATE, *QUICK, "--criteria", "/dev/null", "--out", "{tmp}/o"], 2,
     "criteria file '/dev/null' is not a regular file (a device, a pipe or a socket); give the path of a .toml file"),
    ("compare-a-device", ["compare", "/dev/null", "/dev/null", "--out", "{tmp}/c"], 2,
     "run '/dev/null' is not a regular file (a device, a pipe or a socket); give evaluation folders"),
    ("plugin-symlink-loop", ["evaluate", "{tmp}/loop1.py", *QUICK, "--out", "{tmp}/o"], 2,
     "loop1.py' is a symbolic link to no file (a loop, or its target is missing)"),
    ("plugin-symlink-to-a-file", ["evaluate", "{tmp}/link.py", *QUICK, "--out", "{tmp}/o"], 1,
     "template-wings-level"),  # it flies (and fails the step criteria, exit 1)
    ("plugin-name-too-long", ["evaluate", "{tmp}/" + "a" * 5000 + ".py", *QUICK, "--out", "{tmp}/o"], 2,
     "cannot be looked up: File name too long"),  # it had read as "cannot write ...; choose a writable --out"
    ("criteria-name-too-long", ["evaluate", TEMPLATE, *QUICK, "--criteria", "{tmp}/" + "a" * 5000 + ".toml",
                                "--out", "{tmp}/o"], 2, ".toml' cannot be looked up: File name too long"),
    ("compare-name-too-long", ["compare", "{tmp}/" + "a" * 5000, "{tmp}/" + "b" * 5000, "--out", "{tmp}/c"], 2,
     "cannot be looked up: File name too long; give evaluation folders"),  # it had been OSError's traceback
    ("unknown-scenario", ["evaluate", TEMPLATE, "--scenario", "nominall", "--out", "{tmp}/o"], 2,
     "did you mean 'nominal'"),
    ("scenarios-in-one-name", ["evaluate", TEMPLATE, "--scenario", "nominal,crosswind", "--out", "{tmp}/o"], 2,
     "unknown scenario 'nominal,crosswind'; give each scenario its own --scenario: --scenario nominal --scenario crosswind;"),
    ("system-exit-at-import", ["evaluate", HOSTILE / "exit_at_import.py", *QUICK, "--out", "{tmp}/o"], 2,
     "SystemExit"),
    ("system-exit-in-reset", ["evaluate", HOSTILE / "system_exit.py", "--param", "where=reset", *QUICK,
                              "--out", "{tmp}/o"], 2, "controller reset raised SystemExit"),
    ("system-exit-in-step", ["evaluate", HOSTILE / "system_exit.py", "--param", "where=step", *QUICK,
                             "--out", "{tmp}/o"], 2, "controller step raised SystemExit"),
    ("keyboard-interrupt-in-step", ["evaluate", HOSTILE / "system_exit.py", "--param", "where=interrupt", *QUICK,
                                    "--out", "{tmp}/o"], 2, "controller step raised KeyboardInterrupt"),
    ("generator-exit-in-step", ["evaluate", HOSTILE / "system_exit.py", "--param", "where=generator", *QUICK,
                                "--out", "{tmp}/o"], 2, "controller step raised GeneratorExit"),
    ("lying-array", ["evaluate", HOSTILE / "lying_array.py", *QUICK, "--out", "{tmp}/o"], 2,
     "step returned an array of shape (3, 3)"),
    # A controller that cannot be built is checked before any flight, in process and isolated alike.
    ("param-unknown", ["evaluate", str(ROOT / "controllers/classical.py"), "--param", "gain=oops", *QUICK,
                       "--out", "{tmp}/o"], 2, "takes no parameter 'gain' (it takes none); drop --param gain"),
    ("param-misspelt-isolated", ["evaluate", TEMPLATE, "--param", "k_ph=2", *QUICK, "--isolate", "--out", "{tmp}/o"],
     2, "takes no parameter 'k_ph' (its parameters: k_phi, k_p, k_r, k_q)"),
    ("param-word-for-a-number-isolated", ["evaluate", TEMPLATE, "--param", "k_phi=abc", *QUICK, "--isolate",
                                          "--out", "{tmp}/o"], 2,
     "--param k_phi='abc': controller 'WingsLevel' defaults k_phi to 1.0, a number"),
    ("constructor-raises", ["evaluate", HOSTILE / "raises.py", "--param", "where=construct", *QUICK,
                            "--out", "{tmp}/o"], 2, "raised RuntimeError: boom in the constructor"),
    ("constructor-raises-isolated", ["evaluate", HOSTILE / "raises.py", "--param", "where=construct", *QUICK,
                                     "--isolate", "--out", "{tmp}/o"], 2,
     "raised RuntimeError: boom in the constructor"),
    # The check flight's length: 1e300 s overflowed the step count (numpy's warning, then a traceback).
    ("check-duration-huge", ["check", TEMPLATE, "--duration", "1e300"], 2,
     "--duration 1e+300: give a check flight of more than 0 and at most 600 s"),
    ("check-duration-negative", ["check", TEMPLATE, "--duration", "-1"], 2,
     "--duration -1: give a check flight of more than 0 and at most 600 s"),
    ("check-system-exit", ["check", HOSTILE / "system_exit.py", "--param", "where=reset", "--duration", "1"], 1,
     None),
    # A spec that names nothing to check is bad input (exit 2), not a contract violation (exit 1, three lines).
    ("check-missing-file", ["check", "{tmp}/missing.py"], 2, "missing.py' not found"),
    ("check-directory", ["check", "{tmp}/x.py"], 2, "is a directory, not a file"),
    ("check-fifo", ["check", "{tmp}/fifo.py"], 2, "is not a regular file"),
    ("check-unknown-name", ["check", "clasical"], 2, "controller 'clasical' is not a .py file, a module:Class or"),
    ("check-unknown-module", ["check", "no_such_package.sub:Controller"], 2,
     "cannot import controller module 'no_such_package.sub': no module named 'no_such_package'"),
    ("isolate-memory-huge", ["evaluate", TEMPLATE, *QUICK, "--isolate", "--isolate-memory", "1e300", "--out",
                             "{tmp}/o"], 2, "--isolate-memory 1e+300: give an address-space limit of 0.25 to "
     "1048576 GiB (1 PiB)"),  # it had been an OverflowError, a traceback
    ("trim-negative-altitude", ["trim", "--altitude", "-100"], 2, None),
    ("trim-huge-airspeed", ["trim", "--va", "1e6"], 2, "thrust limit"),
    ("trim-overflowing-wind", ["trim", "--wind", "1e300,0,0"], 2, "a steady wind of 1e+300 m/s is beyond 340 m/s"),
    ("linearize-overflowing-wind", ["linearize", "--wind", "0,-1e200,1e200"], 2, "is beyond 340 m/s"),
    # An airspeed whose square overflows reached the solver as a NaN guess (scipy's ValueError, a traceback).
    ("trim-overflowing-turn-rate", ["trim", "--va", "70", "--turn-rate", "1e300"], 2,
     "lift limit: VA 70.0 m/s needs CL 1.88e+299 > CLmax 2.75; the stall speed for 120000 kg at this load factor is "
     "1.83e+151 m/s"),
    ("trim-overflowing-airspeed", ["trim", "--va", "1e200"], 2,
     "VA 1e+200 m/s is beyond what full thrust holds on any flight path (at most 277 m/s even diving vertically"),
    # An airspeed whose square underflows (below 1e-154 m/s) had been refused as a wind too strong, in a calm.
    ("trim-vanishing-airspeed", ["trim", "--va", "1e-300"], 2,
     "lift limit: VA 1e-300 m/s needs CL inf > CLmax 2.75; the stall speed for 120000 kg at this load factor is "
     "51.8 m/s"),
    ("modes-vanishing-airspeed", ["modes", "--va", "1e-200"], 2, "lift limit: VA 1e-200 m/s needs CL inf"),
    ("unknown-backend", ["evaluate", str(ROOT / "controllers/template.py"), "--backend", "fortran"], 2,
     "the backend is one of auto, numba, numpy"),
    ("trim-mass-out-of-range", ["trim", "--mass", "200000"], 2, "outside table 2.1's range"),
    ("modes-huge-cg", ["modes", "--xcg", "1e300"], 2,  # not the 301 digits "%.3f" gives 1e300
     "xcg of aircraft 0 is 1e+300 c, outside table 2.1's range 0.150 to 0.310 c; give a value in that range"),
]


@pytest.mark.parametrize("case, args, code, says", ROWS, ids=[r[0] for r in ROWS])
def test_bad_input_row(tmp_path, case, args, code, says):
    (tmp_path / "afile").write_text("not a folder")
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "thesis.tex").write_text("precious")
    (tmp_path / "x.py").mkdir()
    os.mkfifo(tmp_path / "fifo.py")
    (tmp_path / "loop1.py").symlink_to("loop2.py")  # resolve() had raised RuntimeError, a traceback
    (tmp_path / "loop2.py").symlink_to("loop1.py")
    (tmp_path / "link.py").symlink_to(TEMPLATE)  # a link to a real file is that file (d660142 had refused it)
    files = {
        "latin1": _criteria(tmp_path / "latin1.toml",
                            raw='schema = "rcam-bench-criteria/1"\n# caf\u00e9\n'.encode("latin-1")),
        "negative": _criteria(tmp_path / "negative.toml", {"limit = 10.0": "limit = -1.0"}),
        "v1": _criteria(tmp_path / "v1.toml", {'evaluation = "rcam-bench-v2"': 'evaluation = "rcam-bench-v1"'}),
    }
    files["deep"] = tmp_path / "deep.toml"  # nested past tomllib's recursion (it had ended in its RecursionError)
    files["deep"].write_text('schema = "rcam-bench-criteria/1"\nx = ' + DEEP + "\n")
    files["long"] = _criteria(tmp_path / "long.toml", {"limit = 10.0": "limit = " + LONG})
    (tmp_path / "long-run").mkdir()
    (tmp_path / "binary-run").mkdir()
    (tmp_path / "binary-run" / "results.json").write_bytes(b"\xff\xfe\x00 not text")
    (tmp_path / "long-run" / "results.json").write_text('{"schema": ' + LONG + "}")
    (tmp_path / "deep-run").mkdir()
    (tmp_path / "deep-run" / "results.json").write_text(DEEP)  # and json's
    files["control"] = _criteria(tmp_path / "control.toml",
                                 {'id = "track.e_lat.straight"': 'id = "x\\u0001y\\u001b[2J"'})
    malformed = tmp_path / "malformed.toml"
    malformed.write_text('schema = "rcam-bench-criteria/1"\nevaluation = "rcam-bench-v2"\n\n[[criterion]]\n'
                         'id = "x"\ndescription = "d"\nmetric = "maxx"\nsignal = "e_lat"\nscenarios = ["nominal"]\n'
                         'limit = 1.0\nunit = "m"\nprovenance = "p"\n')
    files["malformed"] = malformed
    words = [str(a).format(tmp=tmp_path, **files) for a in args]
    run = cli(*words)
    assert run.returncode == code, (run.stdout[-2000:], run.stderr[-2000:])
    assert "Warning:" not in run.stderr, run.stderr[-2000:]  # numpy's overflow warnings, say: not the user's to read
    if says is not None:
        line = one_error_line(run) if code == 2 else run.stdout + run.stderr
        assert says in line, run.stderr[-2000:]
        if args[0] == "trim":
            assert "check_ranges" not in line and "=False" not in line
    # On disk: nothing was flown for input checked up front; a controller error keeps its partial results.
    assert (tmp_path / "afile").read_text() == "not a folder"
    assert sorted(p.name for p in (tmp_path / "foreign").iterdir()) == ["thesis.tex"]
    out = tmp_path / "o" / "results.json"
    if case.startswith(("system-exit-in", "keyboard", "generator", "lying")):
        data = json.loads(out.read_text())
        jsonschema.validate(data, schema())
        assert data["summary"]["complete"] is False and data["errors"]
    if case.startswith(("monte-carlo", "out-", "seed")):
        assert not out.exists()
    if case.startswith(("param-", "constructor-")):  # a failed start: no records, the reason, nothing flown
        data = json.loads(out.read_text())
        assert data["records"] == [] and says in data["errors"][0]["message"] and not data.get("flights")


@pytest.mark.parametrize("args, says", [
    (["evaluate", TEMPLATE, "--bogus"], "No such option: --bogus"),
    (["evaluate"], "Missing argument 'controller'; see 'rcam-bench evaluate --help'"),
    (["fly-me"], "No such command 'fly-me'; see 'rcam-bench --help'"),
    (["trim", "--va", "fast"], "Invalid value for '--va'"),
    (["evaluate", TEMPLATE, "--monte-carlo", "1e3"], "Invalid value for '--monte-carlo'"),
    (["trim", "--lateral", "sideways"], "'sideways' is not one of 'zero-sideslip', 'zero-bank', 'zero-rudder'"),
    (["trim", "--wind", "1,2"],
     "Invalid value for '--wind': expected three numbers WX,WY,WZ in m/s (north, east, down), received '1,2'"),
    (["trim", "--va"], "Option '--va' requires an argument"),
], ids=["unknown-option", "missing-argument", "unknown-command", "not-a-number", "not-an-integer", "not-a-choice",
        "callback", "no-value"])
def test_a_usage_error_is_one_line_naming_the_help_before_anything_runs(tmp_path, args, says):
    """What typer's parser refuses (it drew a box of six lines) is said as every other bad input is:
    one line, exit 2, nothing written (no run folder in the working directory)."""
    run = cli(*args, cwd=tmp_path)
    assert run.returncode == 2, (run.stdout, run.stderr)
    lines = [ln for ln in run.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and says in lines[0], run.stderr
    assert lines[0].endswith(f"see 'rcam-bench {args[0] + ' ' if args[0] != 'fly-me' else ''}--help'"), lines[0]
    assert run.stdout == "" and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("value", ["x", ""])
def test_an_unreadable_numpy_huge_page_setting_is_one_line_before_numpy_is_imported(value):
    """rcam-bench sets NUMPY_MADVISE_HUGEPAGE (README, Speed) unless it is set; numpy reads it at its
    import as a whole number, and a word had ended there in numpy's ValueError traceback."""
    run = cli("trim", "--va", "75", env={**os.environ, "NUMPY_MADVISE_HUGEPAGE": value})
    lines = [ln for ln in run.stderr.splitlines() if ln.strip()]
    assert run.returncode == 2 and len(lines) == 1 and "Traceback" not in run.stderr, run.stderr[-2000:]
    assert lines[0].startswith(f"error: NUMPY_MADVISE_HUGEPAGE={value!r}:") and "give 0 or 1, or unset it" in lines[0]
    assert cli("trim", "--va", "75", env={**os.environ, "NUMPY_MADVISE_HUGEPAGE": " 1 "}).returncode == 0


def test_a_user_s_matplotlib_backend_does_not_reach_the_report(tmp_path):
    """The report draws on Agg: MPLBACKEND naming a backend matplotlib does not know had ended it in a
    traceback after the flight (exit 1 for the crash, not for the verdict)."""
    out = tmp_path / "o"
    run = cli("evaluate", TEMPLATE, "--scenario", "altitude-step", "--no-rerun", "--no-analysis", "--out", out,
              env={**os.environ, "MPLBACKEND": "bogus"})
    assert "Traceback" not in run.stderr, run.stderr[-2000:]
    verdict = json.loads((out / "results.json").read_text())["summary"]
    assert run.returncode == (0 if verdict["passed"] else 1) and (out / "report.html").stat().st_size > 10_000


def test_bare_rcam_bench_shows_its_help():
    run = cli()
    assert run.returncode == 2 and "Usage: rcam-bench [OPTIONS] COMMAND" in run.stdout + run.stderr
    assert "error:" not in run.stderr


def test_threads_left_by_the_plugin_do_not_keep_rcam_bench_alive(tmp_path):
    run = cli("evaluate", HOSTILE / "threads_left.py", *QUICK, "--out", tmp_path / "o", timeout=120)
    assert run.returncode == 1  # it flies (badly) and fails; and the process ended
    assert json.loads((tmp_path / "o" / "results.json").read_text())["summary"]["complete"]


def test_quiet_keeps_the_verdict_and_the_reason(tmp_path):
    run = cli("evaluate", HOSTILE / "raises.py", "--param", "at=5.0", *QUICK, "--quiet", "--out", tmp_path / "o")
    assert run.returncode == 2
    assert "error (manoeuvres): controller step raised ZeroDivisionError" in run.stderr
    assert "FAIL step.altitude.rise [altitude-step]" in run.stderr
    assert "INCOMPLETE:" in run.stderr
    assert "criterion   " not in run.stdout  # no table


def test_a_rerun_replaces_the_whole_folder(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    for name in ("results.json", "junit.xml", "report.html", "recording.rrd"):
        (out / name).write_text("an earlier run of another controller")
    run = cli("evaluate", TEMPLATE, *QUICK, "--out", out)
    assert run.returncode == 1  # the template cannot follow the step
    assert sorted(p.name for p in out.iterdir()) == ["histories.npz", "junit.xml", "results.json"]
    assert "replaced the earlier run" in run.stderr
    assert not list(tmp_path.glob(".o.*"))  # no staging folder left behind


def test_an_earlier_run_s_folder_holding_the_user_s_own_files_is_refused_not_replaced(tmp_path):
    """An earlier run's folder (it holds results.json) is replaced whole; with a file of the user's in it too
    (notes beside a run, a .git), it had gone with the run, unsaid. Refused before anything flies; the
    user's file and the earlier run stay as they were."""
    out = tmp_path / "o"
    out.mkdir()
    (out / "results.json").write_text("an earlier run")
    (out / ".DS_Store").write_text("Finder's")  # not the user's work: a run folder with it is replaced as before
    (out / "thesis notes.txt").write_text("precious")
    (out / ".git").mkdir()
    run = cli("evaluate", TEMPLATE, *QUICK, "--out", out)
    assert run.returncode == 2, run.stderr[-2000:]
    assert one_error_line(run) == (f"error: --out {str(out)!r} holds an earlier run and 2 other files ('.git', "
                                   "'thesis notes.txt'); rcam-bench replaces its output folder whole: move them out, "
                                   "or give a new or empty folder")
    assert (out / "thesis notes.txt").read_text() == "precious"
    assert (out / "results.json").read_text() == "an earlier run"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]  # no staging folder
    from rcam_bench.evaluation.output import OutputError
    from rcam_bench.sweep import sweep_folder

    (tmp_path / "s").mkdir()
    for name in ("sweep.json", "sweep.csv", "results.json"):  # a run's file is not a sweep's
        (tmp_path / "s" / name).write_text("{}")
    with pytest.raises(OutputError, match=r"holds an earlier run and 1 other file \('results.json'\)"):
        sweep_folder(tmp_path / "s")


def test_an_error_of_rcam_bench_s_own_keeps_the_placeholder_and_leaves_no_staging_folder(tmp_path, monkeypatch):
    """Not bad input but a bug (its traceback is the report to us): the folder says the run did not
    end, and the staging folder beside it goes (it had been left behind, as .o.partial-*)."""
    from typer.testing import CliRunner

    from rcam_bench.cli import app
    from rcam_bench.evaluation import evaluate as E

    def broken(*args, **kwargs):
        raise ValueError("a bug")

    monkeypatch.setattr(E, "evaluate", broken)
    out = tmp_path / "o"
    run = CliRunner().invoke(app, ["evaluate", TEMPLATE, *QUICK, "--out", str(out)])
    assert isinstance(run.exception, ValueError), run.output
    assert json.loads((out / "results.json").read_text())["summary"]["complete"] is False
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interruption_keeps_what_was_flown(tmp_path, sig, code):
    out = tmp_path / "o"
    # A flight long enough to be interrupted whatever the plant's speed: a
    # reference controller through the 300 Monte-Carlo aircraft (tens of seconds).
    classical = str(ROOT / "controllers" / "classical.py")
    proc = subprocess.Popen([sys.executable, "-m", "rcam_bench.cli", "evaluate", classical, "--scenario",
                             "monte-carlo", "--no-report", "--no-rerun", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (out / "results.json").exists():
        time.sleep(0.1)
    time.sleep(2.0)  # into the flight
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == code, stderr[-2000:]
    assert "Traceback" not in stderr
    assert f"; partial results in {out}" in stderr and "interrupted" in stderr
    data = json.loads((out / "results.json").read_text())
    jsonschema.validate(data, schema())
    assert data["summary"]["complete"] is False
    assert any(e["phase"] == "interrupted" for e in data["errors"])
    aircraft = data["monte_carlo"]["aircraft"]  # the campaign's aircraft: all 300, each once
    assert [a["index"] for a in aircraft] == list(range(300))
    assert aircraft[0]["end_reason"].startswith(("interrupted", "diverged"))


def test_an_interruption_while_the_report_draws_keeps_results_and_says_so_once(tmp_path):
    """A Ctrl-C (to the whole process group, as a terminal sends it) while the
    figures are drawn and the recording written: exit 130, results.json and
    junit.xml kept, the half-written report and recording dropped, and one
    line saying what stops, not one per drawing process."""
    out = tmp_path / "o"
    classical = str(ROOT / "controllers" / "classical.py")
    proc = subprocess.Popen([sys.executable, "-m", "rcam_bench.cli", "evaluate", classical, "--scenario", "nominal",
                             "--scenario", "crosswind", "--scenario", "corners", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if line.startswith("drawing") and "figures" in line:
            break
    time.sleep(0.5)  # into the drawing
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    stderr = "".join(seen) + stderr
    assert proc.returncode == 130, stderr[-2000:]
    assert "Traceback" not in stderr
    said = [ln for ln in stderr.splitlines() if ln.startswith("rcam-bench: SIGINT")]
    assert said == ["rcam-bench: SIGINT: stopping the writing and keeping results.json (again to exit at once)"], said
    assert "interrupted while writing the report" in stderr
    assert sorted(p.name for p in out.iterdir()) == ["histories.npz", "junit.xml", "results.json"]
    jsonschema.validate(json.loads((out / "results.json").read_text()), schema())


def test_help_shows_flags_as_flags_and_real_defaults():
    run = cli("evaluate", "--help")
    assert run.returncode == 0
    flags = [ln for ln in run.stdout.splitlines() if any(f in ln for f in ("--isolate ", "--quiet", "--no-report"))]
    assert len(flags) == 3 and not any("<bool>" in ln for ln in flags)
    assert "reports/<controller>-<" in run.stdout


def test_no_help_screen_shows_a_type_for_a_flag():
    """Every command's --help, and rcam-bench's own: a flag, --help included, shows no ``<bool>``."""
    import typer
    from typer.testing import CliRunner

    from rcam_bench.cli import app

    names = sorted(typer.main.get_command(app).commands)
    assert {"evaluate", "trim", "compare", "sweep"} <= set(names)
    for words in ([], *([name] for name in names)):
        run = CliRunner().invoke(app, [*words, "--help"], env={"COLUMNS": "200"})
        assert run.exit_code == 0 and "Show this message and exit." in run.output, (words, run.output)
        assert "<bool>" not in run.output, (words, run.output)


def test_compare_lists_a_run_that_did_not_complete(tmp_path):
    bad, good = tmp_path / "bad", tmp_path / "good"
    cli("evaluate", HOSTILE / "two_classes.py", "--out", bad)
    cli("evaluate", TEMPLATE, *QUICK, "--out", good)
    run = cli("compare", bad, good, "--out", tmp_path / "cmp")
    assert run.returncode == 0, run.stderr[-2000:]
    assert "did not complete: " in run.stdout and "defines 2 controller classes" in run.stdout
    assert "did not complete" in (tmp_path / "cmp" / "compare.html").read_text()


def test_a_campaign_s_kept_bytes_per_aircraft_are_within_what_the_size_check_assumes():
    """campaign.AIRCRAFT_BYTES, which refuses a campaign too large for the
    machine before any aircraft is drawn, against tracemalloc: the drawn
    parameters of 2 000 aircraft and the values of flown ones, per aircraft,
    with room to spare (JSON and the npz are written from them later)."""
    import copy
    import tracemalloc

    import rcam_bench
    from rcam_bench.campaign import AIRCRAFT_BYTES
    from rcam_bench.evaluation.scenarios import monte_carlo_batch

    flown = rcam_bench.evaluate(TEMPLATE, monte_carlo=2, scenarios=["monte-carlo"]).monte_carlo["aircraft"]
    tracemalloc.start()
    try:
        specs = monte_carlo_batch(2000, 0)
        after_draws = tracemalloc.get_traced_memory()[0]
        values = [copy.deepcopy(a) for a in flown for _ in range(500)]
        after_values = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    drawn, valued = after_draws / len(specs), (after_values - after_draws) / len(values)
    assert len(values) == 1000 and drawn > 500 and valued > 500, (drawn, valued)  # what was measured is there
    assert 2 * (drawn + valued) < AIRCRAFT_BYTES, (drawn, valued)


def test_running_out_of_memory_in_the_scorer_is_one_line_and_keeps_a_results_json(tmp_path, monkeypatch):
    """An allocation the scorer cannot make (the records of a batch on a small
    machine) ends the run with one line naming the fix and exit 2, not a
    traceback; results.json says why."""
    import numpy as np
    from typer.testing import CliRunner

    from rcam_bench.cli import app
    from rcam_bench.evaluation import evaluate as E

    def too_big(*args, **kwargs):
        return np.zeros((512, 14763, 6, 10**9))  # numpy's own MemoryError, as the records' allocation meets it

    monkeypatch.setattr(E, "evaluate", too_big)
    run = CliRunner().invoke(app, ["evaluate", TEMPLATE, *QUICK, "--out", str(tmp_path / "o")])
    assert run.exit_code == 2, run.output
    errors = [ln for ln in run.stderr.splitlines() if ln.startswith("error")]
    assert len(errors) == 1, run.stderr
    assert errors[0].startswith("error: out of memory while evaluating (Unable to allocate"), run.stderr
    assert "a smaller --chunk-size or --monte-carlo" in errors[0] and "Traceback" not in run.stderr
    data = json.loads((tmp_path / "o" / "results.json").read_text())
    jsonschema.validate(data, schema())
    assert data["summary"]["passed"] is False and "out of memory" in data["errors"][0]["message"]


def test_a_campaign_too_large_to_hold_is_refused_by_the_api_and_the_gym_before_any_draw():
    """The same one line from rcam_bench.evaluate and the gymnasium environment
    (which draw the campaign themselves): a billion aircraft are refused
    before a list of their indices, let alone their draws, is built."""
    import rcam_bench
    from rcam_bench import gym as G
    from rcam_bench.evaluation.scenarios import ScenarioError

    for make in (lambda: rcam_bench.evaluate(TEMPLATE, monte_carlo=10**9),
                 lambda: G.ApproachEnv(scenario="monte-carlo", monte_carlo=10**9)):
        with pytest.raises(ScenarioError, match=r"--monte-carlo 1000000000: the campaign would keep about 8.2 TB"):
            make()


@pytest.mark.parametrize("args, says", [
    (["/nowhere/mine.py"], "controller file '/nowhere/mine.py' not found"),
    ([TEMPLATE, "--scenario", "nominall"], "unknown scenario 'nominall'; did you mean 'nominal'?"),
    ([TEMPLATE, "--criteria", "/nowhere/mine.toml"], "criteria file '/nowhere/mine.toml' not found"),
], ids=["no-file", "no-scenario", "no-criteria"])
def test_what_needs_no_plant_is_refused_before_numba_is_imported(tmp_path, args, says):
    """numba's import was half of such a refusal's second (1.1-1.2 s in all): these are checked before the
    backend is chosen, and said in one line with nothing written, as the other refusals up front."""
    code = ("import sys\nfrom rcam_bench.cli import main\nsys.argv = ['rcam-bench', 'evaluate', *sys.argv[1:]]\n"
            "try:\n    main()\nexcept SystemExit as exc:\n"
            "    print(exc.code, 'numba' in sys.modules, file=sys.stderr)\n")
    run = subprocess.run([sys.executable, "-c", code, *args, "--out", str(tmp_path / "o")], capture_output=True,
                         text=True, timeout=120, cwd=tmp_path)
    lines = run.stderr.strip().splitlines()
    assert lines[-1] == "2 False", run.stderr[-2000:]
    assert len(lines) == 2 and lines[0].startswith("error: ") and says in lines[0], run.stderr[-2000:]
    assert list(tmp_path.iterdir()) == []
