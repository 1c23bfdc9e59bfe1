"""An evaluation on the numpy backend and on the compiled one: the same
verdict and every criterion value to 1e-9 relative (to the value, or to the
criterion's limit for values nearer zero); benchmarks/backend_agreement.py
compares the whole default evaluation."""

from __future__ import annotations

from pathlib import Path

import pytest

import rcam_bench
from rcam_bench.evaluation.evaluate import value_difference

ROOT = Path(__file__).resolve().parents[2]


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
    worst = max(value_difference(ra, rb) for ra, rb in zip(a.records, b.records))
    assert worst < 1e-9, worst
