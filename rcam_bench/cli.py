"""The ``rcam-bench`` command line: a thin shell over the library API.

Degrees at this edge (angles, turn rate), SI and radians inside and in
every ``--json`` output.
"""

from __future__ import annotations

import functools
import inspect
import json
import math
from enum import Enum
from typing import Annotated

import typer
from typer.core import TyperCommand, TyperGroup

from rcam_bench.errors import RcamBenchError, numpy_setting_problem

if (_PROBLEM := numpy_setting_problem()) is not None:  # before numpy's import, which raises on it (a traceback)
    import sys

    sys.stderr.write(f"error: {_PROBLEM}\n")
    raise SystemExit(2)

from rcam_bench.evaluation.kinds import Scenario  # noqa: E402 - numpy, once its setting is readable
from rcam_bench.model import parameters as P  # noqa: E402
from rcam_bench.model.signals import ANGLE_OUTPUTS, CONTROLS, OUTPUTS, STATES  # noqa: E402


def _trim(*args, **kwargs):
    from rcam_bench.model.trim import trim  # scipy: imported by the commands that trim, not by --help

    return trim(*args, **kwargs)


def _linearize(*args, **kwargs):
    from rcam_bench.model.linearize import linearize  # python-control, likewise

    return linearize(*args, **kwargs)


class _HelpFlag:
    """``--help`` shown as the flag it is. typer shows the type of its own help option (``--help <bool>``);
    every other flag here is declared with ``metavar=""``, which shows none."""

    def get_help_option(self, ctx):
        option = super().get_help_option(ctx)
        if option is not None:
            option.metavar = ""
        return option


class _Group(_HelpFlag, TyperGroup):
    pass


class _Command(_HelpFlag, TyperCommand):
    pass


app = typer.Typer(
    cls=_Group,
    name="rcam-bench",
    help="Benchmark flight controllers on the GARTEUR Research Civil Aircraft Model (RCAM).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # Markdown, not rich markup: rich would read the help's units ("[m/s]") as tags and drop them.
    rich_markup_mode="markdown",
)


class Lateral(str, Enum):
    zero_sideslip = "zero-sideslip"
    zero_bank = "zero-bank"
    zero_rudder = "zero-rudder"


class Method(str, Enum):
    central = "central"
    report = "report"


class Part(str, Enum):
    full = "full"
    longitudinal = "longitudinal"
    lateral = "lateral"


def _parse_wind(text: str) -> tuple[float, float, float]:
    try:
        parts = tuple(float(v) for v in text.split(","))
    except ValueError:
        parts = ()
    if len(parts) != 3 or not all(math.isfinite(v) for v in parts):
        raise typer.BadParameter(f"expected three numbers WX,WY,WZ in m/s (north, east, down), received {text!r}",
                                 param_hint="'--wind'")  # raised in the command, where no option is known
    return parts


ISOLATE_MEMORY_MAX = 1048576.0
"""The largest --isolate-memory, 1 PiB [GiB]: a limit the address-space rlimit's integer holds."""

VA_OPT = Annotated[float, typer.Option("--va", help="Airspeed [m/s].")]
GAMMA_OPT = Annotated[float, typer.Option("--gamma", help="Inertial flight-path angle, positive up [deg].")]
MASS_OPT = Annotated[float, typer.Option("--mass", help="Mass [kg], table 2.1: 100000 to 150000.")]
XCG_OPT = Annotated[float, typer.Option("--xcg", help="cg x in FM [fraction of chord], 0.15 to 0.31.")]
YCG_OPT = Annotated[float, typer.Option("--ycg", help="cg y in FM [fraction of chord], -0.03 to 0.03.")]
ZCG_OPT = Annotated[float, typer.Option("--zcg", help="cg z in FM [fraction of chord], 0 to 0.21.")]
WIND_OPT = Annotated[str, typer.Option("--wind", help="Steady wind WX,WY,WZ in FE (north, east, down) [m/s].")]
TRACK_OPT = Annotated[float, typer.Option("--track", help="Ground track from north [deg].")]
TURN_OPT = Annotated[float, typer.Option("--turn-rate", help="Heading rate, positive right [deg/s].")]
ALT_OPT = Annotated[float, typer.Option("--altitude", help="Altitude [m], 0 or more.", min=0.0)]
FAIL_OPT = Annotated[int, typer.Option("--engine-failed", help="Failed engine: 0 none, 1 left, 2 right.")]
LAT_OPT = Annotated[Lateral, typer.Option("--lateral", help="Lateral trim condition.")]
JSON_OPT = Annotated[bool, typer.Option("--json", metavar="", help="Print JSON (SI units, radians) instead of a table.")]
METHOD_OPT = Annotated[
    Method, typer.Option("--method", help="central: accurate; report: the report's one-sided 0.1 step (tables C.3, 4.1).")
]


def _trim_condition(
    va: VA_OPT = 70.0,
    gamma: GAMMA_OPT = 0.0,
    mass: MASS_OPT = P.NOMINAL_MASS,
    xcg: XCG_OPT = P.NOMINAL_CG[0],
    ycg: YCG_OPT = P.NOMINAL_CG[1],
    zcg: ZCG_OPT = P.NOMINAL_CG[2],
    wind: WIND_OPT = "0,0,0",
    track: TRACK_OPT = 0.0,
    turn_rate: TURN_OPT = 0.0,
    altitude: ALT_OPT = 1000.0,
    engine_failed: FAIL_OPT = 0,
    lateral: LAT_OPT = Lateral.zero_sideslip,
):
    """The trim options shared by trim, linearize and modes: this signature is theirs (:func:`_trim_command`)."""


