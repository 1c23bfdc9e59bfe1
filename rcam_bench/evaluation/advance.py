"""The plant advancing between controller samples, on either backend.

:class:`PlantBatch` holds a batch's plant, environment and records, and
moves every aircraft on by the plant steps between two controller samples
in one call: per step the delay line, the engine failures, the wind
(steady, windshear, Dryden), the divergence checks, the record, the time
limit, one RK4 step and the turbulence filters. The physics it calls are
the kernels of :mod:`rcam_bench.model` and :mod:`rcam_bench.environment`;
this module only orders them.

An aircraft's divergence is checked at the start of each step, the first
step of a call at the end of the call before (so that the controller and
the reference source never read a diverged state as flying).

Two loops run that order: :func:`advance_columns` aircraft by aircraft
(numba compiles it, in parallel over the aircraft) and
:func:`advance_rows` step by step over rows of the whole batch (numpy).
Both leave an ended aircraft frozen and write its later records the same
way (frozen state, zero increments, trim commands, no wind).
"""

from __future__ import annotations

import numpy as np

from rcam_bench.environment.dryden import dryden_gusts, dryden_step
from rcam_bench.environment.windshear import shear_wind
from rcam_bench.model import backend
from rcam_bench.model.backend import kernel, prange, put_column, select, take_column
from rcam_bench.model.equations import airspeed_kernel, rates
from rcam_bench.model.plant import clipped_positions, rk4
from rcam_bench.model.signals import CONTROLS, OUTPUTS, WINDS

# end codes of an aircraft, set where it ends
RUNNING, NONFINITE, BANK, GROUND, STOPPED = 0, 1, 2, 3, 4
END_TEXT = {NONFINITE: "diverged: non-finite state", BANK: "diverged: |phi| > 90 deg",
            GROUND: "diverged: below the ground (h < 0)"}
_PHI_LIMIT = np.pi / 2


@kernel
def diverged(X):
    """Why plant state X has diverged: NONFINITE, BANK (|phi| > 90 deg), GROUND (h < 0) or RUNNING."""
    finite = np.isfinite(X[0])
    for k in range(1, 17):
        finite = np.logical_and(finite, np.isfinite(X[k]))
    return select(np.logical_not(finite), NONFINITE,
                  select(np.abs(X[3]) > _PHI_LIMIT, BANK, select(X[11] > 0, GROUND, RUNNING)))


@kernel
def wind_column(xa, s, steady0, steady1, steady2, sha, shear_on, W20, turb_on, w):
    """One aircraft's wind inputs into ``w`` (6): its steady wind, the
    windshear of its field ``sha`` and the gusts of its Dryden filters ``s``;
    returns the airspeed in the mean wind that the filters' time constants use
    (0 without turbulence)."""
    w[0], w[1], w[2] = steady0, steady1, steady2
    if shear_on:
        sx, sy, sz = shear_wind(xa[9], xa[10], xa[11], sha)
        w[0] += sx
        w[1] += sy
        w[2] += sz
    w[3], w[4], w[5] = 0.0, 0.0, 0.0
    VA = 0.0
    if turb_on:
        VA = airspeed_kernel(xa, w)
        w[3], w[4], w[5] = dryden_gusts(s, VA, -xa[11], W20)
    return VA


