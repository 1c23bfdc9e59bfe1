"""Monte-Carlo campaigns in chunks, in process and on a real dask LocalCluster.

The controller is the template (wings level): it leaves the path in the
turn, so each aircraft flies about 50 s and ends at its own time, with
values that depend on its draws. Every comparison is against an
in-process run of the same campaign, which flies all of it in one batch.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from rcam_bench.campaign import CampaignError, ControllerPayload, Job, fingerprint, fly_chunk
from rcam_bench.evaluation.criteria import load_criteria
from rcam_bench.evaluation.evaluate import evaluate
from rcam_bench.evaluation.output import _clean, read_monte_carlo, write_results

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
TEMPLATE = str(ROOT / "controllers" / "template.py")
SCHEMA = json.loads((ROOT / "rcam_bench" / "evaluation" / "results.schema.json").read_text())
N = 6
RUN_ONLY = ("created_utc", "timing", "command_line", "execution")  # how the run went, not what it measured


def comparable(results, folder: Path) -> dict:
    """results.json as written, without what describes the run rather than the flights."""
    data = write_results(results, folder)
    jsonschema.validate(data, SCHEMA)
    data = json.loads(json.dumps(data))
    for key in RUN_ONLY:
        data.pop(key)
    for f in data["flights"]:
        f.pop("wall_time_s")
    return data


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0", env={"NUMBA_NUM_THREADS": "1"}) as c:
        yield c


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The campaign (and the nominal scenario) flown in this process, in one batch."""
    folder = tmp_path_factory.mktemp("in-process")
    res = evaluate(TEMPLATE, scenarios=["nominal", "monte-carlo"], monte_carlo=N, seed=3)
    assert res.execution == {"engine": "in-process", "chunk_size": 512, "chunks": 1}
    return comparable(res, folder), folder


