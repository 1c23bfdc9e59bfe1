"""Monte-Carlo campaigns in chunks: in this process, or on dask.distributed.

A campaign's N aircraft are split into chunks of consecutive indices. Each
chunk is one task: it flies in batches of at most :data:`MAX_BATCH`
aircraft, each with a freshly loaded controller (with the isolation the
command line chose), and returns only its aircraft's values
(:func:`~rcam_bench.evaluation.evaluate.mc_aircraft`) and where its worst
aircraft reached them (:func:`~rcam_bench.evaluation.evaluate.mc_where`),
never time histories. Every aircraft draws from its own index
(:func:`~rcam_bench.evaluation.scenarios.monte_carlo_draws`) and flies
independently of its batch-mates, so the values, the population and
results.json are the same, bit for bit, whatever the chunk size, the number
of workers or the order in which chunks finish.

Where the chunks fly:

- in this process (no ``workers``, no ``scheduler``): the first chunk flies
  in the evaluation's one batch with the other flights (its time histories
  feed the report), the others after it, one batch each; dask is never
  imported;
- on dask.distributed: ``workers=k`` starts a ``LocalCluster`` of k worker
  processes, ``scheduler="tcp://host:8786"`` uses a running cluster. Each
  task carries the controller file's bytes and their SHA-256 (checked on
  arrival: workers need no shared file system) and the client's software
  versions (checked too). dask re-runs the chunks of a worker that dies;
  every aircraft is counted once, by index.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from rcam_bench import interrupts
from rcam_bench.errors import RcamBenchError, whole

DEFAULT_CHUNK = 512
"""Aircraft per chunk in this process (the default campaign of 300 is one
batch with the other flights, as before chunks)."""
MIN_CHUNK = 32
MAX_BATCH = 512
"""Most aircraft one batch flies (a chunk is flown in batches of this many):
a batch keeps its time histories until it is scored, about 8 MB per
aircraft, and per-sample costs are spread well before this."""
WORKER_WAIT = 60.0
"""How long a scheduler may take to have a worker. [s]"""
AIRCRAFT_BYTES = 8 * 1024
"""What the client keeps for each of a campaign's aircraft until results.json
is written, with room to spare: its drawn parameters (about 1.1 KB) and its
values (about 2.1 KB), measured with tracemalloc in the tests."""


def memory_room() -> int:
    """The bytes this process may use: the machine's memory, or its address-space limit if lower."""
    try:
        import resource

        room = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (ImportError, AttributeError, OSError, ValueError):  # a system that cannot say: no bound
        return sys.maxsize
    return room if soft == resource.RLIM_INFINITY else min(room, soft)


