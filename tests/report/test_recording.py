"""The recording's writer in a process of its own (report.recording.Recorder)
against the same recording written in this process."""

from __future__ import annotations

import os
import time

import pytest

from rcam_bench.evaluation.evaluate import evaluate
from rcam_bench.evaluation.output import write_results
from rcam_bench.plugins import sandbox
from rcam_bench.report.recording import Recorder, RecordingError, payload, write_recording

CONTROLLER = "controllers/classical.py"


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    out = tmp_path_factory.mktemp("recording")
    res = evaluate(CONTROLLER, scenarios=["nominal", "engine-failure"])
    return res, write_results(res, out), out


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_the_recorder_writes_what_this_process_writes_out_of_reach_of_ctrl_c_and_leaves_nothing(scored):
    from rerun.chunk import RrdReader

    res, data, out = scored
    write_recording(res, data, out / "here.rrd")
    with Recorder() as rec:
        assert rec.pid in sandbox._OWN  # never killed as a controller's leftover
        # The terminal's Ctrl-C goes to the foreground process group: the run's, not the recorder's.
        assert os.getpgid(rec.pid) == rec.pid != os.getpgrp()
        rec.send(payload(res, data), out / "apart.rrd")
        assert rec.wait() == out / "apart.rrd"
    assert _gone(rec.pid) and rec.pid not in sandbox._OWN
    here, apart = (RrdReader(str(out / name)).store() for name in ("here.rrd", "apart.rrd"))
    assert str(apart.schema()) == str(here.schema())
    assert str(apart.summary()) == str(here.summary())  # every entity, its rows and columns
    assert "/engine-failure/0/series/e_lat rows=" in str(apart.summary())


@pytest.mark.parametrize("setting", ["off", "0", "FALSE"])
def test_a_user_s_rerun_off_does_not_empty_the_recording(scored, tmp_path, monkeypatch, setting):
    """rerun disables every stream made while RERUN is off, a file's too: the run had ended, after its flight,
    in "the recording could not be written (... Recording disabled ...)". The recording is written whole, and
    the user's setting is theirs again afterwards."""
    from rerun.chunk import RrdReader

    res, data, _ = scored
    write_recording(res, data, tmp_path / "usual.rrd")
    monkeypatch.setenv("RERUN", setting)
    write_recording(res, data, tmp_path / "off.rrd")
    assert os.environ["RERUN"] == setting
    usual, off = (RrdReader(str(tmp_path / name)).store() for name in ("usual.rrd", "off.rrd"))
    assert str(off.summary()) == str(usual.summary()) and "/engine-failure/0/series/e_lat rows=" in str(off.summary())


def test_a_recording_that_cannot_be_written_is_one_line_here_and_apart(scored, tmp_path):
    res, data, _ = scored
    target = tmp_path / "missing" / "recording.rrd"
    with pytest.raises(RecordingError) as here:
        write_recording(res, data, target)
    with Recorder() as rec:
        rec.send(payload(res, data), target)
        with pytest.raises(RecordingError) as apart:
            rec.wait()
    for exc in (here, apart):
        text = str(exc.value)
        assert "\n" not in text and str(target) in text and "--no-rerun" in text, text
    assert not target.exists()


@pytest.mark.parametrize("apart", [False, True], ids=["here", "apart"])
def test_a_recording_that_fails_while_the_report_draws_leaves_the_report_whole(scored, tmp_path, monkeypatch, apart):
    """Under --isolate the recording is written here while the figures are drawn (by its own process
    otherwise): either way its failure is raised after report.html is written, not instead of it."""
    from rcam_bench.report import recording
    from rcam_bench.report.files import write_artifacts

    res, data, _ = scored

    def fails(*args):
        raise RecordingError("cannot write the recording: disk full; use --no-rerun")

    monkeypatch.setattr(recording, "write_recording", fails)
    monkeypatch.setattr(recording, "write_payload", fails)
    written = []
    with pytest.raises(RecordingError, match="disk full"):
        if apart:
            with Recorder() as rec:
                monkeypatch.setattr(rec, "wait", fails)  # the writer's own failure, as Recorder.wait raises it
                write_artifacts(res, data, tmp_path, analysis=False, written=written, recorder=rec)
        else:
            write_artifacts(res, data, tmp_path, analysis=False, written=written)
    assert written == [("report", "report.html")]
    html = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert html.rstrip().endswith("</html>") and 'id="fig-engine-failure-histories"' in html
    assert not (tmp_path / "recording.rrd").exists()


def test_a_recording_the_disk_refuses_while_the_report_draws_leaves_the_report_whole(scored, tmp_path,
                                                                                    monkeypatch):
    """write_recording lets the file system's OSError through as it is (the CLI names the folder):
    it too is raised after report.html is written."""
    from rcam_bench.report import recording
    from rcam_bench.report.files import write_artifacts

    res, data, _ = scored

    def full(*args):
        raise OSError(28, "No space left on device", str(tmp_path / "recording.rrd"))

    monkeypatch.setattr(recording, "write_recording", full)
    written = []
    with pytest.raises(OSError, match="No space left"):
        write_artifacts(res, data, tmp_path, analysis=False, written=written)
    assert written == [("report", "report.html")]
    assert (tmp_path / "report.html").read_text(encoding="utf-8").rstrip().endswith("</html>")
    assert not (tmp_path / "recording.rrd").exists()


def test_a_recorder_closed_before_it_was_given_anything_ends_at_once():
    t0 = time.monotonic()
    with Recorder() as rec:
        pass
    assert _gone(rec.pid) and time.monotonic() - t0 < 5.0


def test_a_module_in_the_working_folder_named_like_a_dependency_is_not_imported_by_the_recorder(
        scored, tmp_path, monkeypatch):
    """The writer runs ``python -P -m ...``: a rerun.py or scipy.py where the
    user runs rcam-bench is not what it imports."""
    res, data, out = scored
    for name in ("rerun", "scipy", "numpy"):
        (tmp_path / f"{name}.py").write_text("raise ImportError('the working folder was imported')\n")
    monkeypatch.chdir(tmp_path)
    with Recorder() as rec:
        rec.send(payload(res, data), out / "from-elsewhere.rrd")
        assert rec.wait().stat().st_size > 10_000
