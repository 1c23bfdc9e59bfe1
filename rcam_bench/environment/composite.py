"""Steady wind, Dryden turbulence and the windshear, composed per aircraft.

The environment is sampled once per integration step and held over it
(zero-order hold at the plant rate, 100 Hz by default): steady wind and
windshear feed the FE wind inputs of table 2.5, turbulence the body-axis
gust inputs. After each step the turbulence filters move on with the
aircraft's airspeed and altitude at the start of that step.
"""

from __future__ import annotations

import numpy as np

from rcam_bench.environment.dryden import DrydenTurbulence
from rcam_bench.environment.windshear import Windshear
from rcam_bench.errors import ParameterError
from rcam_bench.model.equations import airspeed
from rcam_bench.model.signals import POSITION, STATES, WINDS
from rcam_bench.model.signals import X as XS


class Environment:
    """The wind a batch of n aircraft flies in.

    Parameters
    ----------
    n: batch size.
    steady_wind: steady wind in FE, shape (3,) or (3, n); zeros for calm. [m/s]
    turbulence: a :class:`DrydenTurbulence` for the n aircraft, or None.
    windshear: a :class:`Windshear` for the n aircraft (circulation 0 for
        those without), or None.

    Methods follow the plant's environment protocol: :meth:`wind` gives the
    wind inputs (6, n) for plant states X (17 or 12, n), :meth:`advance`
    moves the stochastic part on by one step.
    """

    def __init__(self, n: int, steady_wind=None, turbulence: DrydenTurbulence | None = None,
                 windshear: Windshear | None = None):
        self.n = int(n)
        steady = np.zeros((3, self.n)) if steady_wind is None else np.asarray(steady_wind, dtype=float)
        if steady.shape == (3,):
            steady = np.repeat(steady[:, None], self.n, axis=1)
        if steady.shape != (3, self.n) or not np.all(np.isfinite(steady)):
            raise ParameterError(
                f"steady wind: expected 3 finite components (north, east, down) per aircraft, shape (3, {self.n}); "
                f"received shape {steady.shape}"
            )
        for name, part in (("turbulence", turbulence), ("windshear", windshear)):
            if part is not None and part.n != self.n:
                raise ParameterError(f"{name} is set up for {part.n} aircraft, the environment for {self.n}")
        self.steady_wind = steady
        self.turbulence = turbulence
        self.windshear = windshear
        self._shear_on = windshear is not None and bool(np.any(windshear.circulation > 0))
        self._air_at = None

    def wind(self, t: float, X) -> np.ndarray:
        """Wind inputs [WxE, WyE, WzE, WxB, WyB, WzB] at plant states X, shape (6, n). [m/s]"""
        out = np.zeros((len(WINDS), self.n))
        out[:3] = self.steady_wind
        if self._shear_on:
            out[:3] += self.windshear.wind_e(X[POSITION])
        if self.turbulence is not None:
            # Kept for advance(), which the simulator calls with the same X.
            self._air_at = (X, *self._air(X, out))
            out[3:] = self.turbulence.gusts(*self._air_at[1:])
        return out

    def _air(self, X, wind):
        # The gusts are those the aircraft flew in during the last step; the
        # filters' time constants use the airspeed in the mean (FE) wind.
        mean = wind.copy()
        mean[3:] = 0.0
        return airspeed(X[:len(STATES)], mean), -X[XS["z_e"]]

    def advance(self, t: float, dt: float, X) -> None:
        """Move the turbulence filters on by dt from the states X of the step's start."""
        if self.turbulence is not None:
            if self._air_at is None or self._air_at[0] is not X:
                self.wind(t, X)
            self.turbulence.advance(dt, *self._air_at[1:])
