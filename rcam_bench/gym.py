"""A Gymnasium environment of the evaluation (extra ``gym``).

::

    import gymnasium
    import rcam_bench.gym  # registers the environment (so does importing rcam_bench after gymnasium)

    env = gymnasium.make("rcam_bench/Approach-v2", scenario="crosswind")
    envs = gymnasium.make_vec("rcam_bench/Approach-v2", num_envs=64, scenario="monte-carlo",
                              vectorization_mode="vector_entry_point")

(``gymnasium.make("rcam_bench.gym:rcam_bench/Approach-v2")`` imports it too.)

An episode is one aircraft of a scenario flown as the evaluation flies it:
the same trim, start state, path and references, winds, turbulence,
engine failure, delay and time limit, through the same simulator loop
(:class:`~rcam_bench.evaluation.simulator.ClosedLoop`); the agent takes
the controller's place. The vector environment flies its aircraft as one
batch on the batched plant, not as copies.

- **observation**: the contract's 15 measurements then its 10 references,
  in their order (:data:`OBSERVATIONS`), SI units and radians, float64.
- **action**: the increments dA, dT, dR, TH1, TH2 over the trim [rad],
  held for one sample (0.02 s). The Box spans the actuators' position
  ranges about the nominal trim (80 m/s, 120 t, level); the actuator
  models (lags, rate and position limits) apply whatever is commanded.
- **reward** per sample: ``-dt * sum((error / limit)**2) - penalty * v``,
  the errors e_lat, e_vert and VA - VA_ref over the strictest limit the
  criteria set gives each for the scenario (max_abs criteria), and v the
  number of the criteria's safety limits (alpha, phi, airspeed over stall,
  height below the path) the sample violates; ``penalty`` = 1.
- **terminated** when the aircraft diverges (non-finite state, |phi| > 90
  deg, h < 0, or what the path calls a failure), reaches the gate
  (finished), or is given non-finite increments; **truncated** at the
  scenario's time limit (or ``t_final``) and on an interrupt.
  ``info["end_reason"]`` says which, as results.json would.

Episodes of the vector environment are synchronous: the batch starts
together, an aircraft that ends reports it once and then waits, frozen,
with reward 0 and ``info["active"]`` False, until every aircraft has ended
and :meth:`reset` starts the next batch (``autoreset_mode`` DISABLED; a
partial ``reset_mask`` is refused).
"""

from __future__ import annotations

import numpy as np

from rcam_bench import GYM_ID, register_gym_env
from rcam_bench.controller import INCREMENTS, MEASUREMENTS, REFERENCES, Channels, ControllerInfo
from rcam_bench.errors import real, whole
from rcam_bench.evaluation import scenarios as S
from rcam_bench.evaluation.criteria import UNITS, load_criteria
from rcam_bench.evaluation.evaluate import Flight, flight_setup, sample_signals
from rcam_bench.evaluation.kinds import FlightKind, Scenario
from rcam_bench.evaluation.path import ApproachPath
from rcam_bench.evaluation.simulator import ClosedLoop
from rcam_bench.model.plant import POSITION_MAX, POSITION_MIN
from rcam_bench.model.trim import trim
from rcam_bench.plugins.extras import require

gymnasium = require("gymnasium", "gym", "the Gymnasium environment")
from gymnasium import spaces  # noqa: E402
from gymnasium.vector import AutoresetMode, VectorEnv  # noqa: E402
from gymnasium.vector.utils import batch_space  # noqa: E402

ENV_ID = GYM_ID
OBSERVATIONS = MEASUREMENTS + REFERENCES
"""The observation's rows: the contract's measurements, then its references."""
TRACKED = ("e_lat", "e_vert", "dVA")
"""The errors the reward weighs, each over its criterion's limit."""
SAFETY_PENALTY = 1.0


def channels(observations: np.ndarray) -> tuple[Channels, Channels]:
    """(measurements, references) as a controller sees them, from
    observations of shape (25,) or (n, 25)."""
    obs = np.atleast_2d(np.asarray(observations, dtype=float)).T
    return Channels(MEASUREMENTS, obs[: len(MEASUREMENTS)]), Channels(REFERENCES, obs[len(MEASUREMENTS):])


