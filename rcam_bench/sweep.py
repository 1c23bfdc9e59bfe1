"""``rcam-bench sweep``: one controller over a grid of its parameters.

Every combination of the ``--param`` axes is one evaluation (of every
scenario, or of those chosen), and the whole grid is one campaign on the
engine of :mod:`rcam_bench.campaign`: each point's scenarios but the Monte
Carlo fly as one task, and its Monte-Carlo aircraft in chunks, all
submitted at once, in this process or on dask.distributed. A point's
records are those ``rcam-bench evaluate`` gives with the same parameters,
bit for bit. The sweep writes sweep.json (every point's verdict, smallest
margin and records), sweep.csv (the table) and sweep.png (the verdicts
and smallest margins over the grid).

Axes: ``name=start:stop:count`` (``count`` values from ``start`` to
``stop``, numpy.linspace; whole numbers when the steps are), ``name=a,b,c``
(a list; each read as JSON when it parses, else kept as text) or
``name=value`` (a fixed argument).
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from rcam_bench.errors import PluginLoadError, RcamBenchError, shown_text, whole
from rcam_bench.plugins.loader import param_value, pinned, spec_of

MAX_POINTS = 10000
SWEEP_FILES = frozenset({"sweep.json", "sweep.csv", "sweep.png"})
"""The files a sweep writes into its output folder (:func:`write_sweep`)."""


class SweepError(RcamBenchError):
    """A sweep axis that cannot be read."""


def parse_axis(pair: str) -> tuple[str, list]:
    """``name=start:stop:count``, ``name=a,b,c`` or ``name=value`` to (name, values)."""
    import numpy as np

    name, sep, text = pair.partition("=")
    name = name.strip()
    if not sep or not name or not text.strip():
        raise SweepError(f"--param {shown_text(pair)}: expected name=start:stop:count, name=a,b,c or name=value, "
                         "e.g. --param gain=0.5:2.0:16")
    if ":" in text and not text.lstrip().startswith(("[", "{", '"')):
        parts = text.split(":")
        try:
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
            if len(parts) != 3 or count < 1 or not (math.isfinite(start) and math.isfinite(stop)):
                raise ValueError
        except (ValueError, IndexError):
            raise SweepError(f"--param {shown_text(pair)}: a range is start:stop:count with finite numbers and a whole "
                             "count >= 1, e.g. gain=0.5:2.0:16") from None
        if count > MAX_POINTS:  # before numpy draws them: 10^9 values had ended in the kernel's OOM killer
            many = str(count) if count < 10**9 else f"about 10^{len(str(count)) - 1}"  # not its thousands of digits
            raise SweepError(f"--param {shown_text(pair)}: {many} values, more than a whole grid may have "
                             f"({MAX_POINTS} points): use fewer values")
        values = np.linspace(start, stop, count)
        if count > 1 and all(float(v).is_integer() for v in values) and all(
                p.strip().lstrip("+-").isdigit() for p in parts[:2]):
            return name, [int(round(v)) for v in values]
        return name, [float(v) for v in values]
    if "," in text and not text.lstrip().startswith(("[", "{")):
        items = [t.strip() for t in text.split(",")]
        if any(not t for t in items):
            raise SweepError(f"--param {shown_text(pair)}: an empty value in the list; give name=a,b,c")
        return name, [param_value(t, name) for t in items]
    return name, [param_value(text.strip(), name)]


def _given_twice(axes) -> str | None:
    """The first parameter (alphabetically) with more than one axis, or None."""
    names = [n for n, _ in axes]
    return min((n for n in names if names.count(n) > 1), default=None)


def parse_axes(pairs) -> list[tuple[str, list]]:
    axes = [parse_axis(p) for p in pairs or ()]
    if _given_twice(axes):
        raise SweepError(f"--param {_given_twice(axes)} is given more than once: give each parameter one axis")
    if not any(len(v) > 1 for _, v in axes):
        raise SweepError("a sweep needs at least one --param with several values, e.g. --param gain=0.5:2.0:16 "
                         "or --param tau=0.1,0.2")
    return checked_axes(axes)


def checked_axes(axes) -> list[tuple[str, list]]:
    """``axes`` as a list of (name, values) pairs, or SweepError: each a
    parameter's name and a non-empty sequence of its values, no name twice,
    at most MAX_POINTS points in all. (From Python, a string, a scalar value
    or an empty axis had ended in Python's own TypeError or IndexError.)"""
    example = "give (name, values) pairs, e.g. [('k_phi', [1.0, 2.0])]"
    try:
        if isinstance(axes, (str, bytes)):
            raise TypeError
        pairs = [(name, values) for name, values in axes]
    except (TypeError, ValueError):
        raise SweepError(f"axes: {example}, received {shown_text(axes)}") from None
    out = []
    for name, values in pairs:
        if not isinstance(name, str) or not name.strip():
            raise SweepError(f"axes: a parameter's name is a non-empty string, received {shown_text(name)}; {example}")
        if isinstance(values, (str, bytes)) or not hasattr(values, "__len__") or len(values) == 0:
            raise SweepError(f"axes: parameter {name!r} needs a non-empty list of values, received "
                             f"{shown_text(values)}; {example}")
        out.append((name, list(values)))
    if _given_twice(out):
        raise SweepError(f"axes: parameter {_given_twice(out)!r} has more than one axis: give each parameter one")
    points = math.prod(len(v) for _, v in out)
    if points > MAX_POINTS:
        raise SweepError(f"the grid has {points} points, more than {MAX_POINTS}: use fewer values per axis")
    return out


@dataclass
class SweepResults:
    axes: list
    points: list[dict] = field(default_factory=list)
    scenarios: list = field(default_factory=list)
    controller: dict = field(default_factory=dict)
    execution: dict = field(default_factory=dict)
    wall_time: float = 0.0
    criteria: object = None
    seeds: dict = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return all(p["complete"] for p in self.points)

    @property
    def exit_code(self) -> int:
        return 0 if self.complete else 2

    def to_dict(self) -> dict:
        from rcam_bench import __version__
        from rcam_bench.controller import EVALUATION_VERSION

        return {"schema": "rcam-bench-sweep/1", "evaluation_version": EVALUATION_VERSION,
                "package_version": __version__, "controller": self.controller,
                "criteria": {"source": self.criteria.source, "sha256": self.criteria.sha256},
                "axes": [{"name": n, "values": v} for n, v in self.axes], "scenarios": self.scenarios,
                "seeds": self.seeds, "complete": self.complete, "points": self.points,
                "execution": self.execution, "wall_time_s": round(self.wall_time, 3)}


def sweep(controller: str, axes, *, scenarios=None, monte_carlo: int | None = None, seed: int = 0, criteria=None,
          isolate: bool = False, strict: bool = False, limits=None, step_timeout=None, backend=None,
          workers=None, scheduler=None, chunk_size=None, progress: bool = False) -> SweepResults:
    """Evaluate ``controller`` at every point of the grid ``axes``
    ((name, values) pairs, :func:`parse_axes`) as one campaign."""
    from rcam_bench import campaign as C
    from rcam_bench.evaluation import scenarios as S
    from rcam_bench.evaluation.criteria import CriteriaSet, load_criteria
    from rcam_bench.evaluation.evaluate import fixed_flights, wanted_scenarios
    from rcam_bench.evaluation.kinds import Scenario
    from rcam_bench.evaluation.path import ApproachPath
    from rcam_bench.model.backend import resolve
    from rcam_bench.plugins.runner import STEP_TIMEOUT, make_runner

    start = time.perf_counter()
    controller = spec_of(controller)
    if not isinstance(controller, str):  # an object had ended in an AttributeError of pinned()
        raise PluginLoadError(f"sweep: give the controller's spec (file.py, file.py:Class, module:Class, an entry "
                              f"point): each point builds it with its own parameters; received "
                              f"{type(controller).__name__}")
    axes = checked_axes(axes)
    crit = criteria if isinstance(criteria, CriteriaSet) else load_criteria(criteria)
    n_mc = S.MONTE_CARLO_N if monte_carlo is None else monte_carlo
    wanted = wanted_scenarios(crit, scenarios, n_mc, seed)
    n_mc, seed = whole(n_mc), whole(seed)  # checked: plain ints from here on
    plant = resolve(backend)
    limit = STEP_TIMEOUT if step_timeout is None else step_timeout
    grid = [dict(zip([n for n, _ in axes], combo)) for combo in itertools.product(*[v for _, v in axes])]
    fixed = [s for s in wanted if s != Scenario.MONTE_CARLO]
    n_fixed = sum(len(f.specs) for f in fixed_flights(fixed, ApproachPath()))
    mc = Scenario.MONTE_CARLO in wanted
    distributed = workers is not None or bool(scheduler)
    chunks = []
    if mc:
        size = C.chunk_size_for(n_mc, chunk_size, workers, distributed)
        chunks = [list(range(a, b)) for a, b in C.chunk_bounds(n_mc, size)]
    if workers is not None:  # a process a task at most (each point's fixed flights, its chunks); none too many
        workers, problem = C.local_cluster(workers, len(grid) * (bool(fixed) + len(chunks)),
                                           max(n_fixed if fixed else 0, len(chunks[0]) if chunks else 0))
        if problem:
            raise C.CampaignError(problem)
    here = pinned(controller)  # what every task loads, before any of the controller's code runs
    # The first point's controller loads here: an unknown parameter or a broken file is one line, before any flight.
    runner = make_runner(controller, grid[0], isolate=isolate, step_timeout=limit, limits=limits, strict=strict)
    try:
        identity = runner.identity.to_dict()
    finally:
        runner.close()
    payload = C.ControllerPayload.of(here) if distributed else here
    job = C.Job(payload, None, isolate, strict, limits, limit, plant, crit, n_mc, seed, C.fingerprint(),
                identity.get("sha256"))
    tasks = []
    for k, params in enumerate(grid):
        if fixed:
            tasks.append(((k, None), C.fly_fixed, (fixed, params), n_fixed))
        tasks += [((k, tuple(chunk)), C.fly_chunk, (chunk, params), len(chunk)) for chunk in chunks]
    engine = C.DaskEngine(workers, scheduler) if distributed else C.InProcessEngine()
    got: dict = {}
    bar = C.Bar(progress, len(grid) * (n_fixed + (n_mc if mc else 0)), unit="aircraft")
    try:
        engine.submit(job, tasks)
        execution = {"engine": "dask.distributed" if distributed else "in-process", "tasks": len(tasks),
                     "chunk_size": len(chunks[0]) if chunks else None, **engine.describe()}
        lost = engine.gather(lambda key, value: got.__setitem__(key, value), bar)
    finally:
        bar.close()
        engine.close()
    lost = dict(lost)
    out = SweepResults(axes=[list(a) for a in axes], scenarios=[str(s) for s in wanted], controller=identity,
                       execution=execution, criteria=crit,
                       seeds={"turbulence": S.TURBULENCE_SEED, "monte_carlo": seed if mc else None,
                              "monte_carlo_n": n_mc if mc else 0})
    for k, params in enumerate(grid):
        out.points.append(_point(k, params, crit, wanted, fixed, chunks, n_mc, seed, got, lost))
    out.wall_time = time.perf_counter() - start
    return out


def _point(k, params, crit, wanted, fixed, chunks, n_mc, seed, got, lost) -> dict:
    """One grid point's verdict, from its tasks' results, as rcam-bench evaluate would score it."""
    from rcam_bench.campaign import CampaignValues
    from rcam_bench.evaluation import scenarios as S
    from rcam_bench.evaluation.evaluate import Results, mc_aircraft, population

    records, errors = [], []
    if fixed:
        res = got.get((k, None))
        if res is None:
            errors.append({"flight": "fixed", "phase": "campaign", "message": lost.get((k, None), "not flown")})
        else:
            records += res["records"]
            errors += res["errors"]
    if chunks:
        values = CampaignValues()
        by_index = {s.extra["mc_index"]: s for s in S.monte_carlo_batch(n_mc, seed)}
        for chunk in chunks:
            res = got.get((k, tuple(chunk)))
            if res is None:
                why = lost.get((k, tuple(chunk)), "not flown")
                values.aircraft += mc_aircraft(crit, [(None, by_index[i], why) for i in chunk])
                errors.append({"flight": f"monte-carlo aircraft {chunk[0]}-{chunk[-1]}", "phase": "campaign",
                               "message": why})
            else:
                values.add(res)
        errors += values.errors
        aircraft, wheres = values.merged([], {})
        records += population(crit, aircraft, wheres)[0]
    # The records in the order evaluate gives them: by criterion, then scenario.
    order = {(c.id, s): n for n, (c, s) in enumerate((c, s) for c in crit.criteria for s in c.scenarios)}
    records.sort(key=lambda r: order.get((r["criterion"], r["scenario"]), len(order)))
    summary = Results(controller={}, criteria=crit, scenarios=wanted, records=records, flights=[], errors=errors,
                      seeds={}).summary()
    return {"params": params, "passed": summary["passed"], "complete": summary["complete"],
            "criteria_passed": summary["criteria_passed"], "criteria_total": summary["criteria_total"],
            "smallest_margin": summary["smallest_margin"], "errors": errors,
            "records": [{k2: r[k2] for k2 in ("criterion", "scenario", "value", "unit", "limit", "margin", "passed")}
                        for r in records]}


# --- output --------------------------------------------------------------------------

def table_rows(res: SweepResults) -> list[dict]:
    names = [n for n, _ in res.axes]
    rows = []
    for p in res.points:
        sm = p["smallest_margin"] or {}
        rows.append({**{n: p["params"][n] for n in names}, "passed": p["passed"], "complete": p["complete"],
                     "criteria_passed": p["criteria_passed"], "criteria_total": p["criteria_total"],
                     "smallest_margin": sm.get("margin"), "smallest_margin_criterion": sm.get("criterion"),
                     "smallest_margin_scenario": sm.get("scenario")})
    return rows


def sweep_folder(path: Path):
    """The output folder of a sweep (:class:`~rcam_bench.evaluation.output.OutputFolder`): an earlier
    sweep's folder (it holds sweep.json) is replaced, a folder of other files refused. Made before
    the sweep flies, so that a bad --out is refused before any flight."""
    from rcam_bench.evaluation.output import OutputFolder

    return OutputFolder(Path(path), marker="sweep.json", names=SWEEP_FILES)


def write_sweep(res: SweepResults, folder) -> dict[str, Path]:
    """sweep.json, sweep.csv and sweep.png in ``folder`` (a path, or :func:`sweep_folder`'s folder),
    replaced whole and atomically."""
    from rcam_bench.evaluation.output import OutputFolder, _clean

    out = folder if isinstance(folder, OutputFolder) else sweep_folder(folder)
    folder = out.path
    try:
        d = out.staging
        (d / "sweep.json").write_text(json.dumps(_clean(res.to_dict()), indent=2))
        rows = table_rows(res)
        with open(d / "sweep.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        plot_sweep(res).savefig(d / "sweep.png", dpi=110)
    except BaseException:
        out.discard()
        raise
    out.commit()
    return {n: Path(folder) / f"sweep.{n}" for n in ("json", "csv", "png")}


def plot_sweep(res: SweepResults):
    """The smallest margin over the grid, each point marked pass, fail or
    incomplete: a line over one axis, a map over two (panels for a third)."""
    import numpy as np

    from rcam_bench.analysis.plots import subplots

    varied = [(n, v) for n, v in res.axes if len(v) > 1]
    index = {n: {json.dumps(x): i for i, x in enumerate(v)} for n, v in varied}

    def margin(p):
        sm = p["smallest_margin"]
        return np.nan if sm is None else sm["margin"]

    def colour(p):
        return "#2e7d32" if p["passed"] else ("#9e9e9e" if not p["complete"] else "#d32f2f")

    title = (f"{res.controller.get('name', 'controller')}: the smallest margin over the grid "
             f"({', '.join(res.scenarios)})")
    if len(varied) == 1:
        (name, values), = varied
        fig, axes = subplots(1, 1, figsize=(8, 4))
        ax = axes
        numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in values)
        xs = [p["params"][name] if numeric else index[name][json.dumps(p["params"][name])] for p in res.points]
        ys = [margin(p) for p in res.points]
        ax.plot(xs, ys, "-", color="0.6", lw=1)
        for x, y, p in zip(xs, ys, res.points):
            ax.plot(x, 0.0 if np.isnan(y) else y, "o" if p["complete"] else "x", color=colour(p), ms=7)
        if not numeric:
            ax.set_xticks(range(len(values)), [str(v) for v in values])
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xlabel(name)
        ax.set_ylabel("smallest margin (negative fails)")
        ax.grid(True, alpha=0.3)
        ax.set_title(title + "\ngreen: passes every criterion; red: fails one; grey x: incomplete", fontsize=9)
        return fig
    (nx, vx), (ny, vy), *rest = varied
    # One panel per combination of the axes after the first two (at most 12), else one panel.
    panels = [dict(zip([n for n, _ in rest], combo)) for combo in itertools.product(*[v for _, v in rest])][:12]
    cols = min(3, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = subplots(rows, cols, figsize=(4.6 * cols + 1.2, 3.8 * rows + 0.8), squeeze=False)
    from matplotlib.colors import TwoSlopeNorm

    finite = [margin(p) for p in res.points if np.isfinite(margin(p))]
    # Red below zero and green above, each side on its own scale: a failing corner's -20 does not wash out +0.1.
    norm = TwoSlopeNorm(vcenter=0.0, vmin=min(finite + [-1e-3]), vmax=max(finite + [1e-3]))
    im = None
    for ax, fixed in zip(axes.ravel(), panels):
        grid = np.full((len(vy), len(vx)), np.nan)
        for p in res.points:
            if any(p["params"][n] != v for n, v in fixed.items()):
                continue
            i, j = index[ny][json.dumps(p["params"][ny])], index[nx][json.dumps(p["params"][nx])]
            grid[i, j] = margin(p)
            mark = "pass" if p["passed"] else ("n/a" if not p["complete"] else f"{p['criteria_passed']}/"
                                                                                f"{p['criteria_total']}")
            ax.text(j, i, mark, ha="center", va="center", fontsize=7, color="k",
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.7})
        im = ax.imshow(grid, origin="lower", cmap="RdYlGn", norm=norm, aspect="auto")
        ax.set_xticks(range(len(vx)), [f"{v:g}" if isinstance(v, float) else str(v) for v in vx], fontsize=7,
                      rotation=45)
        ax.set_yticks(range(len(vy)), [f"{v:g}" if isinstance(v, float) else str(v) for v in vy], fontsize=7)
        ax.set_xlabel(nx)
        ax.set_ylabel(ny)
        if fixed:
            ax.set_title(", ".join(f"{n} = {v}" for n, v in fixed.items()), fontsize=8)
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    fig.colorbar(im, ax=axes.ravel().tolist(), label="smallest margin (negative fails)")
    fig.suptitle(title + "\ncells: 'pass', or criteria passed / total; n/a: incomplete", fontsize=9)
    return fig
