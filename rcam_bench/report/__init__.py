"""HTML reports: self-contained files (images embedded, no network fetches)."""


def preload(report: bool = True, recording: bool = True) -> None:
    """Import every module the scorer uses after a flight, and load the
    report's templates, before an untrusted controller starts: nothing it
    could do to the files on disk then reaches this process. (The
    comparison page is only drawn by ``rcam-bench compare``, which runs no
    controller.)"""
    import json  # noqa: F401
    import xml.sax.saxutils  # noqa: F401

    import rcam_bench.evaluation.output  # noqa: F401
    import rcam_bench.report.files  # noqa: F401

    if report:
        import PIL.Image  # noqa: F401

        import rcam_bench.report.evaluation  # noqa: F401  (and report.figures, analysis.plots)
        from rcam_bench.report.html import TEMPLATES, _env

        for name in TEMPLATES:
            _env().get_template(name)
    if recording:
        import rerun  # noqa: F401
        import rerun.blueprint  # noqa: F401

        import rcam_bench.report.recording  # noqa: F401