def _action_bounds() -> tuple[np.ndarray, np.ndarray]:
    nominal = trim(80.0, 0.0).controls[:, 0]
    return POSITION_MIN - nominal, POSITION_MAX - nominal


class _Limits:
    """The criteria's limits the reward uses, for one scenario, in SI."""

    def __init__(self, scenario: Scenario, criteria=None):
        crit = load_criteria(criteria).criteria

        def applies(c):
            return scenario in c.scenarios

        def si(c):
            return c.limit / UNITS[c.unit]

        self.tracking = {}
        for name in TRACKED:
            found = [c for c in crit if c.signal == name and c.metric == "max_abs"]
            mine = [c for c in found if applies(c)] or found
            self.tracking[name] = min(si(c) for c in mine) if mine else 1.0
        self.safety = [(c.id, c.signal, c.metric, c.bound, si(c)) for c in crit if c.id.startswith("safety.")
                       and c.metric in ("max", "min", "max_abs") and applies(c)]

    def reward(self, signals: dict, dt: float, penalty: float) -> tuple[np.ndarray, np.ndarray]:
        """(reward, violations) per aircraft of one sample's signals."""
        cost = sum((np.asarray(signals[k]) / self.tracking[k]) ** 2 for k in TRACKED)
        violations = np.zeros(np.shape(cost), dtype=int)
        for _, signal, metric, bound, limit in self.safety:
            value = np.abs(signals[signal]) if metric == "max_abs" else np.asarray(signals[signal])
            violations += (value > limit) if bound == "upper" else (value < limit)
        return -dt * cost - penalty * violations, violations