@pytest.mark.parametrize("chunk_size", [1, 4])
def test_results_do_not_depend_on_chunks_or_workers(cluster, reference, tmp_path, chunk_size):
    ref, ref_folder = reference
    res = evaluate(TEMPLATE, scenarios=["nominal", "monte-carlo"], monte_carlo=N, seed=3,
                   scheduler=cluster.scheduler_address, chunk_size=chunk_size)
    assert res.execution["engine"] == "dask.distributed" and res.execution["workers"] == 2
    assert res.execution["chunks"] == -(-N // chunk_size)
    got = comparable(res, tmp_path)
    assert got == ref  # bit for bit: every value, verdict, bound and the npz's SHA-256
    assert (tmp_path / "monte_carlo.npz").read_bytes() == (ref_folder / "monte_carlo.npz").read_bytes()
    cols = read_monte_carlo(tmp_path / "monte_carlo.npz")
    assert cols["index"].tolist() == list(range(N))
    # The aircraft really differ (draws, ends): equality is not that of constants.
    assert len(set(cols["end_time"].tolist())) == N and np.all(cols["end_time"] > 20.0)
    assert [a["end_reason"] for a in got["monte_carlo"]["aircraft"]] == list(cols["end_reason"])
    # What a worker holds is within what the size check of a local cluster assumes (campaign.local_cluster).
    import resource

    from distributed import Client

    from rcam_bench.campaign import FLYING_BYTES, WORKER_BYTES

    with Client(cluster) as client:
        peaks = client.run(resource.getrusage, resource.RUSAGE_SELF)
    assert len(peaks) == 2
    for usage in peaks.values():  # ru_maxrss: KiB, the worker's peak over every chunk it flew
        assert usage.ru_maxrss * 1024 <= WORKER_BYTES + chunk_size * FLYING_BYTES, usage.ru_maxrss
    if chunk_size == 1:
        # The report's command re-flies a criterion's worst aircraft alone, with the values it has in the campaign.
        from rcam_bench.evaluation.output import refly_command
        from rcam_bench.report.evaluation import refly_rows

        worst = got["monte_carlo"]["criteria"]["turb.max.e_lat"]["worst_aircraft"]["index"]
        rows = {r["criterion"]: r["command"] for r in refly_rows(got)}
        assert rows["turb.max.e_lat"] == refly_command(got, worst)
        assert rows["turb.max.e_lat"].endswith(f"--monte-carlo {N} --seed 3 --monte-carlo-aircraft {worst}")
        alone = evaluate(TEMPLATE, monte_carlo=N, seed=3, monte_carlo_aircraft=worst)
        [entry] = alone.monte_carlo["aircraft"]
        assert json.loads(json.dumps(_clean(entry))) == got["monte_carlo"]["aircraft"][worst]


def test_a_local_cluster_starts_one_worker_a_chunk_at_most(monkeypatch):
    """--workers beyond the campaign's chunks start no idle processes (1 000
    asked for on a 2-core machine had started 1 000 dask workers)."""
    from rcam_bench import campaign as C

    started = []

    class Engine:
        def __init__(self, workers, scheduler):
            started.append(workers)
            raise CampaignError("no cluster in this test")

    monkeypatch.setattr(C, "DaskEngine", Engine)
    crit = load_criteria(None)
    # (workers asked for, chunk size, chunks of the N = 6 aircraft, processes started)
    for workers, chunk_size, chunks, expected in ((50, 2, 3, 3), (2, 2, 3, 2), (50, None, 1, 1)):
        campaign = C.Campaign(TEMPLATE, params={}, isolate=False, strict=False, limits=None, step_timeout=None,
                              backend="numpy", criteria=crit, n=N, seed=0, workers=workers, chunk_size=chunk_size)
        with pytest.raises(CampaignError, match="no cluster"):
            campaign.start()
        assert len(campaign.chunks) == chunks and started.pop() == expected


def test_a_sweep_says_how_many_worker_processes_its_tasks_started(monkeypatch, tmp_path):
    """As evaluate does: --workers beyond a sweep's tasks start one process a task, and the sweep says so."""
    from typer.testing import CliRunner

    from rcam_bench import campaign as C
    from rcam_bench.cli import app

    asked = []

    class Engine(C.InProcessEngine):  # the tasks run here; the engine reports the workers it was given
        def __init__(self, workers, scheduler):
            super().__init__()
            asked.append(workers)

        def describe(self):
            return {"workers": asked[-1], "scheduler": None}

    monkeypatch.setattr(C, "DaskEngine", Engine)
    run = CliRunner().invoke(app, ["sweep", TEMPLATE, "--param", "k_phi=0.5,1.5", "--scenario", "altitude-step",
                                   "--workers", "7", "--out", str(tmp_path / "sweep")])
    assert run.exit_code == 0, run.output
    assert asked == [2]  # two points, each one task of fixed flights
    assert ("--workers 7: the sweep had 2 tasks (each point's fixed flights and Monte-Carlo chunks), so 2 worker "
            "processes started") in run.output
    assert json.loads((tmp_path / "sweep" / "sweep.json").read_text())["execution"]["workers"] == 2


def test_a_sweep_refuses_a_bad_out_before_it_flies_and_replaces_its_own_earlier_folder(monkeypatch, tmp_path):
    """--out is checked before the first flight (a file, a folder of other files, an empty name had
    been found after the whole sweep had flown), and a sweep's folder (it holds sweep.json) is
    replaced by the next sweep into it (it had been refused as a folder of other files)."""
    from typer.testing import CliRunner

    from rcam_bench import sweep as S
    from rcam_bench.cli import app

    flown = []
    real = S.sweep
    monkeypatch.setattr(S, "sweep", lambda *a, **kw: flown.append(1) or real(*a, **kw))
    (tmp_path / "afile").write_text("not a folder")
    (tmp_path / "thesis").mkdir()
    (tmp_path / "thesis" / "thesis.tex").write_text("precious")
    args = ["sweep", TEMPLATE, "--param", "k_phi=0.5,1.5", "--scenario", "altitude-step", "--quiet", "--out"]
    for out, says in ((tmp_path / "afile", "is a file, not a folder"),
                      (tmp_path / "thesis", "holds other files and no sweep.json"), ("", "names no folder")):
        run = CliRunner().invoke(app, args + [str(out)])
        assert run.exit_code == 2 and says in run.output, run.output
    assert flown == []
    assert (tmp_path / "thesis" / "thesis.tex").read_text() == "precious"
    for k_phi in ("0.5,1.5", "1.0,2.0"):
        args[3] = f"k_phi={k_phi}"
        run = CliRunner().invoke(app, args + [str(tmp_path / "sweep")])
        assert run.exit_code in (0, 1), run.output
    assert flown == [1, 1]
    assert [p["params"]["k_phi"] for p in json.loads((tmp_path / "sweep" / "sweep.json").read_text())["points"]] \
        == [1.0, 2.0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "sweep", "thesis"]  # no staging folder left


def test_in_process_chunks_equal_one_batch(reference, tmp_path):
    ref, _ = reference
    res = evaluate(TEMPLATE, scenarios=["nominal", "monte-carlo"], monte_carlo=N, seed=3, chunk_size=4)
    assert res.execution == {"engine": "in-process", "chunk_size": 4, "chunks": 2}
    assert comparable(res, tmp_path) == ref


def test_a_chunk_larger_than_a_batch_flies_in_batches(reference, tmp_path, monkeypatch):
    from rcam_bench import campaign

    ref, _ = reference
    monkeypatch.setattr(campaign, "MAX_BATCH", 2)  # 6 aircraft: a batch of 2 here, then one chunk of 4 in 2 batches
    res = evaluate(TEMPLATE, scenarios=["nominal", "monte-carlo"], monte_carlo=N, seed=3, chunk_size=4)
    assert res.execution == {"engine": "in-process", "chunk_size": 4, "chunks": 2}
    assert comparable(res, tmp_path) == ref


def test_a_killed_worker_loses_no_aircraft(reference, tmp_path):
    from distributed import Client, LocalCluster

    ref, _ = reference
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0", env={"NUMBA_NUM_THREADS": "1"}) as c, Client(c) as watcher:
        pids = watcher.run(os.getpid)
        killed = []

        def kill_one_busy_worker():
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                busy = [w for w, tasks in watcher.processing().items() if tasks]
                if busy:
                    time.sleep(0.5)  # into its chunk's flight
                    os.kill(pids[busy[0]], signal.SIGKILL)
                    killed.append(busy[0])
                    return
                time.sleep(0.05)

        t = threading.Thread(target=kill_one_busy_worker)
        t.start()
        res = evaluate(TEMPLATE, scenarios=["nominal", "monte-carlo"], monte_carlo=N, seed=3,
                       scheduler=c.scheduler_address, chunk_size=2)
        t.join()
    assert killed, "no worker was busy to be killed"
    assert res.complete, res.errors
    got = comparable(res, tmp_path)
    assert [a["index"] for a in got["monte_carlo"]["aircraft"]] == list(range(N))  # each once
    assert got == ref


def test_a_worker_its_nanny_restarts_while_leftovers_are_killed_is_spared():
    """What failed the test above once (a fresh clone's run): the worker the
    test killed was restarted by its nanny while the scorer killed the
    controller's leftovers, with the cluster's processes taken once, so the
    new worker was killed as a leftover, and the next, three times over,
    and the run was marked incomplete. Asked each round, the cluster's
    processes are spared from the moment the nanny knows them; a leftover
    is still killed."""
    from rcam_bench.plugins.sandbox import kill_descendants, now_ticks

    tick = now_ticks()
    worker = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    leftover = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    asked = []

    def cluster():  # the nanny records its new worker's pid after the first look
        asked.append(1)
        return {worker.pid} if len(asked) > 1 else set()

    try:
        killed = kill_descendants(tick, exclude=cluster)
        assert killed == [leftover.pid]  # and reaped by it
        assert not Path(f"/proc/{leftover.pid}").exists()
        assert worker.poll() is None and len(asked) >= 2
    finally:
        for p in (worker, leftover):
            p.kill()
            p.wait()


RAISES = '''
from rcam_bench.controller import BaseController
import numpy as np

class Raises(BaseController):
    name = "raises"
    def step(self, t, m, r):
        if t >= 2.0:
            raise RuntimeError("gain table ran out")
        return np.zeros((5, self.n))
'''


def test_a_raising_controller_is_a_controller_error_in_each_chunk(cluster, tmp_path):
    ctl = tmp_path / "raises.py"
    ctl.write_text(RAISES)
    res = evaluate(str(ctl), scenarios=["monte-carlo"], monte_carlo=4, seed=0, scheduler=cluster.scheduler_address,
                   chunk_size=2)
    assert not res.complete and res.exit_code == 2
    steps = [e for e in res.errors if e["phase"] == "step"]
    assert sorted(e["flight"] for e in steps) == ["monte-carlo aircraft 0-1", "monte-carlo aircraft 2-3"]
    assert all("gain table ran out" in e["message"] and e["t"] == pytest.approx(2.0) for e in steps)
    aircraft = res.monte_carlo["aircraft"]
    assert [a["index"] for a in aircraft] == [0, 1, 2, 3]
    assert not any(a["verdict"]["mc.safety"] for a in aircraft)


def test_a_worker_of_another_version_is_refused(tmp_path):
    from distributed import Client, LocalCluster

    def other_version():
        import rcam_bench

        rcam_bench.__version__ = "0.0.0-other"

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0", env={"NUMBA_NUM_THREADS": "1"}) as c, Client(c) as client:
        client.run(other_version)
        with pytest.raises(CampaignError) as err:
            evaluate(TEMPLATE, scenarios=["monte-carlo"], monte_carlo=2, scheduler=c.scheduler_address)
    msg = str(err.value)
    assert "\n" not in msg and "runs rcam-bench 0.0.0-other, this client" in msg and "install" in msg


def test_a_chunk_checks_versions_and_bytes_on_arrival():
    """A worker that joins after the start still checks the client's
    versions, and a controller file whose bytes changed on the way is refused."""
    crit = load_criteria()
    other = dict(fingerprint(), numpy="1.0.0")
    job = Job(ControllerPayload.of(TEMPLATE), None, False, False, None, 10.0, "numpy", crit, 2, 0, other)
    with pytest.raises(CampaignError, match=r"runs numpy \S+, this client 1\.0\.0"):
        fly_chunk(job, [0])
    good = ControllerPayload.of(TEMPLATE)
    bad = ControllerPayload(good.spec, good.name, good.data + b"\n# changed", good.sha256)
    with pytest.raises(CampaignError, match="arrived with SHA-256"):
        bad.unpack()
    spec, folder = good.unpack()
    assert Path(spec).read_bytes() == Path(TEMPLATE).read_bytes() and Path(spec).parent == Path(folder)


def test_in_process_runs_import_no_dask():
    code = ("import sys; from rcam_bench.evaluation.evaluate import evaluate; "
            f"r = evaluate({TEMPLATE!r}, scenarios=['monte-carlo'], monte_carlo=2, chunk_size=1); "
            "assert r.complete; print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]"


MARKS_START = '''
import os
from pathlib import Path

import numpy as np

from rcam_bench.controller import BaseController


class MarksStart(BaseController):
    name = "marks-start"
    def reset(self, n, info):
        super().reset(n, info)
        with open(os.environ["MARK"], "a") as f:  # one line per batch started
            f.write("reset\\n")
    def step(self, t, m, r):
        return np.zeros((5, self.n))
'''


def test_ctrl_c_cancels_the_campaign_and_keeps_what_was_flown(tmp_path):
    ctl, mark, out = tmp_path / "marks.py", tmp_path / "started", tmp_path / "o"
    ctl.write_text(MARKS_START)
    proc = subprocess.Popen([sys.executable, "-m", "rcam_bench.cli", "evaluate", str(ctl), "--scenario",
                             "monte-carlo", "--monte-carlo", "40", "--workers", "2", "--chunk-size", "2",
                             "--no-report", "--no-rerun", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, MARK=str(mark)))
    # Two workers: a fourth batch has started once at least two chunks have finished (on a cold cache the
    # first batches also compile the plant, so no fixed delay would do).
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None and (not mark.exists()
                                                                   or len(mark.read_text().split()) < 4):
        time.sleep(0.1)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr[-2000:]
    assert "Traceback" not in stderr and "interrupted" in stderr
    data = json.loads((out / "results.json").read_text())
    jsonschema.validate(data, SCHEMA)
    assert data["summary"]["complete"] is False
    aircraft = data["monte_carlo"]["aircraft"]
    assert sorted(a["index"] for a in aircraft) == list(range(40))  # every aircraft counted once
    not_flown = [a for a in aircraft if a["end_reason"] is None]
    assert 0 < len(not_flown) < 40
    assert all("interrupted" in a["notes"]["safety.completes"] for a in not_flown)
    assert any(e["phase"] == "interrupted" for e in data["errors"])


def test_a_sweep_is_the_evaluations_of_its_points(cluster, tmp_path):
    from rcam_bench.sweep import parse_axes, sweep, write_sweep

    axes = parse_axes(["k_phi=0.5,1.5", "k_p=0.2:0.6:2", "k_r=1.0"])
    assert axes == [("k_phi", [0.5, 1.5]), ("k_p", [0.2, 0.6]), ("k_r", [1.0])]
    kw = dict(scenarios=["nominal", "monte-carlo"], monte_carlo=2, seed=5)
    here = sweep(TEMPLATE, axes, **kw)
    there = sweep(TEMPLATE, axes, scheduler=cluster.scheduler_address, chunk_size=1, **kw)
    assert here.execution["engine"] == "in-process" and there.execution["engine"] == "dask.distributed"
    assert [p["params"] for p in here.points] == [{"k_phi": a, "k_p": b, "k_r": 1.0} for a in (0.5, 1.5)
                                                  for b in (0.2, 0.6)]
    assert json.dumps(here.points) == json.dumps(there.points)  # the engine changes nothing
    # Each point is what evaluate gives with its parameters, record for record.
    for p in (here.points[0], here.points[3]):
        res = evaluate(TEMPLATE, params=p["params"], **kw)
        summary = res.summary()
        assert p["passed"] == summary["passed"] and p["smallest_margin"] == summary["smallest_margin"]
        assert p["records"] == [{k: r[k] for k in ("criterion", "scenario", "value", "unit", "limit", "margin",
                                                   "passed")} for r in res.records]
    assert here.points[0]["records"] != here.points[3]["records"]  # the gains change what is flown
    files = write_sweep(here, tmp_path / "sweep")
    rows = (tmp_path / "sweep" / "sweep.csv").read_text().splitlines()
    assert rows[0].startswith("k_phi,k_p,k_r,passed,complete,criteria_passed") and len(rows) == 5
    assert json.loads(files["json"].read_text())["points"][1]["params"] == {"k_phi": 0.5, "k_p": 0.6, "k_r": 1.0}
    assert files["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("text, why", [
    ("gain", "expected name=start:stop:count"), ("gain=0.5:2.0", "a range is start:stop:count"),
    ("gain=0.5:x:3", "a range is start:stop:count"), ("gain=1,,2", "an empty value"),
    ("gain=0.5:2:0", "a range is start:stop:count")])
def test_bad_sweep_axes_say_what_is_expected(text, why):
    from rcam_bench.sweep import SweepError, parse_axes

    with pytest.raises(SweepError, match=why):
        parse_axes([text])


@pytest.mark.parametrize("text, why", [
    ("gain=1:2:" + "9" * 3000, r"about 10\^2999 values, more than a whole grid"),
    ("gain=1:" + "x" * 3000 + ":3", "a range is start:stop:count"), ("gain" + "9" * 3000, "expected name="),
    ("gain=" + "1," * 2000 + ",", "an empty value")])
def test_a_long_sweep_axis_is_quoted_shortened(text, why):
    """A --param of thousands of characters had been echoed whole, its count's digits after it."""
    from rcam_bench.sweep import SweepError, parse_axes

    with pytest.raises(SweepError, match=why) as caught:
        parse_axes([text])
    message = str(caught.value)
    assert len(message) < 450 and text[:150] in message and text[-50:] in message, message


def test_sweep_axes():
    from rcam_bench.sweep import SweepError, parse_axes

    assert parse_axes(["n=1:4:4"]) == [("n", [1, 2, 3, 4])]  # whole numbers stay whole
    assert parse_axes(["g=0:1:3", "mode=\"a\",b"]) == [("g", [0.0, 0.5, 1.0]), ("mode", ["a", "b"])]
    with pytest.raises(SweepError, match="more than once"):
        parse_axes(["g=1,2", "g=3,4"])
    with pytest.raises(SweepError, match="several values"):
        parse_axes(["g=1"])


def test_a_large_campaign_keeps_its_aircraft_in_the_npz(reference, tmp_path, monkeypatch):
    """Above INLINE_AIRCRAFT, results.json keeps the summaries and the npz's
    hash; the report still draws and lists the aircraft (the failing first)."""
    from rcam_bench.evaluation import evaluate as E
    from rcam_bench.report import evaluation as R

    ref, ref_folder = reference
    monkeypatch.setattr(E, "INLINE_AIRCRAFT", 3)
    monkeypatch.setattr(R, "MC_ROWS", 4)
    res = evaluate(TEMPLATE, scenarios=["nominal", "monte-carlo"], monte_carlo=N, seed=3)
    files = res.write(tmp_path / "run", analysis=False, recording=False)
    data = json.loads(files["results"].read_text())
    jsonschema.validate(data, SCHEMA)
    mc = data["monte_carlo"]
    assert mc["aircraft"] is None and mc["per_aircraft"]["inline"] is False
    assert mc["per_aircraft"]["sha256"] == ref["monte_carlo"]["per_aircraft"]["sha256"]
    assert (tmp_path / "run" / "monte_carlo.npz").read_bytes() == (ref_folder / "monte_carlo.npz").read_bytes()
    assert mc["populations"] == ref["monte_carlo"]["populations"]
    html = files["report"].read_text()
    assert "4 of the 6 aircraft (the failing first; monte_carlo.npz has every one)" in html
    assert 'id="fig-monte-carlo-distributions"' in html


_SCHEDULER_GONE = """
import os, sys, time
from rcam_bench.campaign import DaskEngine

if __name__ == "__main__":
    engine = DaskEngine(workers=1, scheduler=None)
    engine.cluster.sync(engine.cluster.scheduler.close)  # the scheduler gone first, as under load
    time.sleep(1)
    try:
        engine.client.close(timeout=3)  # the client finds it gone (logged, if at all, by dask)
    except Exception:  # how the client's close ends is not what is checked
        pass
    print("closed", flush=True)
    sys.stderr.flush()
    os._exit(0)  # a cluster without its scheduler takes 30 s of timeouts to close
"""


def test_dask_s_own_errors_while_its_cluster_closes_stay_off_the_terminal(tmp_path):
    """Shutting a LocalCluster down while its workers or the client still
    talk to the scheduler makes dask log tracebacks at ERROR (a heartbeat
    that found the scheduler gone). They are not the user's to read: what a
    campaign loses is named by rcam-bench, one line per reason."""
    script = tmp_path / "gone.py"
    script.write_text(_SCHEDULER_GONE)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 0 and done.stdout.strip() == "closed", done.stderr[-2000:]
    assert "Traceback" not in done.stderr and "ERROR" not in done.stderr, done.stderr[-2000:]


ENDS_AT_ONCE = """
import os
import numpy as np

class EndsAtOnce:
    def reset(self, n, info):
        self.n = n
{before}
    def step(self, t, m, r):
        return np.full((5, self.n), np.nan)  # every aircraft ends at its first sample: the test is what loads
"""


def test_every_chunk_in_process_flies_the_file_the_run_was_given(tmp_path, monkeypatch):
    """A controller in process that changes directory had its later chunks load another file of the same name, and
    the results went into that directory's --out; one that changes its own file had its later chunks fly the change
    unsaid."""
    here, elsewhere = tmp_path / "here", tmp_path / "elsewhere"
    here.mkdir()
    elsewhere.mkdir()
    (here / "ctl.py").write_text(ENDS_AT_ONCE.format(before=f"        os.chdir({str(elsewhere)!r})"))
    (elsewhere / "ctl.py").write_text(ENDS_AT_ONCE.format(before="        raise RuntimeError('the other file')"))
    proc = subprocess.run([sys.executable, "-m", "rcam_bench.cli", "evaluate", "ctl.py", "--scenario", "monte-carlo",
                           "--monte-carlo", "3", "--chunk-size", "1", "--out", "out", "--no-report", "--no-rerun"],
                          cwd=here, capture_output=True, text=True, timeout=300)
    assert not (elsewhere / "out").exists(), proc.stderr
    data = json.loads((here / "out" / "results.json").read_text())
    assert data["summary"]["complete"] and data["errors"] == [] and data["execution"]["chunks"] == 3, proc.stderr
    assert data["controller"]["source"] == str(here / "ctl.py") and proc.returncode == 1  # every aircraft ended

    monkeypatch.chdir(here)
    (here / "edits.py").write_text(ENDS_AT_ONCE.format(
        before="        with open(__file__, 'a') as f:\n            f.write('# changed\\n')"))
    res = evaluate("edits.py", scenarios=["monte-carlo"], monte_carlo=3, chunk_size=1)
    assert len(res.errors) == 2 and all("the controller file changed during the run" in e["message"]
                                        for e in res.errors), res.errors
    assert res.exit_code == 2


BUILT_ONCE = """
import builtins
import numpy as np

class BuiltOnce:
    def __init__(self, k=1.0):
        builtins.{counter} = getattr(builtins, "{counter}", 0) + 1
        if builtins.{counter} > 1 or k == 2:
            raise RuntimeError("built again")

    def reset(self, n, info):
        self.n = n

    def step(self, t, m, r):
        return np.full((5, self.n), np.nan)  # every aircraft ends at its first sample: the test is what loads
"""


def test_a_controller_that_cannot_be_built_again_keeps_what_the_run_flew(tmp_path):
    """A later chunk's or grid point's constructor that raised had ended the whole run with no records: the
    nominal flight and the first chunk flown, or the sweep's other points, were lost."""
    import builtins

    from rcam_bench.sweep import sweep

    spec = tmp_path / "built_once.py"
    spec.write_text(BUILT_ONCE.format(counter="_rcam_test_built_once"))
    try:
        res = evaluate(str(spec), scenarios=["nominal", "monte-carlo"], monte_carlo=4, chunk_size=2)
        assert res.exit_code == 2 and {r["scenario"] for r in res.records} == {"nominal", "monte-carlo"}
        assert [(e["phase"], e["flight"]) for e in res.errors] == [("construct", "monte-carlo aircraft 2-3")]
        assert "built again" in res.errors[0]["message"]
        (tmp_path / "picky.py").write_text(BUILT_ONCE.format(counter="_rcam_test_picky").replace(
            "builtins._rcam_test_picky > 1 or ", ""))
        out = sweep(str(tmp_path / "picky.py"), [("k", [1.0, 2.0, 3.0])], scenarios=["nominal"])
        assert [p["complete"] for p in out.points] == [True, False, True]
        assert out.points[1]["errors"][0]["phase"] == "construct"
    finally:
        for name in ("_rcam_test_built_once", "_rcam_test_picky"):
            if hasattr(builtins, name):
                delattr(builtins, name)


@pytest.mark.parametrize("axes, why", [
    ([("k", [])], "parameter 'k' needs a non-empty list of values, received []"),
    ([("k", 1.0)], "parameter 'k' needs a non-empty list of values, received 1.0"),
    ([("k", "0.5")], "parameter 'k' needs a non-empty list of values, received '0.5'"),
    ([("k", [1.0]), ("k", [2.0])], "parameter 'k' has more than one axis"),
    ([("", [1.0])], "a parameter's name is a non-empty string, received ''"),
    ("k=1,2", "axes: give (name, values) pairs"),
    (None, "axes: give (name, values) pairs"),
])
def test_sweep_from_python_refuses_axes_that_are_no_grid(axes, why):
    """An empty axis had ended in an IndexError after the first load, a string or a scalar in a TypeError or
    ValueError of Python's, and a parameter given two axes had flown with the second's values only."""
    from rcam_bench.sweep import SweepError, sweep

    with pytest.raises(SweepError) as caught:
        sweep(TEMPLATE, axes, scenarios=["nominal"])
    assert why in str(caught.value)