def _trim_command(func):
    """Register a command that starts from a trim point: its options are the
    trim condition's (:func:`_trim_condition`, written once) and then its own;
    ``func(point, condition, **own)`` receives the trimmed point and the
    condition as given."""
    condition = inspect.signature(_trim_condition, eval_str=True).parameters
    own = [q for name, q in inspect.signature(func, eval_str=True).parameters.items()
           if name not in ("point", "condition")]

    @functools.wraps(func)
    def wrapper(**kwargs):
        given = {k: kwargs.pop(k) for k in condition}
        return func(_trim_point(**given), given, **kwargs)

    wrapper.__signature__ = inspect.Signature([*condition.values(), *own])
    return _command(wrapper)


def _trim_point(va, gamma, mass, xcg, ycg, zcg, wind, track, turn_rate, altitude, engine_failed, lateral):
    return _trim(
        VA=va,
        gamma=math.radians(gamma),
        mass=mass,
        xcg=xcg,
        ycg=ycg,
        zcg=zcg,
        wind_e=_parse_wind(wind),
        track=math.radians(track),
        turn_rate=math.radians(turn_rate),
        altitude=altitude,
        failed_engine=engine_failed,
        lateral=lateral.value.replace("-", "_"),
    )


def _command(func):
    """Register a command whose rcam-bench errors print one line and exit 2."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except RcamBenchError as exc:
            typer.echo(f"error: {exc.cli_message or exc}", err=True)
            raise typer.Exit(2) from None

    return app.command(cls=_Command)(wrapper)


def _clean(v: float) -> float:
    """Print round-off zeros as zeros."""
    return 0.0 if abs(v) < 5e-12 else v


def _echo_json(obj) -> None:
    typer.echo(json.dumps(obj, indent=2))


def _fmt_value(value: float, angle: bool) -> str:
    value = _clean(value)
    return f"{math.degrees(value):12.4f} deg" if angle else f"{value:12.4f}"


@_trim_command
def trim(point, condition: dict, as_json: JSON_OPT = False):
    """Trim the aircraft: controls, states and outputs at equilibrium."""
    c = condition
    d = point.to_dict()
    if as_json:
        _echo_json(d)
        return
    typer.echo(
        f"Trim: VA {c['va']:g} m/s, gamma {c['gamma']:g} deg, track {c['track']:g} deg, turn rate "
        f"{c['turn_rate']:g} deg/s, mass {c['mass']:g} kg, cg [{c['xcg']:g}, {c['ycg']:g}, {c['zcg']:g}] c, "
        f"wind [{c['wind']}] m/s" + (f", engine {c['engine_failed']} failed" if c["engine_failed"] else "")
    )
    typer.echo(f"  ground speed {d['ground_speed']:.3f} m/s, crab angle {math.degrees(d['crab_angle']):.3f} deg, "
               f"residual {d['residual']:.1e}")
    typer.echo("Controls:")
    for k in CONTROLS:
        typer.echo(f"  {k:<6}{_fmt_value(d['controls'][k], True)}")
    typer.echo("States:")
    angle_states = {"p", "q", "r", "phi", "theta", "psi"}
    for k in STATES:
        unit = "/s" if k in ("p", "q", "r") else ""
        typer.echo(f"  {k:<6}{_fmt_value(d['state'][k], k in angle_states)}{unit}")
    typer.echo("Outputs:")
    for k in OUTPUTS:
        v = d["outputs"][k]
        typer.echo(f"  {k:<6}{_fmt_value(v, k in ANGLE_OUTPUTS)}")


@_trim_command
def linearize(
    point,
    condition: dict,
    method: METHOD_OPT = Method.central,
    part: Annotated[Part, typer.Option("--part", help="Whole model or a sub-model.")] = Part.full,
    as_json: JSON_OPT = False,
):
    """Linearise about a trim point: A, B, C, D with named signals (SI, radians)."""
    model = _linearize(point, method=method.value)
    if part is Part.longitudinal:
        model = model.longitudinal()
    elif part is Part.lateral:
        model = model.lateral()
    if as_json:
        _echo_json(model.to_dict())
        return
    typer.echo(f"Linear model ({part.value}, {method.value} differences) at VA {condition['va']:g} m/s, gamma "
               f"{condition['gamma']:g} deg; "
               "SI units and radians; --json for C and D")
    for label, mat, rows, cols in (("A", model.A, model.states, model.states), ("B", model.B, model.states, model.inputs)):
        typer.echo(f"{label}:")
        typer.echo(" " * 8 + "".join(f"{c:>10}" for c in cols))
        for name, row in zip(rows, mat):
            typer.echo(f"{name:>8}" + "".join(f"{_clean(v):10.4f}" for v in row))


@_trim_command
def modes(point, condition: dict, method: METHOD_OPT = Method.central, as_json: JSON_OPT = False):
    """Modes of the linearised aircraft: eigenvalue, damping, frequency, time constant."""
    found = _linearize(point, method=method.value).modes()
    if as_json:
        _echo_json([m.to_dict() for m in found])
        return
    typer.echo(f"Modes at VA {condition['va']:g} m/s, gamma {condition['gamma']:g} deg, mass {condition['mass']:g} kg "
               f"({method.value} linearisation)")
    typer.echo(f"{'mode':<26}{'real':>10}{'imag':>10}{'damping':>9}{'omega0':>9}{'tau [s]':>9}")
    for m in found:
        damp = "-" if m.damping is None or m.imag == 0 else f"{m.damping:.4f}"
        tau = "-" if m.time_constant is None or m.imag != 0 else f"{m.time_constant:.3f}"
        omega = "-" if m.imag == 0 else f"{m.frequency:.4f}"
        typer.echo(f"{m.name:<26}{m.real:10.4f}{m.imag:10.4f}{damp:>9}{omega:>9}{tau:>9}")


CHECK_DURATION_MAX = 600.0
"""The longest calm check flight `check` flies (the evaluation's longest flight is 150 s). [s]"""


@_command
def check(
    controller: Annotated[str, typer.Argument(help="file.py, file.py:Class, package.module:Class, an entry point name, or a .fmu or .onnx file.")],
    param: Annotated[list[str] | None, typer.Option("--param", help="Constructor argument key=value (repeatable).")] = None,
    isolate: Annotated[bool, typer.Option("--isolate", metavar="", help="Run the controller in its own process.")] = False,
    duration: Annotated[float, typer.Option("--duration", help="Length of the calm check flight [s].")] = 10.0,
):
    """Check a controller against the contract: fly it briefly, report every violation (exit 0 or 1)."""
    from rcam_bench.evaluation.check import check_controller
    from rcam_bench.plugins.loader import parse_params, spec_problem

    if not 0.0 < duration <= CHECK_DURATION_MAX:  # False for nan too
        typer.echo(f"error: --duration {duration:g}: give a check flight of more than 0 and at most "
                   f"{CHECK_DURATION_MAX:g} s (the default is 10 s; `rcam-bench evaluate` flies the evaluation)",
                   err=True)
        raise typer.Exit(2)
    problem = spec_problem(controller)  # a spec that names nothing is bad input, not a contract violation
    if problem:
        typer.echo(f"error: {problem}", err=True)
        raise typer.Exit(2)
    report = check_controller(controller, parse_params(param), isolate=isolate, duration=duration)
    for line in report.lines():
        typer.echo(line)
    raise typer.Exit(0 if report.passed else 1)


@_command
def analyze(
    va: Annotated[float, typer.Option("--va", help="Airspeed of the analysis [m/s].")] = 80.0,
    mass: MASS_OPT = P.NOMINAL_MASS,
    out: Annotated[str | None, typer.Option("--out", help="Write analysis.html and analysis.json into this folder.")] = None,
    as_json: JSON_OPT = False,
):
    """Open-loop analysis: trim curves, modes, frequency responses, performance, turns, engine out, windshear."""
    from pathlib import Path

    from rcam_bench.analysis import analyze as run_analysis
    from rcam_bench.evaluation.output import OutputError, out_folder

    if out is not None:  # checked before the analysis runs
        target = out_folder(out, "analysis")
        if target.exists() and not target.is_dir():
            raise OutputError(f"--out {out!r} is a file, not a folder; give a folder path (it is created if missing)")
        try:
            target.mkdir(parents=True, exist_ok=True)
            probe = target / ".rcam-bench-write-test"
            probe.write_text("")
            probe.unlink()
        except OSError as exc:
            raise OutputError(f"cannot write the output folder {out!r}: {exc.strerror or exc}; choose a writable "
                              "--out") from None
    result = run_analysis(va, mass)
    data = result.to_dict()
    if as_json:
        _echo_json(data)
    if out:
        from rcam_bench.report.html import write_analysis

        path = write_analysis(result, Path(out))
        (Path(out) / "analysis.json").write_text(json.dumps(data, indent=2))
        typer.echo(f"analysis report: {path}")
    if not as_json:
        sp = data["speeds"]
        typer.echo(f"RCAM open-loop analysis at {va:g} m/s, {mass:g} kg")
        for k, label in (("stall", "stall speed"), ("min_drag", "minimum-drag speed"),
                         ("min_power", "minimum-power speed"), ("vmc", "minimum control speed Vmc")):
            typer.echo(f"  {label:<28}{sp[k]:8.2f} m/s" if sp[k] is not None else f"  {label:<28}   none")
        bc = data["performance"]["best_climb"]
        typer.echo(f"  best climb {bc['rate_of_climb']:.2f} m/s at {bc['VA']:g} m/s; back side below "
                   f"{data['backside']['crossing_speed']:.1f} m/s")


def _monte_carlo_problem(n: int | None, k: int | None, scenarios) -> str | None:
    """What is wrong with the Monte-Carlo options, checked before anything flies."""
    if n is not None and n < 0:
        return f"--monte-carlo {n}: N must be 0 (leave the scenario out) or more"
    if k is not None:
        if k < 0 or (n is not None and k >= n) or (n is None and k >= 300):
            top = (300 if n is None else n) - 1
            return f"--monte-carlo-aircraft {k}: the campaign's aircraft are 0 to {top}; give one of them"
        if n == 0:
            return "--monte-carlo-aircraft needs a campaign: drop --monte-carlo 0"
        if scenarios and list(scenarios) != [Scenario.MONTE_CARLO]:
            return "--monte-carlo-aircraft flies one Monte-Carlo aircraft only: drop --scenario"
    if n == 0 and scenarios and Scenario.MONTE_CARLO in scenarios:
        return "--scenario monte-carlo with --monte-carlo 0 flies nothing: give --monte-carlo N with N > 0"
    if n not in (None, 0) and scenarios and Scenario.MONTE_CARLO not in scenarios:
        return (f"--monte-carlo {n} has no effect: --scenario does not include monte-carlo; add "
                "--scenario monte-carlo or drop --monte-carlo")
    if n and k is None and (not scenarios or Scenario.MONTE_CARLO in scenarios):
        from rcam_bench.campaign import size_problem

        return size_problem(n)
    return None


def _campaign_problem(workers, scheduler, chunk_size, n, scenarios) -> str | None:
    """What is wrong with the campaign options, checked before anything flies."""
    if workers is not None and workers < 1:
        return f"--workers {workers}: give the number of worker processes, 1 or more"
    if chunk_size is not None and chunk_size < 1:
        return f"--chunk-size {chunk_size}: give the number of aircraft per chunk, 1 or more"
    if workers is not None and scheduler:
        return "--workers starts a cluster here and --scheduler uses a running one: give one of them"
    if scheduler is not None and not scheduler.strip():
        return "--scheduler needs the scheduler's address, e.g. tcp://host:8786"
    given = next((f for f, v in (("--workers", workers), ("--scheduler", scheduler), ("--chunk-size", chunk_size))
                  if v is not None), None)
    if given and (n == 0 or (scenarios and Scenario.MONTE_CARLO not in scenarios)):
        return (f"{given} has no effect: it spreads the Monte-Carlo campaign, which this run does not fly; add "
                f"--scenario monte-carlo or drop {given}")
    return None


def _campaign_workers(workers, n, k, chunk_size):
    """(worker processes the campaign's LocalCluster starts, why it cannot) (campaign.campaign_workers)."""
    from rcam_bench.campaign import campaign_workers
    from rcam_bench.evaluation.scenarios import MONTE_CARLO_N

    return campaign_workers(workers, 1 if k is not None else MONTE_CARLO_N if n is None else n, chunk_size)


@app.command(cls=_Command)
def evaluate(
    controller: Annotated[str, typer.Argument(help="file.py, file.py:Class, package.module:Class, an entry point name, or a .fmu or .onnx file.")],
    scenario: Annotated[list[str] | None, typer.Option("--scenario", help="Fly only this scenario (repeatable).")] = None,
    monte_carlo: Annotated[int | None, typer.Option(
        "--monte-carlo", help="Number N of Monte-Carlo aircraft (default 300; 0 leaves the scenario out).",
        show_default=False)] = None,
    monte_carlo_aircraft: Annotated[int | None, typer.Option(
        "--monte-carlo-aircraft", help="Re-fly aircraft K of the Monte-Carlo campaign (N, --seed) alone, with "
        "the draws it has in the campaign.", show_default=False)] = None,
    seed: Annotated[int, typer.Option("--seed", help="Monte-Carlo seed.")] = 0,
    criteria: Annotated[str | None, typer.Option("--criteria", help="Criteria file (TOML); default set if omitted.")] = None,
    out: Annotated[str | None, typer.Option("--out", help="Output folder (default `reports/<controller>-<UTC time>`).")] = None,
    param: Annotated[list[str] | None, typer.Option("--param", help="Constructor argument key=value (repeatable).")] = None,
    isolate: Annotated[bool, typer.Option("--isolate", metavar="", help="Run the controller in its own confined process (Landlock, limits, no pickle): for "
        "untrusted submissions. Without it the controller runs inside rcam-bench: trusted code only. "
        "See docs/ci-gating.md.")] = False,
    isolate_strict: Annotated[bool, typer.Option("--isolate-strict", metavar="", help="As --isolate, but refuse to run (exit 2) where the kernel cannot confine the "
        "controller (no Landlock).")] = False,
    isolate_memory: Annotated[float, typer.Option(
        "--isolate-memory", help="Address-space limit of the isolated controller [GiB].", min=0.25)] = 4.0,
    quiet: Annotated[bool, typer.Option("--quiet", metavar="", help="No progress bar, no table.")] = False,
    no_report: Annotated[bool, typer.Option("--no-report", metavar="", help="Skip report.html (faster CI gating).")] = False,
    no_rerun: Annotated[bool, typer.Option("--no-rerun", metavar="", help="Skip the rerun recording.")] = False,
    no_analysis: Annotated[bool, typer.Option(
        "--no-analysis", metavar="",
        help="Leave the open-loop analysis of the aircraft out of the report (it does not depend on the controller "
             "and is cached per version, so it costs time only once).")] = False,
    backend: Annotated[str | None, typer.Option(
        "--backend", metavar="NAME", show_default="$RCAM_BENCH_BACKEND, else auto",
        help="Plant backend: auto (numba when installed), numba (compiled) or numpy (the reference).")] = None,
    rerun_spawn: Annotated[bool, typer.Option("--rerun-spawn", metavar="", help="Open the rerun viewer on the recording once it is written (needs a display).")] = False,
    workers: Annotated[int | None, typer.Option(
        "--workers", help="Fly the Monte-Carlo campaign on a dask LocalCluster of this many worker processes "
        "(docs/campaigns.md).", show_default=False)] = None,
    scheduler: Annotated[str | None, typer.Option(
        "--scheduler", metavar="ADDRESS", help="Fly the Monte-Carlo campaign on the running dask cluster whose "
        "scheduler is at ADDRESS (tcp://host:8786).", show_default=False)] = None,
    chunk_size: Annotated[int | None, typer.Option(
        "--chunk-size", help="Monte-Carlo aircraft per chunk, one task each, flown in batches of at most 512 (default 512 "
        "here; on a cluster about a third of N per worker, 32 to 512). The values do not depend on it.", show_default=False)] = None,
):
    """Fly the evaluation (version rcam-bench-v2, defined in docs/evaluation.md), score it, write
    results.json, junit.xml, report.html and recording.rrd.

    Exit 0 pass, 1 fail, 2 incomplete or bad input."""
    import shlex
    from contextlib import nullcontext
    from pathlib import Path

    from rcam_bench import interrupts
    from rcam_bench.evaluation.evaluate import evaluate as run_evaluation
    from rcam_bench.evaluation.output import (
        OutputError,
        OutputFolder,
        error_lines,
        failed_start_data,
        out_folder,
        sha256_file,
        summary_lines,
        verdict_lines,
        write_failed_start,
        write_results,
    )
    from rcam_bench.evaluation.scenarios import MONTE_CARLO_N, seed_problem
    from rcam_bench.plugins import landlock
    from rcam_bench.plugins.loader import parse_params
    from rcam_bench.plugins.sandbox import GIB, Limits
    from rcam_bench.report.recording import RecordingError

    # The command line as parsed (the same whether run from a shell or a test).
    words = ["rcam-bench", "evaluate", controller]
    for name in scenario or ():
        words += ["--scenario", name]
    for flag, value, default in (("--monte-carlo", monte_carlo, None), ("--monte-carlo-aircraft", monte_carlo_aircraft, None),
                                 ("--seed", seed, 0), ("--criteria", criteria, None), ("--out", out, None)):
        if value != default:
            words += [flag, str(value)]
    for flag, value in (("--workers", workers), ("--scheduler", scheduler), ("--chunk-size", chunk_size)):
        if value is not None:
            words += [flag, str(value)]
    for p in param or ():
        words += ["--param", p]
    words += ["--isolate"] * isolate + ["--isolate-strict"] * isolate_strict + ["--quiet"] * quiet
    words += [] if backend is None else ["--backend", backend]
    if isolate_memory != 4.0:
        words += ["--isolate-memory", f"{isolate_memory:g}"]
    command_line = " ".join(shlex.quote(w) for w in words)
    stem = Path(controller.split(":")[0]).stem or controller
    problem = _monte_carlo_problem(monte_carlo, monte_carlo_aircraft, scenario) or _campaign_problem(
        workers, scheduler, chunk_size, monte_carlo, scenario)
    started = None  # the processes a LocalCluster starts (--workers): one a chunk at most
    if not problem and workers is not None:
        started, problem = _campaign_workers(workers, monte_carlo, monte_carlo_aircraft, chunk_size)
    if seed_problem(seed):
        problem = seed_problem(seed)
    if isolate_memory > ISOLATE_MEMORY_MAX:  # 1e300 GiB had overflowed the limit's integer, a traceback
        problem = (f"--isolate-memory {isolate_memory:g}: give an address-space limit of 0.25 to "
                   f"{ISOLATE_MEMORY_MAX:.0f} GiB (1 PiB)")
    n_mc = MONTE_CARLO_N if monte_carlo is None else monte_carlo
    crit = None
    if not problem:
        # What needs no plant before the backend is chosen (numba's import, half a second of a refused run):
        # the criteria file, the scenarios it and --scenario name, a controller file that is not there.
        from rcam_bench.evaluation.evaluate import checked_inputs

        try:
            crit, _ = checked_inputs(controller, criteria, scenario or None, n_mc, seed, monte_carlo_aircraft)
        except RcamBenchError as exc:
            problem = str(exc)
    if not problem:
        from rcam_bench.errors import ParameterError
        from rcam_bench.model.backend import resolve

        try:
            backend = resolve(backend)
        except ParameterError as exc:
            problem = str(exc)
    if problem:
        typer.echo(f"error: {problem}", err=True)
        raise typer.Exit(2)
    if started is not None and started < workers and not quiet:
        typer.echo(f"--workers {workers}: the campaign has {started} chunk{'s' * (started != 1)}, so "
                   f"{started} worker process{'es start' if started != 1 else ' starts'}", err=True)
    try:
        out_dir = out_folder(out, stem)
        folder = OutputFolder(out_dir)
    except RcamBenchError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    isolated = isolate or isolate_strict
    limits = Limits(memory=int(isolate_memory * GIB))
    if isolated:
        # Everything the scorer imports after the flight is imported before the controller starts.
        from rcam_bench.report import preload

        preload(report=not no_report, recording=not no_rerun)
        if landlock.abi_version() < 1 and not isolate_strict:
            typer.echo("warning: this kernel offers no Landlock: --isolate runs the controller in its own process "
                       "with resource limits, but cannot stop it from writing files or using the network "
                       "(recorded in results.json; --isolate-strict refuses to run)", err=True)
    replaced = (out_dir / "results.json").is_file()
    # In process, the recording's writer starts now and imports rerun while the run flies; under --isolate
    # the scorer writes it (and has imported everything it uses before the controller starts).
    recorder = None
    if not (no_rerun or isolated):
        from rcam_bench.report.recording import Recorder

        try:
            recorder = Recorder()
        except OSError:  # no process to be had (a limit on processes): the recording is written here
            recorder = None
    with interrupts.installed(), recorder or nullcontext():
        try:
            folder.begin(failed_start_data("run in progress (a run that stops here was interrupted or killed)",
                                           command_line, controller, phase="in progress"))
            try:
                results = run_evaluation(controller, scenarios=scenario or None, monte_carlo=n_mc, seed=seed,
                                         monte_carlo_aircraft=monte_carlo_aircraft,
                                         criteria=crit, params=parse_params(param), isolate=isolated,
                                         progress=not quiet, command_line=command_line, limits=limits,
                                         strict=isolate_strict, backend=backend, workers=workers,
                                         scheduler=scheduler, chunk_size=chunk_size)
            except (RcamBenchError, MemoryError) as exc:
                problem = str(exc) if isinstance(exc, RcamBenchError) else (
                    f"out of memory while evaluating ({str(exc) or 'an allocation failed'}); fly fewer aircraft at once "
                    "(a smaller --chunk-size or --monte-carlo), or give the run more memory")
                write_failed_start(folder.staging, problem, command_line, controller)
                folder.commit()
                typer.echo(f"error: {problem}", err=True)
                typer.echo(f"results (no records): {out_dir / 'results.json'}", err=True)
                raise typer.Exit(2) from None
            data = write_results(results, folder.staging)
            digest = sha256_file(folder.staging / "results.json")
            written, stopped = [], False
            try:
                with interrupts.writing():
                    from rcam_bench.report.files import write_artifacts

                    write_artifacts(results, data, folder.staging, report=not no_report, analysis=not no_analysis,
                                    recording=not no_rerun,
                                    progress=None if quiet else (lambda line: typer.echo(line, err=True)),
                                    written=written, recorder=recorder)
            except KeyboardInterrupt:
                stopped = True  # a signal while writing: keep results.json, drop what was half written
                for name in ("report.html", "analysis.html", "recording.rrd"):
                    if name not in {w[1] for w in written}:
                        (folder.staging / name).unlink(missing_ok=True)
            finally:
                folder.commit()
        except (OutputError, RecordingError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        except OSError as exc:
            typer.echo(f"error: cannot write {exc.filename or out_dir}: {exc.strerror or exc}; choose a writable "
                       "--out", err=True)
            raise typer.Exit(2) from None
        finally:  # however the run ended (a traceback of our own too), no staging folder is left behind
            folder.discard()
    if quiet:  # progress and the table go; the verdict, why a run ended early and each failure stay
        for line in verdict_lines(data):
            typer.echo(line, err=True)
    else:
        for line in summary_lines(data):
            typer.echo(line)
    for line in error_lines(data):  # why the run ended early, on stderr in every mode
        typer.echo(line, err=True)
    if replaced:
        typer.echo(f"replaced the earlier run in {out_dir}", err=True)
    typer.echo(f"results: {out_dir / 'results.json'} (sha256 {digest})  junit: {out_dir / 'junit.xml'}")
    for label, name in written:
        typer.echo(f"{label}: {out_dir / name}")
    if rerun_spawn and "recording.rrd" in {name for _, name in written} and not interrupts.requested():
        from rcam_bench.report.recording import open_viewer

        note = open_viewer(out_dir / "recording.rrd")
        if note:
            typer.echo(note, err=True)
    if interrupts.requested():
        t_int = next((e.get("t") for e in data["errors"] if e.get("phase") == "interrupted" and e.get("t") is not None),
                     None)
        where = f"at t = {t_int:.1f} s" if t_int is not None else ("while writing the report" if stopped
                                                                   else "between flights")
        typer.echo(f"interrupted {where} ({interrupts.signal_name()}); partial results in {out_dir}", err=True)
        raise typer.Exit(interrupts.exit_code())
    raise typer.Exit(results.exit_code)


@app.command(cls=_Command)
def sweep(
    controller: Annotated[str, typer.Argument(help="file.py, file.py:Class, package.module:Class, an entry point name, or a .fmu or .onnx file.")],
    param: Annotated[list[str], typer.Option(
        "--param", help="An axis of the grid (repeatable): name=start:stop:count, name=a,b,c or name=value.",
        show_default=False)],
    scenario: Annotated[list[str] | None, typer.Option("--scenario", help="Fly only this scenario (repeatable).")] = None,
    monte_carlo: Annotated[int | None, typer.Option(
        "--monte-carlo", help="Monte-Carlo aircraft per point (default 300; 0 leaves the scenario out).",
        show_default=False)] = None,
    seed: Annotated[int, typer.Option("--seed", help="Monte-Carlo seed.")] = 0,
    criteria: Annotated[str | None, typer.Option("--criteria", help="Criteria file (TOML); default set if omitted.")] = None,
    out: Annotated[str | None, typer.Option("--out", help="Output folder (default `reports/sweep-<controller>-<UTC time>`).")] = None,
    isolate: Annotated[bool, typer.Option("--isolate", metavar="", help="Run the controller in its own confined process (as evaluate --isolate).")] = False,
    isolate_strict: Annotated[bool, typer.Option("--isolate-strict", metavar="", help="As --isolate, and refuse to run where the kernel cannot confine it.")] = False,
    workers: Annotated[int | None, typer.Option(
        "--workers", help="Fly the grid on a dask LocalCluster of this many worker processes.", show_default=False)] = None,
    scheduler: Annotated[str | None, typer.Option(
        "--scheduler", metavar="ADDRESS", help="Fly the grid on the running dask cluster at ADDRESS (tcp://host:8786).",
        show_default=False)] = None,
    chunk_size: Annotated[int | None, typer.Option(
        "--chunk-size", help="Monte-Carlo aircraft per chunk.", show_default=False)] = None,
    backend: Annotated[str | None, typer.Option(
        "--backend", metavar="NAME", show_default="$RCAM_BENCH_BACKEND, else auto",
        help="Plant backend: auto, numba or numpy.")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", metavar="", help="No progress bar, no table.")] = False,
):
    """Evaluate a controller at every combination of its parameters, as one campaign; write sweep.json,
    sweep.csv and sweep.png (the verdicts and smallest margins over the grid).

    Exit 0 when every point was evaluated to its end (whatever their verdicts), 2 otherwise or on bad input."""
    from pathlib import Path

    from rcam_bench import interrupts
    from rcam_bench.evaluation.output import margin_text, out_folder
    from rcam_bench.evaluation.scenarios import seed_problem
    from rcam_bench.model.backend import resolve
    from rcam_bench.sweep import parse_axes, sweep_folder, table_rows, write_sweep
    from rcam_bench.sweep import sweep as run_sweep

    # --workers and --scheduler spread every point's flights; --chunk-size only the Monte Carlo's.
    problem = (_monte_carlo_problem(monte_carlo, None, scenario)
               or _campaign_problem(workers, scheduler, None, None, None)
               or _campaign_problem(None, None, chunk_size, monte_carlo, scenario))
    if seed_problem(seed):
        problem = seed_problem(seed)
    if problem:
        typer.echo(f"error: {problem}", err=True)
        raise typer.Exit(2)
    stem = Path(controller.split(":")[0]).stem or controller
    folder = None
    try:
        axes = parse_axes(param)
        plant = resolve(backend)
        folder = sweep_folder(out_folder(out, f"sweep-{stem}"))  # a bad --out refused before any flight
        with interrupts.installed():
            res = run_sweep(controller, axes, scenarios=scenario or None, monte_carlo=monte_carlo, seed=seed,
                            criteria=criteria, isolate=isolate or isolate_strict, strict=isolate_strict,
                            backend=plant, workers=workers, scheduler=scheduler, chunk_size=chunk_size,
                            progress=not quiet)
            files = write_sweep(res, folder)
    except RcamBenchError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    finally:  # a sweep that failed leaves no staging folder; after write_sweep's commit there is none
        if folder is not None:
            folder.discard()
    started, tasks = res.execution.get("workers"), res.execution["tasks"]
    if workers is not None and started is not None and started < workers and not quiet:
        typer.echo(f"--workers {workers}: the sweep had {tasks} task{'s' * (tasks != 1)} (each point's fixed flights "
                   f"and Monte-Carlo chunks), so {started} worker process{'es' * (started != 1)} started", err=True)
    if not quiet:
        rows = table_rows(res)
        names = [n for n, _ in axes]
        width = {n: max(len(n), *(len(f"{r[n]:g}" if isinstance(r[n], float) else str(r[n])) for r in rows))
                 for n in names}
        typer.echo("  ".join(f"{n:>{width[n]}}" for n in names) + f"  {'verdict':<10} {'criteria':>9} "
                   f"{'smallest margin':>16}  where")
        for r in rows:
            vals = "  ".join(f"{(format(r[n], 'g') if isinstance(r[n], float) else str(r[n])):>{width[n]}}"
                             for n in names)
            verdict = "pass" if r["passed"] else ("FAIL" if r["complete"] else "incomplete")
            sm = margin_text(r["smallest_margin"])
            where = (f"{r['smallest_margin_criterion']} [{r['smallest_margin_scenario']}]"
                     if r["smallest_margin_criterion"] else "")
            typer.echo(f"{vals}  {verdict:<10} {r['criteria_passed']:>4}/{r['criteria_total']:<4} {sm:>16}  {where}")
    passed = sum(p["passed"] for p in res.points)
    typer.echo(f"{passed} of {len(res.points)} points pass every criterion; "
               f"{sum(not p['complete'] for p in res.points)} incomplete ({res.wall_time:.1f} s)", err=quiet)
    for label, path in files.items():
        typer.echo(f"{label}: {path}")
    if interrupts.requested():
        typer.echo(f"interrupted ({interrupts.signal_name()}); partial sweep in {files['json'].parent}", err=True)
        raise typer.Exit(interrupts.exit_code())
    raise typer.Exit(res.exit_code)


@app.command(cls=_Command)
def compare(
    results: Annotated[list[str], typer.Argument(help="Evaluation folders or results.json files.")],
    out: Annotated[str | None, typer.Option("--out", help="Folder for compare.html (default `reports/compare-<UTC time>`).")] = None,
    force: Annotated[bool, typer.Option("--force", metavar="", help="Show runs of different evaluations side by side, marked, instead of refusing.")] = False,
):
    """Leaderboard of several evaluations: ranked by criteria passed, then by smallest margin."""
    from rcam_bench.errors import shown_path
    from rcam_bench.evaluation.output import margin_text, out_folder
    from rcam_bench.report.compare import differences, load_results, write_compare

    try:
        runs = load_results(results)
    except RcamBenchError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    why = differences(runs)
    if why and not force:
        typer.echo(f"error: {why[0]} (--force shows them side by side, unranked)", err=True)
        raise typer.Exit(2)
    try:
        out_dir = out_folder(out, "compare")
    except RcamBenchError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    try:
        path, ranked = write_compare(runs, out_dir, forced=why)
    except OSError as exc:  # a file where the folder goes, a folder that cannot be made: had been a traceback
        typer.echo(f"error: --out {shown_path(out_dir)!r} cannot be written as a folder: {exc.strerror or exc}; "
                   "give a writable folder path (it is created if missing)", err=True)
        raise typer.Exit(2) from None
    width = max(30, *(len(r["_label"]) for r in ranked))
    typer.echo(f"{'#' if why else 'rank':<5} {'run':<{width}} {'criteria passed':>16} {'smallest margin':>16}")
    for k, r in enumerate(ranked, 1):
        sm = r["summary"]["smallest_margin"]
        passed = (f"{r['summary']['criteria_passed']:>9}/{r['summary']['criteria_total']:<6}" if r["_complete"]
                  else f"{'-':>16}")
        typer.echo(f"{(k if why else r['_rank']) if r['_complete'] else '-':<5} {r['_label']:<{width}} {passed} "
                   f"{margin_text(None if sm is None else sm['margin']):>16}"
                   + ("" if r["_complete"] else f"  ({r['_status']})"))
    if why:
        typer.echo("not ranked (--force): " + "; ".join(why), err=True)
    typer.echo(f"leaderboard: {path}")


def _click_errors():
    """The module of click's exceptions as typer raises them (typer >= 0.2x carries its own click)."""
    try:
        from typer._click import exceptions
    except ImportError:  # an older typer, on click itself
        from click import exceptions
    return exceptions


def usage_error_line(exc, args=()) -> str:
    """A usage error (an unknown option or command, a value of the wrong type,
    a missing argument, a callback's BadParameter) as one line that names the
    command's help, as every other bad input is said. An error of the option
    parser carries no context: its command is the first of ``args`` (the
    command line's words) that names one."""
    message = exc.format_message().strip().rstrip(".")
    ctx = getattr(exc, "ctx", None)
    if ctx is not None:
        where = ctx.command_path
    else:
        import typer.main

        commands = typer.main.get_command(app).commands
        where = " ".join(["rcam-bench", *[a for a in args if a in commands][:1]])
    return f"error: {' '.join(message.split())}; see '{where} --help'"


_EXIT = {"code": 1}
"""The code :func:`_exit_now` exits with: main's, once it has one (an exception out of main exits 1, as Python would)."""


def _exit_now() -> None:
    """The process's last exit handler (:func:`main` registers it before any
    other): every other handler has run (a pool's, a cluster's, a weakref
    finalizer's), results and reports are closed files, so what is left is
    the interpreter's and LLVM's teardown, which writes nothing and takes
    0.4-0.6 s once numba has run a kernel. It is skipped, unless a tracer
    or coverage, which write their data then, is running."""
    import os
    import sys

    if sys.gettrace() is not None or "coverage" in sys.modules:
        return
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe or stream: nothing more can reach it
            pass
    os._exit(_EXIT["code"])


def main() -> None:
    """Entry point of the ``rcam-bench`` console script; it ends the process.

    Threads a plugin left running never keep rcam-bench alive once its
    results are written: with any non-daemon thread left, it exits at once.
    The interpreter's own teardown is skipped (:func:`_exit_now`)."""
    import atexit
    import os
    import sys
    import threading

    atexit.register(_exit_now)  # before any other handler, so it runs after all of them
    # The figures are drawn off screen, on Agg, whatever backend a user's MPLBACKEND names (the sandbox
    # gives an isolated controller the same): a name matplotlib does not know had ended the report in
    # its ValueError at import, after the flight.
    os.environ["MPLBACKEND"] = "Agg"
    errors = _click_errors()
    try:
        # Not standalone: a usage error comes here, to be said in one line (usage_error_line), where
        # typer would draw a box of six; an Exit comes back as its code (the commands return nothing).
        # Named rcam-bench however it was started (python -m rcam_bench.cli too), as the help it names.
        returned = app(prog_name="rcam-bench", standalone_mode=False)
        code = returned if isinstance(returned, int) else 0
    except getattr(errors, "NoArgsIsHelpError", ()) as exc:  # bare `rcam-bench`: its help, as before
        exc.show()
        code = exc.exit_code
    except errors.ClickException as exc:
        sys.stderr.write(usage_error_line(exc, sys.argv[1:]) + "\n")
        code = exc.exit_code
    except typer.Abort:  # (an end of input at a prompt: there is none today)
        sys.stderr.write("rcam-bench: aborted\n")
        code = 1
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except KeyboardInterrupt:
        code = 130
    from rcam_bench import interrupts

    if code == 130 and not interrupts.requested():  # Ctrl-C outside an evaluation: one line, no traceback
        sys.stderr.write("rcam-bench: interrupted\n")
    left = [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon and t.is_alive()]
    if left:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    _EXIT["code"] = code
    sys.exit(code)


if __name__ == "__main__":
    main()