def _options(options) -> dict:
    """reset()'s options: a dict, or None for none."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"options: expected a dict (e.g. {{'aircraft': 0}}) or None, received a "
                         f"{type(options).__name__}")
    return options


class _Batch:
    """n aircraft of a scenario in one ClosedLoop: what both environments step."""

    def __init__(self, scenario: str, monte_carlo: int, seed: int, criteria, t_final, safety_penalty: float,
                 backend):
        (self.scenario,) = S.check_scenarios([scenario])
        if S.seed_problem(seed, "seed"):
            raise S.ScenarioError(S.seed_problem(seed, "seed"))
        self.kind = self.scenario.flight
        self.path = ApproachPath()
        if self.kind is FlightKind.PATH:
            self.specs = S.path_batch([self.scenario], self.path, monte_carlo, seed)
        elif self.kind is FlightKind.MANOEUVRES:
            self.specs = S.manoeuvre_specs([self.scenario])
        else:
            self.specs = S.margin_specs()
        if t_final is not None and not t_final > 0:
            raise S.ScenarioError(f"t_final {t_final!r}: expected a positive time limit [s] (or None)")
        penalty = real(safety_penalty)
        if penalty is None or not (np.isfinite(penalty) and penalty >= 0):
            raise ValueError(f"safety_penalty {safety_penalty!r}: expected a finite number >= 0 (the reward lost "
                             "per safety limit a sample breaks)")
        self.t_final, self.penalty, self.backend = t_final, float(safety_penalty), backend
        self.limits = _Limits(self.scenario, criteria)
        self.loop = None

    def start(self, idx) -> tuple[np.ndarray, dict]:
        idx = np.asarray(idx, dtype=int)
        if np.any(idx < 0) or np.any(idx >= len(self.specs)):
            raise ValueError(f"aircraft {idx.tolist()}: scenario {self.scenario} has aircraft 0 to "
                             f"{len(self.specs) - 1}")
        setup = flight_setup([Flight(self.kind, [self.specs[i] for i in idx])], self.path)
        if self.t_final is not None:
            setup["t_final"] = np.minimum(setup["t_final"], self.t_final)
        self.mass = setup["trim"].aircraft.mass
        self.loop = ClosedLoop(sample_time=0.02, backend=self.backend, **setup)
        with np.errstate(all="ignore"):
            self.controller_info: ControllerInfo = self.loop.start()
            t, meas, refs = self.loop.sample()
        self.reported = ~self.loop.active  # what ended at the first sample
        return self._observation(meas, refs), {"t": t, "aircraft": idx.copy(), "scenario": str(self.scenario),
                          "trim_controls": self.controller_info.trim_controls.T.copy(),
                          "flight_plan": self.controller_info.flight_plan}

    def _observation(self, meas, refs) -> np.ndarray:
        return np.concatenate([meas, refs]).T.copy()

    def step(self, actions: np.ndarray):
        loop = self.loop
        if loop is None:
            raise RuntimeError("step() before reset(): call reset() first")
        if self.over:
            raise RuntimeError("every aircraft of the batch has ended: call reset() before step()")
        n = loop.n
        try:
            a = None if isinstance(actions, str) else np.asarray(actions)
        except ValueError:  # a ragged sequence
            a = None
        if a is None or a.dtype.kind not in "fiu" or a.shape not in ((n, len(INCREMENTS)), (n * len(INCREMENTS),)):
            # Complex, bool, object or text: no increments in radians (a complex one had lost its imaginary part).
            received = "a string" if isinstance(actions, str) else "a ragged sequence" if a is None else \
                f"{a.shape}" + ("" if a.dtype.kind in "fiu" else f" of dtype {a.dtype}")
            raise ValueError(f"action: expected {'5' if n == 1 else f'{n} x 5'} increments dA, dT, dR, TH1, TH2 "
                             f"[rad] (shape {(5,) if n == 1 else (n, 5)}), received {received}")
        a = a.astype(float).reshape(n, len(INCREMENTS))
        flying = ~self.reported
        with np.errstate(all="ignore"):
            loop.hold(loop.t, a.T.copy())
            sample = loop.sample()
            t, meas, refs = loop.observe() if sample is None else (sample[0], loop.measurements(), sample[2])
            signals = sample_signals(loop.y.T, refs.T, self.mass)
            reward, violations = self.limits.reward(signals, loop.sample_time, self.penalty)
        # An aircraft at its last sample (its time limit) ends here: what the agent
        # would command there is never applied.
        last = loop.active & (loop.plant.stop_step <= loop.i)
        ended = flying & (~loop.active | last)
        reasons = [("time limit" if last[i] else loop.ends.reason[i]) if ended[i] else "" for i in range(n)]
        truncated = np.array([r == "time limit" or r.startswith("interrupted") for r in reasons])
        terminated = ended & ~truncated
        self.reported |= ended
        if sample is not None and not (loop.active & ~last).any():
            with np.errstate(all="ignore"):
                loop.hold(t, np.zeros((len(INCREMENTS), n)))  # their last record, as the simulator writes it
        reward = np.where(flying, np.nan_to_num(reward, nan=-self.penalty, posinf=0.0, neginf=-1e6), 0.0)
        info = {"t": t, "end_reason": np.array(reasons, dtype=object), "active": ~self.reported,
                "safety_violations": np.where(flying, violations, 0)}
        return self._observation(meas, refs), reward, terminated, truncated, info

    @property
    def over(self) -> bool:
        """Whether every aircraft's end has been reported."""
        return self.loop is None or bool(self.reported.all())

    def record(self):
        """The flight as the simulator's FlightRecord, once every aircraft
        has ended (making it ends the flight)."""
        if not self.over:
            raise RuntimeError("the flight is still going: its record is made once every aircraft has ended")
        return self.loop.record()


def _spaces():
    low, high = _action_bounds()
    obs = spaces.Box(-np.inf, np.inf, shape=(len(OBSERVATIONS),), dtype=np.float64)
    act = spaces.Box(low, high, dtype=np.float64)
    return obs, act


