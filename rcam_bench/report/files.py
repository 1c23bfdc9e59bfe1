"""Every file of a run: results.json, junit.xml and histories.npz (from
:mod:`rcam_bench.evaluation.output`), report.html and analysis.html, and
recording.rrd. The CLI and :meth:`Results.write` both write through here."""

from __future__ import annotations

from pathlib import Path

from rcam_bench.evaluation.evaluate import Results
from rcam_bench.evaluation.output import OutputFolder, write_results

_ORDER = ("report", "analysis", "recording")
"""The files' labels, in the order they are listed."""


def write_artifacts(results: Results, data: dict, out_dir: Path, *, report: bool = True, analysis: bool = True,
                    recording: bool = True, progress=None, written: list | None = None, recorder=None) -> list:
    """report.html (with analysis.html beside it) and recording.rrd in
    ``out_dir``; returns ``written``, the (label, file name) pairs, each
    appended as soon as its file is complete (a caller that is interrupted
    knows what is whole; the recording, written while the report's figures
    are drawn, comes first until the end, where they are put in the order
    report, analysis, recording). With a
    :class:`~rcam_bench.report.recording.Recorder`, the recording is written
    by its process (handed over while the figures are drawn); without, here.
    A recording that fails is not left half written, and the report is
    written whole before its :class:`~rcam_bench.report.recording.RecordingError`
    is raised."""
    written = [] if written is None else written
    rrd = out_dir / "recording.rrd"
    failed = []

    def record():
        if recorder is not None:
            from rcam_bench.report.recording import payload

            recorder.send(payload(results, data), rrd)
        else:
            from rcam_bench.report.recording import write_recording  # rerun only when a recording is written

            written.append(("recording", write_recording(results, data, rrd).name))

    def record_meanwhile():
        # A recording that fails while the figures are drawn (rerun's error, or the file system's:
        # write_recording lets an OSError through as it is) does not cancel them: the report is
        # still written, and the recording's error raised after it.
        from rcam_bench.report.recording import RecordingError

        try:
            record()
        except (RecordingError, OSError) as exc:
            failed.append(exc)

    try:
        if report:
            from rcam_bench.report.evaluation import write_report  # matplotlib only when a report is drawn

            if progress:
                progress("drawing the report" + (" (the recording is written meanwhile)" if recording else "") + " ...")
            # The recording is handed over or written here while the pool of processes draws the figures.
            name = write_report(results, data, out_dir, with_analysis=analysis, progress=progress,
                                meanwhile=record_meanwhile if recording else None).name
            written.append(("report", name))
            if analysis:
                written.append(("analysis", "analysis.html"))
            if failed:
                raise failed[0]
        elif recording:
            record()
        if recording and recorder is not None:
            written.append(("recording", recorder.wait().name))
    except BaseException:
        if recording and all(label != "recording" for label, _ in written):
            if recorder is not None:
                recorder.close()
            rrd.unlink(missing_ok=True)
        raise
    written.sort(key=lambda w: _ORDER.index(w[0]))
    return written


def write_run(results: Results, folder: Path, *, report: bool = True, analysis: bool = True,
              recording: bool = True, progress=None) -> dict[str, Path]:
    """Every file of ``rcam-bench evaluate --out folder``: results.json,
    junit.xml, histories.npz, report.html and analysis.html, recording.rrd.
    The folder is replaced whole and atomically, as the CLI does; returns
    {label: path}."""
    out = OutputFolder(folder)
    try:
        data = write_results(results, out.staging)
        written = write_artifacts(results, data, out.staging, report=report, analysis=analysis,
                                  recording=recording, progress=progress)
    except BaseException:
        out.discard()
        raise
    out.commit()
    path = Path(folder)
    return {"results": path / "results.json", "junit": path / "junit.xml", "histories": path / "histories.npz",
            **{label: path / name for label, name in written}}
