"""Where the time of `rcam-bench evaluate` goes: loading, flying, scoring, writing, report and recording.

Runs the evaluation in process as the CLI does (default: the README's main
job, controllers/classical.py with everything version 2 puts in the default
run) and prints each part's wall time, the median over the repeats. The
recording is written while the report's figures are drawn, as the CLI
does, so with both they are timed together ("report+recording"); --apart
times them one after the other. As in the CLI, the recording's writer is a
process started before the flight (it imports rerun meanwhile), and what
is timed is handing it the recording and waiting for the file.

Run: python benchmarks/evaluation_time.py [--controller controllers/lqi.py] [--repeats 3]
     python benchmarks/evaluation_time.py --scenario nominal --no-report
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
from host import Stolen, machine_text  # noqa: E402


def once(args) -> dict:
    t0 = time.perf_counter()
    from rcam_bench.evaluation.evaluate import evaluate
    from rcam_bench.evaluation.output import write_results

    t_import = time.perf_counter() - t0
    from rcam_bench.report.recording import Recorder

    # As in the CLI, the recording's writer starts before the flight.
    with Recorder() if not args.no_rerun else contextlib.nullcontext() as recorder:
        res = evaluate(args.controller, scenarios=args.scenario or None, backend=args.backend)
        out = Path(tempfile.mkdtemp(prefix="rcam-bench-time-"))
        t1 = time.perf_counter()
        data = write_results(res, out)
        parts = {"import": t_import, "loading": res.timing["load_s"], "flying": res.timing["fly_s"],
                 "scoring": res.timing["score_s"], "writing": time.perf_counter() - t1}
        if not (args.no_report and args.no_rerun):
            # As the CLI writes them: the recording is written while the report's figures are drawn,
            # so with both the two are one figure.
            from rcam_bench.report.files import write_artifacts

            report, recording = not args.no_report, not args.no_rerun
            if args.apart and report and recording:
                passes = [("report", True, False), ("recording", False, True)]
            else:
                key = "+".join(name for name, on in (("report", report), ("recording", recording)) if on)
                passes = [(key, report, recording)]
            for key, rep, rec in passes:
                t2 = time.perf_counter()
                write_artifacts(res, data, out, report=rep, analysis=not args.no_analysis, recording=rec,
                                recorder=recorder if rec else None)
                parts[key] = time.perf_counter() - t2
            if not args.no_report:
                parts["report.html"] = f"{(out / 'report.html').stat().st_size / 1e6:.2f} MB"
        parts["total"] = time.perf_counter() - t0
        parts["verdict"] = "PASSED" if res.passed else "FAILED"
        parts["backend"] = res.backend
        return parts


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default=str(ROOT / "controllers" / "classical.py"))
    parser.add_argument("--scenario", action="append")
    parser.add_argument("--no-report", action="store_true")
    parser.add_argument("--no-rerun", action="store_true")
    parser.add_argument("--no-analysis", action="store_true")
    parser.add_argument("--apart", action="store_true",
                        help="the report, then the recording (the CLI writes the recording while the report draws)")
    parser.add_argument("--backend", default=None)
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args(argv)
    print(f"python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} cores; "
          f"{Path(args.controller).name}, scenarios {args.scenario or 'default'}, "
          f"{'no report' if args.no_report else 'report'}, {'no recording' if args.no_rerun else 'recording'}")
    runs = []
    for _ in range(args.repeats):
        # A fresh interpreter per repeat would time the imports too; in one process the
        # first repeat pays them (the numba kernels load from the cache).
        with Stolen() as stolen:
            runs.append(once(args))
        print("  " + "  ".join(f"{k} {v:.2f} s" if isinstance(v, float) else f"{k} {v}" for k, v in runs[-1].items())
              + f"  [{machine_text(stolen)}]", flush=True)
    keys = [k for k, v in runs[0].items() if isinstance(v, float)]
    print("median: " + "  ".join(f"{k} {statistics.median(r[k] for r in runs):.2f} s" for k in keys))
    return 0


if __name__ == "__main__":
    sys.exit(main())