class ApproachEnv(gymnasium.Env):
    """One aircraft of an evaluation scenario (see the module docstring).

    Parameters
    ----------
    scenario: a scenario of the evaluation ("nominal", "crosswind",
        "turbulence", "engine-failure", "windshear", "windshear-severe",
        "corners", "monte-carlo", the manoeuvres, "margins").
    monte_carlo, seed: the Monte-Carlo campaign the episodes draw from.
    aircraft: fly this aircraft of the scenario every episode; None draws
        one at each reset from the environment's generator
        (``reset(options={"aircraft": i})`` chooses one too).
    t_final: a time limit shorter than the scenario's. [s]
    criteria: the criteria file whose limits the reward uses (default set).
    safety_penalty: reward lost per safety limit violated at a sample.
    backend: the plant backend ("numba", "numpy", None for the default).
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario: str = "nominal", monte_carlo: int = S.MONTE_CARLO_N, seed: int = 0,
                 aircraft: int | None = None, t_final: float | None = None, criteria=None,
                 safety_penalty: float = SAFETY_PENALTY, backend: str | None = None, render_mode=None):
        self._batch = _Batch(scenario, monte_carlo, seed, criteria, t_final, safety_penalty, backend)
        self.aircraft = aircraft
        self.observation_space, self.action_space = _spaces()
        self.render_mode = render_mode
        self._done = True

    @property
    def controller_info(self) -> ControllerInfo:
        """What a controller is told at reset, for this episode's aircraft."""
        return self._batch.controller_info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = _options(options)
        i = options.get("aircraft", self.aircraft)
        if i is None:
            i = int(self.np_random.integers(len(self._batch.specs)))
        obs, info = self._batch.start([int(i)])
        self._done = False
        info = {k: (v[0] if k in ("aircraft", "trim_controls") else v) for k, v in info.items()}
        if info["flight_plan"] is not None:
            info["flight_plan"] = info["flight_plan"][0]
        return obs[0], info

    def step(self, action):
        if self._done:
            raise RuntimeError("the episode has ended: call reset() before step()")
        obs, reward, terminated, truncated, info = self._batch.step(action)
        self._done = bool(terminated[0] or truncated[0])
        info = {"t": info["t"], "end_reason": info["end_reason"][0],
                "safety_violations": int(info["safety_violations"][0])}
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def record(self):
        """The ended episode as the simulator's FlightRecord."""
        return self._batch.record()


class ApproachVectorEnv(VectorEnv):
    """``num_envs`` aircraft of a scenario flown as one batch (see the module
    docstring); parameters as :class:`ApproachEnv`. Each reset draws the
    aircraft from the scenario's with the environment's generator, unless
    ``aircraft`` (a sequence of num_envs indices) or
    ``reset(options={"aircraft": [...]})`` names them."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.DISABLED}

    def __init__(self, num_envs: int = 1, scenario: str = "nominal", monte_carlo: int = S.MONTE_CARLO_N,
                 seed: int = 0, aircraft=None, t_final: float | None = None, criteria=None,
                 safety_penalty: float = SAFETY_PENALTY, backend: str | None = None, render_mode=None):
        if whole(num_envs) is None or num_envs < 1:
            raise ValueError(f"num_envs {num_envs!r}: expected a whole number >= 1")
        num_envs = whole(num_envs)
        from rcam_bench.campaign import batch_problem

        problem = batch_problem(num_envs, "num_envs")  # before anything of the batch is built
        if problem:
            raise ValueError(problem)
        self._batch = _Batch(scenario, monte_carlo, seed, criteria, t_final, safety_penalty, backend)
        self.num_envs = num_envs
        self.aircraft = aircraft
        self.single_observation_space, self.single_action_space = _spaces()
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = render_mode

    @property
    def controller_info(self) -> ControllerInfo:
        """What a controller is told at reset, for this batch."""
        return self._batch.controller_info

    def reset(self, *, seed=None, options: dict | None = None):
        super().reset(seed=seed)
        options = _options(options)
        mask = options.get("reset_mask")
        if mask is not None and not np.all(mask) and not self._batch.over:
            raise ValueError("reset_mask: the batch flies together; reset every sub-environment at once "
                             "(episodes are synchronous)")
        idx = options.get("aircraft", self.aircraft)
        if idx is None:
            idx = self.np_random.integers(len(self._batch.specs), size=self.num_envs)
        idx = np.asarray(idx, dtype=int)
        if idx.shape != (self.num_envs,):
            raise ValueError(f"aircraft: expected {self.num_envs} indices, received shape {idx.shape}")
        return self._batch.start(idx)

    def step(self, actions):
        return self._batch.step(actions)

    def record(self):
        """The ended batch's flight as the simulator's FlightRecord."""
        return self._batch.record()


register_gym_env()  # importing this module registers it too