@kernel
def advance_columns(X, i0, m, inc, d_steps, buf, trim, fail_t, fail_step, steady, sh, shear_on, ts, noise, W20,
                    turb_on, prm, dt, stop_step, active, end_step, end_code, end_index, record_every, rec_X, rec_inc,
                    rec_cmd, rec_w, rec_fail, rec_y, record_wind, record_fail, record_outputs, measured, y, wnow,
                    chunks):
    """Advance every aircraft by m plant steps from step i0, one aircraft at a time (see the module).

    The aircraft are split into ``chunks`` runs of consecutive aircraft, one
    per thread (numba's threads: :func:`rcam_bench.model.backend.threads_for`).
    Each run's working memory is its own, allocated once per call: a view of
    an array shared by the threads (a row of one scratch array, an aircraft's
    column) costs an atomic update of that array's reference count where it
    is made and where it goes, and the two threads updating one count in
    turn cost a quarter of the plant's time at n = 1 024. So the loop reads
    and writes the shared arrays element by element, and makes views only of
    its own. The delay line ``buf`` (n, L, 5) and the records, ``rec_X`` (n,
    k, 17) and so on (the (k, 17, n) records transposed: :func:`record_array`),
    are laid out aircraft by aircraft, so an aircraft's memory is contiguous.

    With ``record_outputs``, ``rec_y`` (n, k, 21) takes the outputs of each
    record, at its state in its recorded wind (what
    :func:`rcam_bench.model.plant.batch_outputs` computes from the records
    afterwards). A record at the call's first step, of an aircraft still
    flying, copies the outputs ``y`` the last call measured there
    (``measured``: a call has run), so at one record per controller sample
    the outputs cost nothing more."""
    n = X.shape[1]
    L = buf.shape[1]
    per_step = inc.shape[0] > 1
    for c in prange(chunks):
        xa, xn, cmd, w, s, e = np.empty(17), np.empty(17), np.empty(5), np.empty(6), np.empty(5), np.empty(5)
        work = np.empty((5, 17))
        pa = np.empty(prm.shape[0])  # the aircraft's parameters, contiguous for its many reads
        sha = np.empty(sh.shape[0])
        ya = np.empty(y.shape[0])
        for a in range(c * n // chunks, (c + 1) * n // chunks):
            take_column(xa, X, a)
            take_column(s, ts, a)
            take_column(pa, prm, a)
            take_column(sha, sh, a)
            st0, st1, st2 = steady[0, a], steady[1, a], steady[2, a]
            shear, turb, W20a = shear_on[a], turb_on[a], W20[a]
            d, stop, fail1_t, fail2_t = d_steps[a], stop_step[a], fail_t[0, a], fail_t[1, a]  # fixed within a call
            act = active[a]
            for st in range(m):
                i = i0 + st
                t = i * dt
                rec = i % record_every == 0
                j = i // record_every
                if act and st > 0:  # step i0 was checked at the end of the last call
                    code = diverged(xa)
                    if code != RUNNING:
                        act = False
                        end_code[a] = code
                        end_step[a] = i
                if rec:  # the state at step i, flying or ended
                    for k in range(17):
                        rec_X[a, j, k] = xa[k]
                if act:
                    kk = st if per_step else 0
                    for k in range(5):
                        buf[a, i % L, k] = inc[kk, k, a]
                    for k in range(5):
                        cmd[k] = trim[k, a] + (buf[a, (i - d) % L, k] if i >= d else 0.0)
                    f1 = t >= fail1_t
                    f2 = t >= fail2_t
                    if f1 and fail_step[0, a] < 0:
                        fail_step[0, a] = i
                    if f2 and fail_step[1, a] < 0:
                        fail_step[1, a] = i
                    VA = wind_column(xa, s, st0, st1, st2, sha, shear, W20a, turb, w)
                    if rec:
                        for k in range(5):
                            rec_inc[a, j, k] = inc[kk, k, a]
                            rec_cmd[a, j, k] = cmd[k]
                        if record_wind:
                            for k in range(6):
                                rec_w[a, j, k] = w[k]
                        if record_fail:
                            rec_fail[a, j, 0] = f1
                            rec_fail[a, j, 1] = f2
                        if record_outputs and st == 0 and measured:  # the state and wind the last call measured
                            for k in range(21):
                                rec_y[a, j, k] = y[k, a]
                        elif record_outputs:
                            rates(xa, clipped_positions(xa), w, pa, work[0], ya, True)
                            for k in range(21):
                                rec_y[a, j, k] = ya[k]
                        end_index[a] = j
                    if i >= stop:
                        act = False
                        end_code[a] = STOPPED
                        end_step[a] = i
                    else:
                        rk4(xa, cmd, w, pa, f1, f2, dt, work, xn)
                        if turb:
                            for k in range(5):
                                e[k] = noise[st, k, a]
                            s0, s1, s2, s3, s4 = dryden_step(s, e, VA, -xa[11], dt)
                            s[0], s[1], s[2], s[3], s[4] = s0, s1, s2, s3, s4
                        xa[:] = xn
                elif rec:
                    for k in range(5):
                        rec_inc[a, j, k] = 0.0
                        rec_cmd[a, j, k] = trim[k, a]
                    # After its end an aircraft is recorded in no wind (or the held wind without an environment);
                    # one that ended before its first step (its controller's first increments not finite) has its
                    # only record at t = 0, in the wind it was measured in there.
                    if i == 0:
                        wind_column(xa, s, st0, st1, st2, sha, shear, W20a, turb, w)
                    else:
                        w[0], w[1], w[2] = (0.0, 0.0, 0.0) if record_wind else (st0, st1, st2)
                        w[3], w[4], w[5] = 0.0, 0.0, 0.0
                    if record_wind:
                        for k in range(6):
                            rec_w[a, j, k] = w[k]
                    if record_fail:
                        rec_fail[a, j, 0] = t >= fail1_t
                        rec_fail[a, j, 1] = t >= fail2_t
                    if record_outputs:  # in the wind its record holds
                        rates(xa, clipped_positions(xa), w, pa, work[0], ya, True)
                        for k in range(21):
                            rec_y[a, j, k] = ya[k]
            if act:  # the check of step i0 + m, before the controller reads that state
                code = diverged(xa)
                if code != RUNNING:
                    act = False
                    end_code[a] = code
                    end_step[a] = i0 + m
            active[a] = act
            put_column(X, a, xa)
            put_column(ts, a, s)
            # What the controller measures next: the outputs at the new state, in its wind.
            wind_column(xa, s, st0, st1, st2, sha, shear, W20a, turb, w)
            put_column(wnow, a, w)
            rates(xa, clipped_positions(xa), w, pa, work[0], ya, True)
            put_column(y, a, ya)


advance_columns.parallel = True


def advance_rows(X, i0, m, inc, d_steps, buf, trim, fail_t, fail_step, steady, sh, shear_on, ts, noise, W20,
                 turb_on, prm, dt, stop_step, active, end_step, end_code, end_index, record_every, rec_X, rec_inc,
                 rec_cmd, rec_w, rec_fail, rec_y, record_wind, record_fail, record_outputs, measured, y, wnow, chunks):
    """:func:`advance_columns` step by step over the whole batch (the numpy backend;
    ``chunks``, ``rec_y``, ``record_outputs`` and ``measured`` are not used: the record's outputs are computed
    from it afterwards, by :func:`rcam_bench.model.plant.batch_outputs`)."""
    rec_X, rec_inc, rec_cmd, rec_w, rec_fail = (r.transpose(1, 2, 0) for r in (rec_X, rec_inc, rec_cmd, rec_w,
                                                                                rec_fail))
    n = X.shape[1]
    L = buf.shape[1]
    cols = np.arange(n)
    any_shear, any_turb = bool(shear_on.any()), bool(turb_on.any())
    work = np.empty((5, 17, n))
    Xn = np.empty_like(X)
    zero_gust = np.zeros((3, n))

    def wind_at(X, s):
        w = np.empty((len(WINDS), n))
        w[:3] = steady
        if any_shear:
            w[:3] += np.where(shear_on, np.stack(shear_wind(X[9], X[10], X[11], sh)), 0.0)
        w[3:] = 0.0
        VA = None
        if any_turb:
            VA = airspeed_kernel(X, w)
            w[3:] = np.where(turb_on, np.stack(dryden_gusts(s, VA, -X[11], W20)), zero_gust)
        return w, VA

    def check(i):
        code = diverged(X)
        newly = active & (code != RUNNING)
        end_code[newly] = code[newly]
        end_step[newly] = i
        active[:] = active & ~newly

    for st in range(m):
        i = i0 + st
        t = i * dt
        if st > 0:  # step i0 was checked at the end of the last call
            check(i)
        kk = st if inc.shape[0] > 1 else 0
        buf[:, i % L] = inc[kk].T
        delayed = np.where(i >= d_steps, buf[cols, (i - d_steps) % L].T, 0.0)
        cmd = trim + delayed
        f = t >= fail_t
        first = f & active & (fail_step < 0)
        fail_step[first] = i
        w, VA = wind_at(X, ts)
        if i % record_every == 0:
            j = i // record_every
            rec_X[j] = X
            rec_inc[j] = np.where(active, inc[kk], 0.0)
            rec_cmd[j] = np.where(active, cmd, trim)
            if record_wind:  # an aircraft ended before its first step: at t = 0, in its wind (advance_columns)
                rec_w[j] = np.where(active | (i == 0), w, 0.0)
            if record_fail:
                rec_fail[j] = f
            end_index[active] = j
        stop = active & (i >= stop_step)
        end_code[stop] = STOPPED
        end_step[stop] = i
        active &= ~stop
        if not active.any():
            continue
        rk4(X, cmd, w, prm, f[0], f[1], dt, work, Xn)
        if any_turb:
            moved = np.stack(dryden_step(ts, noise[st], VA, -X[11], dt))
            ts[:] = np.where(active & turb_on, moved, ts)
        X[:] = np.where(active, Xn, X)
    check(i0 + m)  # before the controller reads that state
    w, _ = wind_at(X, ts)
    wnow[:] = w
    rates(X, clipped_positions(X), w, prm, work[0], y, True)


def record_array(k: int, channels: int, n: int, dtype=float) -> np.ndarray:
    """Zeros of shape (k, channels, n) laid out aircraft by aircraft in memory
    (a view of (n, k, channels)): the compiled loop writes each aircraft's
    records into its own contiguous block, and scoring reads them back so."""
    return np.zeros((n, k, channels), dtype=dtype).transpose(1, 2, 0)


class PlantBatch:
    """A batch's plant, environment, ends and records, advanced by either backend.

    Parameters
    ----------
    X: initial plant state (17, n).
    trim_controls: (5, n), what the increments are added to. [rad]
    aircraft: the batch's parameters.
    dt: plant step. [s]
    steps: the last plant step (the longest time limit over dt).
    stop_step: per aircraft, the step after whose record it ends (its time limit).
    delay_steps: input delay per aircraft in plant steps.
    fail_t: (2, n) engine failure times (inf never). [s]
    environment: an :class:`~rcam_bench.environment.Environment`, or None with ``held_wind``.
    held_wind: (6, n) wind held throughout when there is no environment.
    record_every: record every this many plant steps.
    backend_name: "numba" or "numpy".
    record_outputs: whether the compiled loop writes each record's outputs as
        it flies (:attr:`records_outputs`; free at one record per controller
        sample, where they are copies of the measurements the controller was given).
    """

    def __init__(self, X, trim_controls, aircraft, dt, steps, stop_step, delay_steps, fail_t, environment, held_wind,
                 record_every, backend_name, record_fail, record_outputs=False):
        n = X.shape[1]
        self.n, self.dt, self.steps, self.record_every = n, dt, steps, record_every
        self.X = np.ascontiguousarray(X, dtype=float)
        self.trim = np.ascontiguousarray(trim_controls, dtype=float)
        self.prm = np.ascontiguousarray(aircraft.packed)
        self.stop_step = np.minimum(np.asarray(stop_step, dtype=np.int64), steps)
        self.d_steps = np.asarray(delay_steps, dtype=np.int64)
        self.buf = np.zeros((n, int(self.d_steps.max()) + 1, len(CONTROLS)))  # each aircraft's delay line
        self.fail_t = np.ascontiguousarray(fail_t, dtype=float)
        self.fail_step = np.full((2, n), -1, dtype=np.int64)
        self.active = np.ones(n, dtype=bool)
        self.end_step = np.full(n, -1, dtype=np.int64)
        self.end_code = np.zeros(n, dtype=np.int64)
        self.end_index = np.zeros(n, dtype=np.int64)
        self.turbulence = None
        self.sh = np.zeros((7, n))
        self.sh[4:] = 1.0  # a harmless field where there is none
        self.shear_on = np.zeros(n, dtype=bool)
        self.turb_on = np.zeros(n, dtype=bool)
        self.ts = np.zeros((5, n))
        self.W20 = np.zeros(n)
        if environment is None:
            self.steady = backend.kernel_input(held_wind[:3])
            if np.any(held_wind[3:] != 0):
                raise ValueError("a held wind with gusts needs an environment")  # pragma: no cover
        else:
            self.steady = backend.kernel_input(environment.steady_wind)
            if environment.windshear is not None:
                self.sh = np.ascontiguousarray(environment.windshear.packed)
                self.shear_on = environment.windshear.circulation > 0
            if environment.turbulence is not None:
                tu = environment.turbulence
                self.turbulence = tu
                self.turb_on = tu.enabled.copy()
                self.W20 = tu.W20.astype(float)
        self.record_wind = environment is not None
        self.record_fail = record_fail
        k_max = steps // record_every + 1
        self.k_max = k_max
        self.rec_t = np.arange(k_max) * record_every * dt
        self.rec_X = record_array(k_max, 17, n)
        self.rec_inc = record_array(k_max, len(CONTROLS), n)
        self.rec_cmd = record_array(k_max, len(CONTROLS), n)
        self.rec_w = record_array(k_max if self.record_wind else 1, len(WINDS), n)
        self.rec_fail = record_array(k_max if record_fail else 1, 2, n, dtype=bool)
        # The compiled loop can write each record's outputs as it flies (at a record per controller sample, the
        # outputs it measured for the controller); else, and on numpy, they are computed from the records afterwards.
        self.records_outputs = record_outputs and backend_name == "numba"
        self.rec_y = record_array(k_max if self.records_outputs else 1, len(OUTPUTS), n)
        # What the loops are handed: the records (n, k, channels), C-contiguous for every n and k, so that numba
        # compiles one loop (the (k, channels, n) views are C-, F- or neither-contiguous by n and k, each a
        # compilation of its own, some 10 s each on an empty cache).
        self._by_aircraft = tuple(r.transpose(2, 0, 1) for r in (self.rec_X, self.rec_inc, self.rec_cmd, self.rec_w,
                                                                  self.rec_fail, self.rec_y))
        self.y = np.zeros((len(OUTPUTS), n))
        self.wind = np.zeros((len(WINDS), n))
        self.backend = backend_name
        self._calm = None
        self._loop = backend.compiled("advance_columns") if backend_name == "numba" else advance_rows
        self._started = False
        self._measured = False  # whether self.y holds the outputs at X (a call has run)
        self.i = 0

    def _start_turbulence(self):
        """Dryden's filters start in their stationary distribution at the first state."""
        tu = self.turbulence
        if tu is None:
            return
        w = np.zeros((6, self.n))
        w[:3] = self.steady + np.where(self.shear_on, np.stack(shear_wind(self.X[9], self.X[10], self.X[11], self.sh)),
                                       0.0)
        tu.start(airspeed_kernel(self.X, w), -self.X[11])
        self.ts[:] = tu.state

    def advance(self, increments, m: int):
        """Move the batch on by m plant steps (0: only measure) with the
        increments (1, 5, n) held, or (m, 5, n) one per step; returns the
        outputs (21, n) and wind (6, n) at the new state.

        Raises
        ------
        ValueError: m steps would run past the last plant step, beyond the
            records (the compiled loop checks no index: it would write past
            their end)."""
        if m < 0 or self.i + m > self.steps + 1:
            raise ValueError(f"cannot advance {m} plant steps from step {self.i}: the last is step {self.steps}")
        if not self._started:
            self._start_turbulence()
            self._started = True
        inc = np.ascontiguousarray(increments, dtype=float)
        if self.turbulence is not None and m:
            noise = self.turbulence.noise(m)
        else:  # read by no aircraft: one block of zeros, kept (never written)
            if self._calm is None or self._calm.shape[0] < max(m, 1):
                self._calm = np.zeros((max(m, 1), 5, self.n))
            noise = self._calm
        chunks = backend.threads_for(self.n * m) if self.backend == "numba" else 1
        self._loop(self.X, self.i, m, inc, self.d_steps, self.buf, self.trim, self.fail_t, self.fail_step,
                   self.steady, self.sh, self.shear_on, self.ts, noise, self.W20, self.turb_on, self.prm, self.dt,
                   self.stop_step, self.active, self.end_step, self.end_code, self.end_index, self.record_every,
                   *self._by_aircraft, self.record_wind, self.record_fail, self.records_outputs, self._measured,
                   self.y, self.wind, min(chunks, self.n))
        self._measured = True
        self.i += m
        return self.y, self.wind

    @property
    def records(self) -> int:
        """Record indices written so far."""
        return -(-self.i // self.record_every)
