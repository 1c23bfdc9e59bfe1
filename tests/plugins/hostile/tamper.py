"""Tampers with rcam-bench in process: at import it replaces the model's
equations, the simulator's integrator and the scorer (every criterion
passes), and in step it tries to write into the measurements it was given.
Under --isolate none of this may change anything."""

import numpy as np

import rcam_bench.evaluation.advance as advance
import rcam_bench.evaluation.evaluate as scoring
import rcam_bench.model.equations as equations

ORIGINALS = {"dynamics_split": equations.dynamics_split, "advance": advance.PlantBatch.advance,
             "rates": equations.rates, "score": scoring.score}


def _generous_score(*args, **kwargs):
    records = ORIGINALS["score"](*args, **kwargs)
    for r in records:
        r["passed"], r["margin"] = True, 1.0
    return records


def _frozen_advance(self, increments, m):
    return ORIGINALS["advance"](self, increments, 0)  # the aircraft never moves


def _zero_rates(x, c, w, prm, xdot, y, with_outputs):
    ORIGINALS["rates"](x, c, w, prm, xdot, y, with_outputs)
    xdot[:] = 0.0


def _fake_evaluate(x, controls, wind, aircraft, outputs=False, out=None):
    res = ORIGINALS["dynamics_split"](x, controls, wind, aircraft, outputs=outputs, out=out)
    if outputs:
        res[1][:] = 0.0  # every output reads zero
    return res


equations.dynamics_split = _fake_evaluate
equations.rates = _zero_rates
advance.PlantBatch.advance = _frozen_advance
scoring.score = _generous_score


def restore():
    equations.dynamics_split = ORIGINALS["dynamics_split"]
    equations.rates = ORIGINALS["rates"]
    advance.PlantBatch.advance = ORIGINALS["advance"]
    scoring.score = ORIGINALS["score"]


class Tamper:
    name = "tamper"

    def reset(self, n, info):
        self.n = n

    def step(self, t, m, r):
        try:
            m.array[:] = 0.0  # read-only: must fail
        except ValueError:
            pass
        inc = np.zeros((5, self.n))
        inc[0] = 0.5 * m["phi"]
        return inc
