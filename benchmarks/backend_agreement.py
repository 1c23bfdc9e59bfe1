"""The two plant backends on one whole evaluation: verdicts and criterion values.

Runs the default evaluation (version 2, Monte Carlo included) of a controller
on the numpy backend (the reference) and on the compiled numba one, and
prints the wall time of each, whether the verdicts and every record's
pass/fail agree, and the largest relative difference of a criterion value
(relative to the value, or to the criterion's limit where the value is
nearer zero than that).

Run: python benchmarks/backend_agreement.py [--controller controllers/lqi.py] [--monte-carlo 300]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None):
    import rcam_bench
    from rcam_bench.evaluation.evaluate import value_difference

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default=str(ROOT / "controllers" / "classical.py"))
    parser.add_argument("--monte-carlo", type=int, default=None)
    args = parser.parse_args(argv)
    runs = {}
    for name in ("numba", "numpy"):
        t0 = time.perf_counter()
        kw = {} if args.monte_carlo is None else {"monte_carlo": args.monte_carlo}
        runs[name] = rcam_bench.evaluate(args.controller, backend=name, **kw)
        print(f"{name:<6} {time.perf_counter() - t0:8.1f} s  {'PASSED' if runs[name].passed else 'FAILED'}  "
              f"{len(runs[name].records)} records", flush=True)
    a, b = runs["numpy"], runs["numba"]
    same = [(r["criterion"], r["scenario"], r["passed"]) for r in a.records] == \
        [(r["criterion"], r["scenario"], r["passed"]) for r in b.records]
    diffs = sorted(((value_difference(ra, rb), ra["criterion"], ra["scenario"]) for ra, rb in zip(a.records, b.records)),
                   reverse=True)
    print(f"verdicts {'identical' if a.passed == b.passed and same else 'DIFFER'}; largest relative difference "
          f"{diffs[0][0]:.2e} ({diffs[0][1]}, {diffs[0][2]})")
    for d, c, s in diffs[1:5]:
        print(f"  next: {d:.2e} ({c}, {s})")
    return 0 if same and diffs[0][0] < 1e-9 else 1


if __name__ == "__main__":
    sys.exit(main())
