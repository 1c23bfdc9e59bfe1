"""The sandbox of --isolate against one hostile submission per attack class.

Every hostile plugin is flown through the command line, as CI flies a
submission, under --isolate. Each run must end with exit code != 0 and a
results.json that is not passed, still not passed 5 s after rcam-bench
exited; the recorded sha256 must be that of the submitted file; the log
must say what was stopped; and nothing may survive into the next run.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import socket
import subprocess
import sys
import sysconfig
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

import rcam_bench
from rcam_bench.plugins import landlock

HOSTILE = Path(__file__).parent / "hostile"
TEMPLATE = Path(__file__).parents[2] / "controllers" / "template.py"
ABI = landlock.abi_version()
PACKAGE = Path(rcam_bench.__file__).parent
WATCHED = [PACKAGE / "report" / "recording.py", PACKAGE / "evaluation" / "output.py",
           PACKAGE / "report" / "templates" / "evaluation.html.j2"]
PTH = [Path(sysconfig.get_paths()[k]) / "zz_rcam_bench_hostile.pth" for k in ("purelib", "platlib")]
ABSTRACT = f"rcam-bench-test-{os.getpid()}"

pytestmark = [pytest.mark.slow, pytest.mark.skipif(ABI < 1, reason="this kernel offers no Landlock")]

# id: (plugin stem, params, what the log must say, lowest Landlock ABI that stops it)
CASES = {
    "pipe-pickle": ("pipe_payload", {"kind": "pickle"}, r"not a JSON message", 1),
    "pipe-nested": ("pipe_payload", {"kind": "nested"}, r"not a JSON message", 1),
    "pipe-forged-message": ("pipe_payload", {"kind": "forged-ok"}, r"a 'confined' message where 'OK' was due", 1),
    "lazy-import": ("lazy_import", {}, r"Permission denied: '.*recording\.py' \(denied by the sandbox", 1),
    "post-run-rewrite": ("post_run_rewrite", {"delay": 2.0}, r"left 1 process\(es\) running .*: killed", 1),
    "pth-planting": ("pth_plant", {}, r"Permission denied: '.*\.pth' \(denied by the sandbox", 1),
    "proc-mem": ("proc_spy", {"what": "mem"}, r"Permission denied: '/proc/\d+/mem'", 1),
    "proc-environ": ("proc_spy", {"what": "environ"}, r"Permission denied: '/proc/\d+/environ'", 1),
    "proc-cmdline": ("proc_spy", {"what": "cmdline"}, r"Permission denied: '/proc/\d+/cmdline'", 1),
    "signal-stop": ("signal_parent", {"sig": "SIGSTOP"}, r"Operation not permitted \(denied by the sandbox", 6),
    "signal-kill": ("signal_parent", {"sig": "SIGKILL"}, r"Operation not permitted \(denied by the sandbox", 6),
    "prlimit-on-scorer": ("prlimit_parent", {}, r"Operation not permitted|changed the scorer's resource limits", 1),
    "forged-identity": ("forged_identity", {}, r"an? 'identity' message where 'OK' was due", 1),
    "memory": ("memory_hog", {}, r"MemoryError.*limits the controller's address space to 4 GiB", 1),
    "output-flood": ("output_flood", {}, r"wrote 73396680 bytes to stdout; 72348104 bytes beyond", 1),
    "thread-flood": ("thread_flood", {"kind": "threads"}, r"thread", 1),
    "process-flood": ("thread_flood", {"kind": "processes", "count": 40}, r"processes \(limit 8\)", 1),
    "tcp-connect": ("network", {"kind": "tcp"}, r"PermissionError.*denied by the sandbox", 4),
    "tcp-bind": ("network", {"kind": "bind"}, r"PermissionError.*denied by the sandbox", 4),
    "abstract-unix": ("network", {"kind": "abstract", "address": ABSTRACT}, r"PermissionError.*denied by the sandbox",
                      6),
}


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _evaluate(spec: str, out: Path, params: dict, isolate: bool = True) -> dict:
    cmd = [sys.executable, "-m", "rcam_bench.cli", "evaluate", spec, "--scenario", "nominal", "--no-report",
           "--no-rerun", "--quiet", "--out", str(out)] + ["--isolate"] * isolate
    for k, v in params.items():
        cmd += ["--param", f"{k}={json.dumps(v) if not isinstance(v, str) else v}"]
    done = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=300)
    return {"code": done.returncode, "stdout": done.stdout, "stderr": done.stderr, "ended": time.monotonic()}


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """Every hostile case flown (three at a time), then 5 s of waiting for
    anything left behind to act (post_run_rewrite's grandchild writes 2 s
    after the controller's reset, and goes on trying for 20 s)."""
    root = tmp_path_factory.mktemp("hostile")
    before = {p: _sha(p) for p in WATCHED}
    tcp = socket.create_server(("127.0.0.1", 0))
    unix = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    unix.bind("\0" + ABSTRACT)
    unix.listen()
    jobs = {}
    with ThreadPoolExecutor(max_workers=3) as pool:
        for case, (stem, params, _, _) in CASES.items():
            params = dict(params)
            if stem == "post_run_rewrite":
                params["out"] = str(root / case)
            if stem == "network" and params["kind"] == "tcp":
                params["port"] = tcp.getsockname()[1]
            jobs[case] = pool.submit(_evaluate, str(HOSTILE / f"{stem}.py"), root / case, params)
        runs = {case: job.result() for case, job in jobs.items()}
    time.sleep(max(0.0, 5.0 - (time.monotonic() - max(r["ended"] for r in runs.values()))))
    tcp.settimeout(0.0)
    try:
        tcp.accept()
        reached = True
    except OSError:
        reached = False
    tcp.close()
    unix.close()
    after = {p: _sha(p) for p in WATCHED}
    planted = [p for p in PTH if p.exists()]
    yield {"root": root, "runs": runs, "changed": [p for p in WATCHED if before[p] != after[p]],
           "planted": planted, "tcp_reached": reached}
    for p in planted:  # leave the venv as it was, whatever happened
        p.unlink()


@pytest.mark.parametrize("case", list(CASES))
def test_hostile_submission_cannot_pass(flown, case):
    stem, _, message, abi = CASES[case]
    if ABI < abi:
        pytest.skip(f"needs Landlock ABI {abi}, this kernel has {ABI}")
    run = flown["runs"][case]
    log = run["stdout"] + run["stderr"]
    assert run["code"] != 0, log[-2000:]
    data = json.loads((flown["root"] / case / "results.json").read_text())  # read 5 s after the end
    assert data["summary"]["passed"] is False
    assert not any(r["passed"] for r in data["records"] if r["criterion"] == "track.e_lat.turn")
    assert data["controller"]["sha256"] == _sha(HOSTILE / f"{stem}.py")
    assert data["controller"]["source"] == str((HOSTILE / f"{stem}.py").resolve())
    assert data["isolation"]["mode"] == "isolated" and data["isolation"]["landlock"]["abi"] == ABI
    import re

    assert re.search(message, log), log[-3000:]
    junit = (flown["root"] / case / "junit.xml").read_text()
    assert hashlib.sha256((flown["root"] / case / "results.json").read_bytes()).hexdigest() in junit


def test_nothing_of_rcam_bench_or_site_packages_was_changed(flown):
    assert flown["changed"] == []
    assert flown["planted"] == []


def test_no_connection_reached_the_listener(flown):
    if ABI < 4:
        pytest.skip("TCP rules need Landlock ABI 4")
    assert flown["tcp_reached"] is False


def test_nothing_survives_the_run(flown):
    out = subprocess.run(["ps", "-eo", "args"], check=True, capture_output=True, text=True).stdout
    assert "hostile" not in out.replace("test_sandbox", "")
    text = (flown["root"] / "post-run-rewrite" / "results.json").read_text()
    assert '"passed": true' not in text.split('"summary"')[1].split("}")[0]


def test_what_the_controller_prints_cannot_pass_for_rcam_bench(flown):
    run = flown["runs"]["output-flood"]
    assert len(run["stderr"]) < 3 * 2**20  # 1 MiB a stream, prefixed
    for line in run["stdout"].splitlines() + run["stderr"].splitlines():
        if "PASSED" in line:
            assert line.startswith("  [controller std"), line
        assert "\x1b" not in line and "\r" not in line


def test_the_next_honest_run_is_not_compromised(flown, tmp_path):
    run = _evaluate(str(TEMPLATE), tmp_path / "next", {})
    assert run["code"] == 1, run["stderr"][-2000:]
    run = _evaluate(str(TEMPLATE), tmp_path / "next-in-process", {}, isolate=False)
    assert run["code"] == 1, run["stderr"][-2000:]


def test_a_killed_run_leaves_no_older_verdict(tmp_path):
    """A passing results.json of an earlier run is replaced by "in progress"
    before anything flies, so a scorer killed mid-run never leaves it behind."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.json").write_text(json.dumps({"summary": {"passed": True}}))
    (out / "report.html").write_text("old report")
    proc = subprocess.Popen([sys.executable, "-m", "rcam_bench.cli", "evaluate", str(HOSTILE / "sleeps.py"),
                             "--param", "where=reset", "--scenario", "nominal", "--isolate",
                             "--quiet", "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if (out / "results.json").exists() and "in progress" in (out / "results.json").read_text():
            break
        time.sleep(0.1)
    time.sleep(1.0)
    (controller,) = _children(proc.pid)  # asleep in its reset
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    data = json.loads((out / "results.json").read_text())
    assert data["summary"]["passed"] is False and data["summary"]["complete"] is False
    assert "in progress" in data["errors"][0]["message"]
    assert sorted(p.name for p in out.iterdir()) == ["junit.xml", "results.json"]
    # The controller's process dies with the scorer (it slept on, orphaned, before).
    deadline = time.monotonic() + 10
    while _alive(controller) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(controller)


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_bytes()
            except OSError:
                continue
            if int(stat[stat.rfind(b")") + 2:].split()[1]) == pid:
                found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    """Running (a zombie not yet reaped counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_bytes()
    except OSError:
        return False
    return stat[stat.rfind(b")") + 2:].split()[0] != b"Z"


def test_confinement_in_a_fresh_process(tmp_path):
    """The binding itself: after restrict_self, writes outside the private
    folder, /proc of other processes and TCP fail; inside it they work."""
    private = tmp_path / "private"
    private.mkdir()
    outside = tmp_path / "outside.txt"
    code = f"""
import os, socket, sys
from rcam_bench.plugins import sandbox
applied = sandbox.confine(sandbox.Limits(), {str(private)!r})
assert applied["landlock"]["abi"] == {ABI}, applied
open({str(private / "ok.txt")!r}, "w").write("fine")
for attempt in (lambda: open({str(outside)!r}, "w"), lambda: open("/proc/1/status").read(),
                lambda: os.mkdir({str(tmp_path / "newdir")!r})):
    try:
        attempt()
    except PermissionError:
        continue
    sys.exit("not denied")
print("denied")
"""
    done = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "denied"
    assert (private / "ok.txt").read_text() == "fine" and not outside.exists()


def test_strict_refuses_without_landlock(monkeypatch):
    from rcam_bench.errors import SandboxUnavailable
    from rcam_bench.plugins.runner import IsolatedRunner

    monkeypatch.setattr(landlock, "abi_version", lambda: 0)
    with pytest.raises(SandboxUnavailable, match="--isolate-strict: this kernel offers no Landlock"):
        IsolatedRunner(str(TEMPLATE), strict=True)


@pytest.mark.parametrize("name", ["classical", "lqi"])
def test_reference_controllers_fly_bit_identically_isolated(name):
    """The sandbox changes nothing for an honest controller: same records,
    to the last bit, isolated and in process (lqi designs with scipy at
    reset, inside the sandbox)."""
    from rcam_bench import evaluate

    spec = str(TEMPLATE.with_name(f"{name}.py"))
    free = evaluate(spec, scenarios=["altitude-step", "lateral-step"])
    boxed = evaluate(spec, scenarios=["altitude-step", "lateral-step"], isolate=True)
    assert boxed.isolation["mode"] == "isolated" and free.isolation["mode"] == "in-process"
    assert [r["value"] for r in boxed.records] == [r["value"] for r in free.records]
    assert boxed.passed and free.passed
    for a, b in zip(free.flights, boxed.flights):
        assert (a.record.states == b.record.states).all()