def _beyond_half(count: int, each: int) -> tuple[int, int] | None:
    """None where ``count`` things of ``each`` bytes take at most half of
    :func:`memory_room`; else (that room, the most of them that would)."""
    room = memory_room()
    return None if 2 * count * each <= room else (room, room // (2 * each))


WORKER_BYTES = 1024**3
"""A local worker process before what it flies: Python, numpy, numba, dask and
rcam-bench's kernels. A worker flying chunks of one aircraft peaked at 213 MB
(resident) with the kernels cached, and at 755 MB where it compiled them (an
empty cache, as on a new machine: every worker compiles at once), measured;
with room to spare. The tests check real workers against it."""
FLYING_BYTES = 10 * 1024**2
"""What a batch keeps of each aircraft it flies until it is scored, its time
histories: a worker flying chunks of 32 peaked 259 MB above one flying chunks
of one, 8.3 MB an aircraft, measured (the records alone are 5.1 MB for the
nominal approach, 7.6 MB with the outputs the compiled loop records as it
flies, which the tests check); with room to spare."""


def local_cluster(workers: int, tasks: int, batch: int) -> tuple[int, str | None]:
    """(worker processes to start, problem) for ``tasks`` tasks, each flying
    at most ``batch`` aircraft at a time, on a LocalCluster of ``workers``
    asked for; checked before any process starts. No more processes start
    than there are tasks: a worker beyond them would fly nothing. Those that
    start may take at most half of :func:`memory_room` (each
    :data:`WORKER_BYTES`, and :data:`FLYING_BYTES` for each aircraft of its
    batch), leaving the rest to this process, which flies the evaluation's
    other scenarios meanwhile."""
    start = max(1, min(workers, tasks))
    batch = min(batch, MAX_BATCH)
    each = WORKER_BYTES + batch * FLYING_BYTES
    beyond = _beyond_half(start, each)
    if beyond is None:
        return start, None
    room, most = beyond
    fix = (f"give --workers up to {most}" if most >= 1 else
           f"give a --chunk-size below {batch}, or run the campaign on a larger machine (--scheduler)")
    return start, (f"--workers {workers}: {start} worker processes flying {batch} aircraft at a time would need "
                   f"about {_bytes_text(start * each)} (about {_bytes_text(each)} each), more than half of the "
                   f"{_bytes_text(room)} this process may use; {fix}")


def batch_problem(n: int, what: str) -> str | None:
    """Why ``n`` aircraft flying at once in one batch cannot be held here:
    each keeps about :data:`FLYING_BYTES` of time histories while it flies,
    and the batch may take at most half of :func:`memory_room`. ``what``
    names the argument that asked for them."""
    beyond = _beyond_half(n, FLYING_BYTES)
    if beyond is None:
        return None
    room, most = beyond
    return (f"{what} {n}: {n} aircraft flying at once would keep about {_bytes_text(n * FLYING_BYTES)} of time "
            f"histories (about {_bytes_text(FLYING_BYTES)} each), more than half of the {_bytes_text(room)} this "
            f"process may use; give {what} up to {most}")


def chunk_size_for(count: int, chunk_size: int | None, workers: int | None, distributed: bool) -> int:
    """The chunk size of a campaign of ``count`` aircraft: the one asked for;
    else, on dask, a few chunks for each worker (:func:`default_chunk`); else
    :data:`DEFAULT_CHUNK`."""
    return chunk_size or (default_chunk(count, workers or 1) if distributed else DEFAULT_CHUNK)


def campaign_workers(workers: int, count: int, chunk_size: int | None) -> tuple[int, str | None]:
    """:func:`local_cluster` for a campaign of ``count`` aircraft in chunks
    (of ``chunk_size``, else :func:`chunk_size_for`'s), as :class:`Campaign`
    will start it: for the command line to say before anything else."""
    size = chunk_size_for(count, chunk_size, workers, True)
    return local_cluster(workers, -(-count // size), size)


def _bytes_text(n: float) -> str:
    return f"{n / 1e12:.1f} TB" if n >= 1e12 else f"{n / 1e9:.1f} GB" if n >= 1e9 else f"{n / 1e6:.0f} MB"


def size_problem(n: int) -> str | None:
    """Why a campaign of ``n`` aircraft cannot be held here, checked before
    any is drawn (:func:`~rcam_bench.evaluation.scenarios.monte_carlo_batch`,
    and the command line before anything else): what it keeps per aircraft (:data:`AIRCRAFT_BYTES`) may take
    at most half of :func:`memory_room`, leaving the rest to the batch that
    flies (about 8 MB an aircraft while it flies)."""
    beyond = _beyond_half(n, AIRCRAFT_BYTES)
    if beyond is None:
        return None
    room, most = beyond
    return (f"--monte-carlo {n}: the campaign would keep about {_bytes_text(n * AIRCRAFT_BYTES)} for the draws "
            f"and values of its aircraft, more than half of the {_bytes_text(room)} this process may use; give N up "
            f"to {most}")


class CampaignError(RcamBenchError):
    """The cluster cannot run the campaign (unreachable, no worker, other software)."""


def fingerprint() -> dict:
    """The software whose versions decide an aircraft's values, bit for bit."""
    import numpy

    from rcam_bench import __version__  # read at each call: a worker's own

    try:
        from importlib.metadata import version

        numba = version("numba")
    except Exception:  # noqa: BLE001 - not installed: the numpy backend
        numba = None
    return {"rcam-bench": __version__, "numpy": numpy.__version__, "numba": numba,
            "python": "%d.%d" % sys.version_info[:2]}


def fingerprint_problem(mine: dict, theirs: dict, where: str) -> str | None:
    """One line naming the first difference between the client's software and a worker's, or None."""
    for key in mine:
        if mine[key] != theirs.get(key):
            return (f"{where} runs {key} {theirs.get(key)}, this client {mine[key]}: install the same version on "
                    f"every worker (pip install 'rcam-bench=={mine['rcam-bench']}' brings its dependencies; "
                    "docs/campaigns.md)")
    return None


def chunk_bounds(count: int, size: int) -> list[tuple[int, int]]:
    """Consecutive [start, stop) positions of ``count`` aircraft in chunks of ``size``."""
    return [(a, min(a + size, count)) for a in range(0, count, size)]


def default_chunk(count: int, workers: int) -> int:
    """A chunk size that keeps each worker busy with a few chunks (so a lost
    worker costs little) without making batches too small to be efficient."""
    return max(MIN_CHUNK, min(DEFAULT_CHUNK, math.ceil(count / (3 * max(workers, 1)))))


# --- the controller as it travels ------------------------------------------------

@dataclass(frozen=True)
class ControllerPayload:
    """A controller spec as a worker receives it: a file's name, bytes and
    SHA-256 (``file.py``, ``file.py:Class``, ``.fmu``, ``.onnx``), or a spec
    the worker resolves itself (``module:Class``, an entry point: installed
    on the workers)."""

    spec: str
    name: str | None = None
    data: bytes | None = None
    sha256: str | None = None
    attr: str | None = None

    @classmethod
    def of(cls, spec: str) -> ControllerPayload:
        from rcam_bench.plugins.loader import _is_file_spec, _split_spec

        part, attr = _split_spec(spec)
        if not _is_file_spec(part):
            return cls(spec)
        data = Path(part).read_bytes()
        return cls(spec, Path(part).name, data, hashlib.sha256(data).hexdigest(), attr)

    def unpack(self) -> tuple[str, str | None]:
        """(spec to load here, temporary folder to remove afterwards or None);
        a file whose bytes do not match their SHA-256 is refused."""
        if self.data is None:
            return self.spec, None
        got = hashlib.sha256(self.data).hexdigest()
        if got != self.sha256:
            raise CampaignError(f"the controller file {self.name} arrived with SHA-256 {got}, not {self.sha256}: "
                                "refusing to fly it")
        folder = tempfile.mkdtemp(prefix="rcam-bench-chunk-")
        path = Path(folder) / self.name
        path.write_bytes(self.data)
        return (f"{path}:{self.attr}" if self.attr else str(path)), folder


@dataclass(frozen=True)
class Job:
    """What every chunk of one campaign shares (sent to each worker once)."""

    controller: object  # ControllerPayload; in this process, the spec itself or a controller object
    params: dict | None
    isolate: bool
    strict: bool
    limits: object
    step_timeout: float
    backend: str
    criteria: object
    n: int
    seed: int
    fingerprint: dict
    sha256: str | None = None  # the client's SHA-256 of the controller's source, which the worker's must match


@dataclass
class ChunkValues:
    """What one chunk returns."""

    indices: list[int]
    aircraft: list[dict]
    wheres: dict
    errors: list[dict]
    identity: dict | None
    isolation: dict | None
    wall_time: float
    worker: str = ""


def _checked(job: Job) -> None:
    problem = fingerprint_problem(job.fingerprint, fingerprint(), f"worker {_worker_name()}")
    if problem:
        raise CampaignError(problem)


def _fly(job: Job, flights, path, params) -> dict:
    """:func:`~rcam_bench.evaluation.evaluate.fly_batch` of ``flights`` with
    ``job``'s controller and ``params`` (a payload unpacked into a temporary
    folder, removed afterwards), on the job's backend."""
    from rcam_bench.evaluation.evaluate import fly_batch
    from rcam_bench.model.backend import use
    from rcam_bench.plugins.runner import InProcessRunner, make_runner
    from rcam_bench.plugins.sandbox import now_ticks

    run_tick = now_ticks()
    folder = None
    try:
        if isinstance(job.controller, (ControllerPayload, str)):
            spec, folder = (job.controller.unpack() if isinstance(job.controller, ControllerPayload)
                            else (job.controller, None))

            def new_runner():
                return make_runner(spec, params, isolate=job.isolate, step_timeout=job.step_timeout,
                                   limits=job.limits, strict=job.strict)
        else:
            def new_runner():
                return InProcessRunner.for_object(job.controller, step_timeout=job.step_timeout)
        with use(job.backend):
            return fly_batch(flights, new_runner, path, False, job.backend, job.isolate, run_tick, first=False)
    finally:
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)


def _same_controller(job: Job, identity, name: str) -> list[dict]:
    if identity is not None and job.sha256 and identity.get("sha256") not in (None, job.sha256):
        worker = _worker_name()
        message = (f"the controller file changed during the run: {identity.get('source')} has SHA-256 "
                   f"{identity['sha256']}, the run started with {job.sha256}; keep the file unchanged while it "
                   "runs") if worker == "in-process" else (
                   f"the controller on worker {worker} has SHA-256 {identity['sha256']}, the client's "
                   f"{job.sha256}: install the same controller on every worker")
        return [{"flight": name, "phase": "load", "t": None, "detail": "", "message": message}]
    return []


def fly_fixed(job: Job, wanted, params=None) -> dict:
    """Fly the scenarios ``wanted`` but the campaign (path scenarios,
    manoeuvres, margins) as one batch and score them: a sweep's task.
    Returns the records, the margin values, the errors and the identity."""
    from rcam_bench.evaluation.evaluate import fixed_flights, score
    from rcam_bench.evaluation.path import ApproachPath
    from rcam_bench.plugins.sandbox import protect_scorer

    _checked(job)
    protect_scorer()
    path = ApproachPath()
    flights = fixed_flights(wanted, path)
    flown = _fly(job, flights, path, job.params if params is None else params)
    records, _ = score(flights, job.criteria, wanted, path)
    return {"records": records, "errors": flown["errors"] + _same_controller(job, flown["identity"], "fixed"),
            "identity": flown["identity"], "isolation": flown["isolation"]}


def fly_chunk(job: Job, indices, params=None) -> ChunkValues:
    """Fly the campaign's aircraft ``indices`` and score each (the task a
    worker runs; in this process, the same function), in batches of at most
    :data:`MAX_BATCH` aircraft, each with a freshly loaded controller;
    ``params``: the controller's arguments when not the job's (a sweep)."""
    from rcam_bench.plugins.sandbox import protect_scorer

    start = time.perf_counter()
    indices = list(indices)
    _checked(job)
    protect_scorer()
    out = CampaignValues()
    for a, b in chunk_bounds(len(indices), MAX_BATCH):
        out.add(_fly_batch(job, indices[a:b], job.params if params is None else params))
    return ChunkValues(indices, out.aircraft, out.wheres, out.errors, out.identity, out.isolation,
                       time.perf_counter() - start, _worker_name())


def _fly_batch(job: Job, indices: list[int], params) -> ChunkValues:
    from rcam_bench.evaluation import scenarios as S
    from rcam_bench.evaluation.evaluate import Flight, mc_aircraft, mc_where
    from rcam_bench.evaluation.kinds import FlightKind
    from rcam_bench.evaluation.path import ApproachPath

    name = f"monte-carlo aircraft {indices[0]}-{indices[-1]}"
    specs = S.monte_carlo_batch(job.n, job.seed, indices=indices)
    flights = [Flight(FlightKind.PATH, specs)]
    flown = _fly(job, flights, ApproachPath(), params)
    identity = flown["identity"]
    errors = [dict(e, flight=name) for e in flown["errors"]] + _same_controller(job, identity, name)
    f = flights[0]
    why = None if f.record is not None else (f.error or {}).get("message", "not flown")
    views = {s.extra["mc_index"]: (f.view(i) if f.record is not None else None) for i, s in enumerate(specs)}
    aircraft = mc_aircraft(job.criteria, [(views[s.extra["mc_index"]], s, why) for s in specs])
    wheres = mc_where(job.criteria, aircraft, views)
    return ChunkValues(indices, aircraft, wheres, errors, identity, flown["isolation"], 0.0)


def _worker_name() -> str:
    if "distributed" not in sys.modules:  # in this process: never imports dask
        return "in-process"
    from distributed import get_worker

    try:
        return get_worker().address
    except ValueError:
        return "in-process"


# --- the campaign -----------------------------------------------------------------

@dataclass
class CampaignValues:
    """Every chunk's values, merged: the campaign as the population scores it."""

    aircraft: list[dict] = field(default_factory=list)
    wheres: dict = field(default_factory=dict)
    errors: list[dict] = field(default_factory=list)
    identity: dict | None = None
    isolation: dict | None = None
    wall_time: float = 0.0
    execution: dict = field(default_factory=dict)

    def add(self, chunk: ChunkValues) -> None:
        self.aircraft += chunk.aircraft
        for key, got in chunk.wheres.items():
            self.wheres.setdefault(key, {}).update(got)
        self.errors += chunk.errors
        self.identity = self.identity or chunk.identity
        self.isolation = self.isolation or chunk.isolation

    def merged(self, aircraft: list[dict], wheres: dict) -> tuple[list[dict], dict]:
        """These values with those of the aircraft flown in the evaluation's
        batch, in index order; each aircraft once (a double is a bug, not a
        retry: dask gives each chunk's result once)."""
        out = sorted(aircraft + self.aircraft, key=lambda a: a["index"])
        seen = [a["index"] for a in out]
        if len(set(seen)) != len(seen):
            raise AssertionError("a Monte-Carlo aircraft was counted twice")
        both = {k: dict(v) for k, v in wheres.items()}
        for key, got in self.wheres.items():
            both.setdefault(key, {}).update(got)
        return out, both


class Campaign:
    """The Monte-Carlo aircraft of one evaluation, flown in chunks.

    ``start()`` returns the specs that fly in the evaluation's own batch
    (the first chunk, in this process) and, on a cluster, submits every
    chunk at once so they fly while the client flies the other scenarios;
    ``finish()`` flies or gathers the rest and returns the
    :class:`CampaignValues`.
    """

    def __init__(self, controller, *, params, isolate, strict, limits, step_timeout, backend, criteria, n, seed,
                 only=None, chunk_size=None, workers=None, scheduler=None):
        from rcam_bench.evaluation import scenarios as S

        if chunk_size is not None and (whole(chunk_size) is None or chunk_size < 1):
            raise S.ScenarioError(f"--chunk-size {chunk_size}: give a whole number of aircraft >= 1")
        if workers is not None and (whole(workers) is None or workers < 1):
            raise S.ScenarioError(f"--workers {workers}: give a whole number of worker processes >= 1")
        chunk_size, workers = whole(chunk_size), whole(workers)  # checked: plain ints (whole(None) is None)
        if workers is not None and scheduler:
            raise S.ScenarioError("--workers starts a cluster here and --scheduler uses a running one: give one")
        self.distributed = workers is not None or bool(scheduler)
        if self.distributed and not isinstance(controller, str):
            raise S.ScenarioError("a campaign on dask.distributed needs a controller spec (a file or module:Class) "
                                  "that the workers can load, not a controller object")
        self.controller, self.params, self.isolate, self.strict = controller, params, isolate, strict
        from rcam_bench.plugins.loader import pinned

        self._pinned = pinned(controller)  # before any of the controller's code runs here
        self.limits, self.step_timeout, self.backend, self.criteria = limits, step_timeout, backend, criteria
        self.n, self.seed, self.workers, self.scheduler = n, seed, workers, scheduler
        self.specs = S.monte_carlo_batch(n, seed, only=only)  # first: it refuses an N too large to hold
        self.indices = list(range(n)) if only is None else [only]
        size = chunk_size_for(len(self.indices), chunk_size, workers, self.distributed)
        self.chunks = [self.indices[a:b] for a, b in chunk_bounds(len(self.indices), size)]
        self.started = None  # the worker processes a LocalCluster starts: one a chunk at most
        if workers is not None:
            self.started, problem = local_cluster(workers, len(self.chunks), size)
            if problem:
                raise S.ScenarioError(problem)
        self.chunk_size = size
        self.values = CampaignValues()
        self.engine = None
        self._t0 = None

    # the evaluation calls these two

    def start(self) -> list:
        self._t0 = time.perf_counter()
        if not self.distributed:
            rest = len(self.indices) - self._here()
            self.values.execution = {"engine": "in-process", "chunk_size": self.chunk_size,
                                     "chunks": 1 + -(-rest // self.chunk_size)}
            return self.specs[: self._here()]  # the first chunk's first batch flies with the other flights
        job = self._job(self._checked_payload())
        self.engine = DaskEngine(self.started, self.scheduler)
        try:
            self.values.execution = {"engine": "dask.distributed", "chunk_size": self.chunk_size,
                                     "chunks": len(self.chunks), **self.engine.describe()}
            self.engine.submit(job, self._tasks(self.chunks))
        except BaseException:
            self.abort()
            raise
        return []

    def finish(self, progress: bool = False, sha256: str | None = None) -> CampaignValues:
        """``sha256``: that of the controller the evaluation's own batch flew; a
        later chunk in this process whose file is not that one is an error."""
        if self.engine is None:  # in this process: the rest of the campaign after that batch, chunk after chunk
            self.engine = InProcessEngine()
            rest = self.indices[self._here():]
            self._sha256 = sha256
            self.engine.submit(self._job(self._pinned),
                               self._tasks([rest[a:b] for a, b in chunk_bounds(len(rest), self.chunk_size)]))
        bar = Bar(progress, len(self.indices), done=0 if self.distributed else self._here())
        try:
            lost = self.engine.gather(lambda key, got: self.values.add(got), bar)
        finally:
            bar.close()
            self.engine.close()
        self._not_flown([(list(key), why) for key, why in lost])
        self.values.wall_time = time.perf_counter() - self._t0
        return self.values

    def abort(self) -> None:
        """Cancel what was submitted and stop a cluster started here."""
        if self.engine is not None:
            self.engine.close()

    def _here(self) -> int:
        """How many aircraft fly in the evaluation's own batch (in this process)."""
        return min(self.chunk_size, MAX_BATCH, len(self.indices))

    @staticmethod
    def _tasks(chunks) -> list:
        return [(tuple(chunk), fly_chunk, (chunk,), len(chunk)) for chunk in chunks]

    # the rest

    def _job(self, controller) -> Job:
        return Job(controller, self.params, self.isolate, self.strict, self.limits, self.step_timeout, self.backend,
                   self.criteria, self.n, self.seed, fingerprint(), getattr(self, "_sha256", None))

    def _checked_payload(self) -> ControllerPayload:
        """Load the controller here first, so that a plugin that cannot load
        is one line and exit 2 before the cluster starts."""
        from rcam_bench.plugins.runner import make_runner

        runner = make_runner(self.controller, self.params, isolate=self.isolate, step_timeout=self.step_timeout,
                             limits=self.limits, strict=self.strict)
        try:
            self.values.identity = runner.identity.to_dict()
            if self.isolate:
                self.values.isolation = runner.record()
        finally:
            runner.close()
        self._sha256 = self.values.identity.get("sha256")
        return ControllerPayload.of(self._pinned)

    def _not_flown(self, lost) -> None:
        """Aircraft of chunks that never returned (interrupted, lost with their worker): counted, without values."""
        from rcam_bench.evaluation.evaluate import mc_aircraft

        by_index = {s.extra["mc_index"]: s for s in self.specs}
        for chunk, why in lost:
            self.values.aircraft += mc_aircraft(self.criteria, [(None, by_index[i], why) for i in chunk])
            phase = "interrupted" if "interrupted" in why else "campaign"
            self.values.errors.append({"flight": f"monte-carlo aircraft {chunk[0]}-{chunk[-1]}", "phase": phase,
                                       "t": None, "message": why, "detail": ""})


def _interrupted() -> str:
    return f"not flown: the run was interrupted ({interrupts.signal_name()})"


class InProcessEngine:
    """Tasks run here, one after another, in the order given (no dask)."""

    def __init__(self):
        self.tasks = []

    def describe(self) -> dict:
        return {}

    def submit(self, job, tasks) -> None:
        """``tasks``: (key, function, arguments after the job, weight in aircraft)."""
        self.job, self.tasks = job, list(tasks)

    def gather(self, add, bar) -> list:
        for k, (key, fn, args, weight) in enumerate(self.tasks):
            if interrupts.requested():
                return [(kk, _interrupted()) for kk, *_ in self.tasks[k:]]
            add(key, fn(self.job, *args))
            bar.advance(weight)
        return []

    def close(self) -> None:
        pass


class DaskEngine:
    """Chunks as dask.distributed tasks, on a LocalCluster or a running scheduler."""

    def __init__(self, workers: int | None, scheduler: str | None):
        import logging

        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:
            raise CampaignError(f"campaigns need dask.distributed ({exc}): pip install 'distributed'") from None
        self.cluster = None
        self.futures = {}
        try:
            if scheduler:
                self.client = Client(scheduler, timeout="10s")
            else:
                # One thread per worker, numba's loops included: a worker per core, not a pool per worker.
                # dask's own logs stay off the terminal, errors too: closing a cluster whose workers are busy
                # (an interrupted run on a loaded machine) logs heartbeat tracebacks at ERROR, and what a
                # campaign loses reaches the user through its futures, one line per reason.
                self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                            dashboard_address=":0", silence_logs=logging.CRITICAL,
                                            env={"NUMBA_NUM_THREADS": "1"})
                self.client = Client(self.cluster)
        except (OSError, TimeoutError, ValueError) as exc:
            where = f"the scheduler at {scheduler}" if scheduler else "a LocalCluster"
            raise CampaignError(f"cannot connect to {where}: {exc}; check the address (tcp://host:8786) and that "
                                "the scheduler runs") from None
        try:
            self.client.wait_for_workers(1, timeout=WORKER_WAIT)
        except (TimeoutError, OSError):
            self.close()
            raise CampaignError(f"no worker joined the scheduler at {scheduler} within {WORKER_WAIT:g} s: start "
                                "workers with dask worker <address>") from None
        mine = fingerprint()
        for address, theirs in sorted(self.client.run(fingerprint).items()):
            problem = fingerprint_problem(mine, theirs, f"worker {address}")
            if problem:
                self.close()
                raise CampaignError(problem)

    def describe(self) -> dict:
        info = self.client.scheduler_info()
        return {"workers": len(info.get("workers", {})),
                "scheduler": None if self.cluster is not None else self.client.scheduler.address}

    def submit(self, job: Job, tasks) -> None:
        """As :meth:`InProcessEngine.submit`; the job (with the controller's
        bytes) goes to every worker once, every task at once."""
        [shared] = self.client.scatter([job], broadcast=True, hash=False)
        tag = f"{os.getpid()}-{id(self)}"
        self.futures = {}
        for n, (key, fn, args, weight) in enumerate(tasks):
            fut = self.client.submit(fn, shared, *args, pure=False, key=f"rcam-bench-{fn.__name__}-{n}-{tag}")
            self.futures[fut] = (key, weight)

    def gather(self, add, bar) -> list:
        """Take each task's result as it finishes (``add(key, result)``); on an
        interrupt cancel the rest. Returns the (key, why) of the tasks without a result."""
        from distributed import as_completed

        lost, handled = [], set()

        def take(fut):
            key, weight = self.futures[fut]
            handled.add(fut)
            if fut.status == "finished":
                add(key, fut.result())
            else:
                lost.append((key, _lost_reason(fut.exception() if fut.status == "error" else None)))
            bar.advance(weight)

        pending = as_completed(list(self.futures))
        while not pending.is_empty():
            if interrupts.requested():
                # Keep what has finished (nothing flown is thrown away), cancel the rest.
                left = [f for f in self.futures if f not in handled]
                for fut in [f for f in left if f.status in ("finished", "error")]:
                    take(fut)
                left = [f for f in left if f not in handled]
                self.client.cancel(left)
                lost += [(self.futures[f][0], _interrupted()) for f in left]
                break
            if not pending.has_ready():
                time.sleep(0.05)
                continue
            for fut in pending.next_batch(block=False):
                take(fut)
        return lost

    def close(self) -> None:
        try:
            if self.futures:
                self.client.cancel(list(self.futures))
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()


def cluster_processes() -> set[int]:
    """The dask worker processes this process started (a LocalCluster's, ours
    or the caller's), their descendants and multiprocessing's helper: the
    scorer's own, never a controller's leftovers to kill. Empty when dask
    was never imported."""
    if "distributed" not in sys.modules:
        return set()
    import multiprocessing.resource_tracker as rt

    from distributed import Nanny

    from rcam_bench.plugins.sandbox import descendants, process_table

    nannies = list(getattr(Nanny, "_instances", ()))  # every Nanny of this process (a WeakSet)
    roots = {getattr(n.process, "pid", None) for n in nannies if getattr(n, "process", None)}
    roots.add(getattr(rt._resource_tracker, "_pid", None))
    roots.discard(None)
    table = process_table()
    out = set(roots)
    for pid in roots:
        out.update(descendants(pid, table))
    return out


def _lost_reason(exc) -> str:
    if exc is None:
        return "not flown: the chunk was cancelled"
    if type(exc).__name__ == "KilledWorker":
        return ("not flown: the workers that took this chunk died each time (dask's allowed-failures): a controller "
                "that crashes its process? try --isolate")
    if isinstance(exc, RcamBenchError):
        return f"not flown: {exc}"
    return f"not flown: the chunk failed on its worker: {type(exc).__name__}: {exc}"


class Bar:
    """One progress bar over the campaign's aircraft, with the rate and the ETA (rich, on a terminal)."""

    def __init__(self, enabled: bool, total: int, done: int = 0, unit: str = "aircraft"):
        self.unit = unit
        self.enabled = enabled and sys.stderr.isatty() and total > done
        self.done, self.total, self.start = done, total, time.perf_counter()
        self.bar = None
        if self.enabled:
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(TextColumn("campaign"), BarColumn(),
                                TextColumn(f"{{task.completed:.0f}}/{{task.total:.0f}} {unit}"),
                                TextColumn("{task.fields[rate]}"), TimeRemainingColumn(), transient=True)
            self.bar.start()
            self.task = self.bar.add_task("campaign", total=total, completed=done, rate="")

    def advance(self, k: int) -> None:
        self.done += k
        if self.bar is not None:
            rate = self.done / max(time.perf_counter() - self.start, 1e-9)
            self.bar.update(self.task, completed=self.done, rate=f"{rate:.1f} {self.unit}/s")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


__all__ = ["Campaign", "CampaignError", "CampaignValues", "ChunkValues", "ControllerPayload", "fingerprint",
           "fly_chunk"]
