"""Monte-Carlo campaign rate on dask.distributed, on this machine.

Prints, for each number of workers (a LocalCluster of worker processes, one
thread each) and each chunk size, the rate of a campaign of --aircraft
Monte-Carlo aircraft (the monte-carlo scenario alone): aircraft per second
and aircraft-seconds flown per wall-second, with the scaling from the
fewest workers to the most at each chunk size; then the wall time of one
campaign of --campaign aircraft on the most workers.

The cluster starts once per worker count (its start-up is printed apart)
and is warmed up by a small campaign, so the rates are those of flying.
A chunk size of N / workers or more leaves workers idle: the table says so.

    python benchmarks/campaign.py                          # 1 and 2 workers, chunks 64 to 512, 1024 aircraft
    python benchmarks/campaign.py --chunks 64,256,1024,4096 --aircraft 8192 --campaign 10000
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(controller: str, n: int, scheduler: str, chunk: int | None, seed: int = 0):
    from rcam_bench.evaluation.evaluate import evaluate

    t0 = time.perf_counter()
    res = evaluate(controller, scenarios=["monte-carlo"], monte_carlo=n, seed=seed, scheduler=scheduler,
                   chunk_size=chunk)
    wall = time.perf_counter() - t0
    if not res.complete:
        raise SystemExit(f"the campaign did not complete: {res.errors[0]['message']}")
    flown = sum(a["end_time"] for a in res.monte_carlo["aircraft"])
    return wall, flown, res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default=str(ROOT / "controllers" / "classical.py"))
    ap.add_argument("--aircraft", type=int, default=1024)
    ap.add_argument("--chunks", default="64,256,512")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--campaign", type=int, default=10000, help="aircraft of the long campaign (0: skip it)")
    args = ap.parse_args()
    from distributed import LocalCluster

    chunks = [int(c) for c in args.chunks.split(",")]
    workers = [int(w) for w in args.workers.split(",")]
    rates: dict = {}
    print(f"controller {Path(args.controller).name}, {args.aircraft} aircraft per campaign")
    print(f"{'workers':>7} {'chunk':>6} {'wall [s]':>9} {'aircraft/s':>11} {'aircraft-s/s':>13}  note")
    for w in workers:
        t0 = time.perf_counter()
        with LocalCluster(n_workers=w, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=":0", silence_logs=40,
                          env={"NUMBA_NUM_THREADS": "1"}) as cluster:
            start = time.perf_counter() - t0
            run(args.controller, 2 * w, cluster.scheduler_address, 1, seed=1)  # warm: imports, numba caches
            print(f"{w:>7} {'':>6} {start:>9.1f} {'':>11} {'':>13}  cluster start-up")
            for c in chunks:
                wall, flown, _ = run(args.controller, args.aircraft, cluster.scheduler_address, c)
                rates[w, c] = args.aircraft / wall
                idle = " (fewer chunks than workers: some idle)" if -(-args.aircraft // c) < w else ""
                print(f"{w:>7} {c:>6} {wall:>9.1f} {rates[w, c]:>11.2f} {flown / wall:>13.0f}{idle}", flush=True)
            if w == max(workers) and args.campaign:
                wall, flown, res = run(args.controller, args.campaign, cluster.scheduler_address, None)
                print(f"campaign of {args.campaign} aircraft on {w} workers (chunks of "
                      f"{res.execution['chunk_size']}): {wall:.0f} s = {wall / 60:.1f} min, "
                      f"{args.campaign / wall:.2f} aircraft/s, {flown / wall:.0f} aircraft-s/s", flush=True)
    if len(workers) > 1:
        lo, hi = min(workers), max(workers)
        factors = [rates[hi, c] / rates[lo, c] for c in chunks]
        for c, f in zip(chunks, factors):
            print(f"scaling {lo} -> {hi} workers, chunk {c}: {f:.2f}")
        print(f"median scaling {lo} -> {hi} workers: {statistics.median(factors):.2f}")


if __name__ == "__main__":
    main()
