"""An evaluation on the numpy backend and on the compiled one: the same
verdict and every criterion value to 1e-9 relative (to the value, or to the
criterion's limit for values nearer zero); benchmarks/backend_agreement.py
compares the whole default evaluation."""

from __future__ import annotations

from pathlib import Path

import pytest

import rcam_bench

ROOT = Path(__file__).resolve().parents[2]


def relative(ra, rb):
    """|a - b| relative to the larger value, or to the criterion's limit where
    the value is nearer zero than that (a gate error of 1e-8 m against a limit
    of metres is roundoff either way)."""
    a, b = ra["value"], rb["value"]
    if a is None or b is None:
        return 0.0 if a == b else float("inf")
    limit = ra.get("limit")
    scale = max(abs(a), abs(b), abs(limit) if isinstance(limit, (int, float)) else 0.0, 1e-12)
    return abs(a - b) / scale


@pytest.mark.slow
def test_numpy_and_numba_evaluations_agree():
    spec = str(ROOT / "controllers" / "lqi.py")
    runs = {b: rcam_bench.evaluate(spec, scenarios=["altitude-step", "airspeed-step", "lateral-step"],
                                   backend=b) for b in ("numpy", "numba")}
    a, b = runs["numpy"], runs["numba"]
    assert (a.backend, b.backend) == ("numpy", "numba")
    assert a.passed == b.passed and a.exit_code == b.exit_code
    assert [(r["criterion"], r["scenario"], r["passed"]) for r in a.records] == \
        [(r["criterion"], r["scenario"], r["passed"]) for r in b.records]
    worst = max(relative(ra, rb) for ra, rb in zip(a.records, b.records))
    assert worst < 1e-9, worst
