"""The evaluation report (report.html): summary, criteria, flights, manoeuvres,
margins and the open-loop analysis, one self-contained file.

Figures are drawn from the flights' recorded channels; every number in the
tables is read from results.json's data.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rcam_bench.analysis import analyze  # noqa: E402
from rcam_bench.analysis import plots as analysis_plots  # noqa: E402
from rcam_bench.controller import INCREMENTS  # noqa: E402
from rcam_bench.evaluation.path import SEGMENTS  # noqa: E402
from rcam_bench.model import parameters as P  # noqa: E402
from rcam_bench.report.html import _env  # noqa: E402

DEG = 180.0 / np.pi
_TIME_SERIES = (("dVA", "m/s"), ("e_lat", "m"), ("e_vert", "m"), ("phi", "deg"), ("beta", "deg"),
                ("alpha", "deg"), ("nz", "-"), ("ny", "-"))


def _series(rec, i, name):
    if name == "dVA":
        return rec.channel("VA", i) - rec.channel("VA_ref", i)
    x = rec.channel(name, i)
    return x * DEG if name in ("phi", "beta", "alpha") else x


_POINTS = 1500
"""Points drawn per line at most: a figure a few hundred pixels wide shows no more."""
_ENVELOPE = 30
"""Groups of more aircraft than this (the Monte-Carlo population) are drawn
as the band they span, with their worst aircraft in full."""


def _thin(*arrays, points=_POINTS):
    """Every k-th sample of each array so that at most ``points`` remain (the last kept)."""
    k = max(1, -(-arrays[0].size // points))
    return tuple(np.concatenate((a[:-1:k], a[-1:])) if a.size > 1 else a for a in arrays)


def _band(ax, rec, idx, series):
    """The span (min to max at each time) of ``series(i)`` over the aircraft ``idx``."""
    k = max(int(rec.end_index[idx].max()) + 1, 1)
    stack = np.full((len(idx), k), np.nan)
    for row, i in enumerate(idx):
        v = series(i)
        stack[row, : v.size] = v
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # times no aircraft of the group reached
        lo, hi = np.nanmin(stack, axis=0), np.nanmax(stack, axis=0)
    t, lo, hi = _thin(rec.t[:k], lo, hi)
    ax.fill_between(t, lo, hi, color="C0", alpha=0.25, lw=0, label=f"{len(idx)} aircraft, min to max")


def _lines(ax, rec, idx, worst, x_of, y_of, lw=(1.6, 0.7)):
    """Each aircraft's line (thinned), the worst one bold; a band for a large group."""
    others = [i for i in idx if i != worst]
    if len(idx) > _ENVELOPE and x_of is None:
        _band(ax, rec, others, y_of)
    else:
        for i in others:
            x = rec.time(i) if x_of is None else x_of(i)
            ax.plot(*_thin(x, y_of(i), points=_POINTS if len(idx) <= _ENVELOPE else 300), lw=lw[1], alpha=0.45)
    x = rec.time(worst) if x_of is None else x_of(worst)
    ax.plot(*_thin(x, y_of(worst), points=3 * _POINTS), lw=lw[0], alpha=1.0, color="C3" if len(idx) > 1 else None)


def _worst(rec, idx):
    """The aircraft of a group with the largest |e_lat| + |e_vert| peak."""
    peaks = [np.nanmax(np.abs(rec.channel("e_lat", i))) + np.nanmax(np.abs(rec.channel("e_vert", i))) for i in idx]
    return idx[int(np.argmax(peaks))]


def _path_figures(rec, idx, specs, path):
    worst = _worst(rec, idx)
    figs = {}
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    s = np.linspace(0, path.gate, 2000)
    px, py, _ = path.ground(s)
    h_ref, _ = path.altitude(s)
    axes[0].plot(py, px, "k--", lw=1, label="reference")
    axes[1].plot(s, h_ref, "k--", lw=1, label="reference")
    for b, name in zip(path.starts[1:5], SEGMENTS[1:]):
        bx, by, _ = path.ground(np.array([b]))
        axes[0].plot(by, bx, "k|", ms=12)
        axes[0].annotate(name, (by[0], bx[0]), fontsize=8)
        axes[1].axvline(b, color="grey", lw=0.6)
    for i in idx:
        lw, alpha = (2.0, 1.0) if i == worst else (0.8, 0.5)
        points = _POINTS if i == worst or len(idx) <= _ENVELOPE else 300
        x, y, h = _thin(rec.channel("x", i), rec.channel("y", i), -rec.channel("z", i), points=points)
        prog = _thin(_progress(rec, i, path), points=points)[0]
        axes[0].plot(y, x, lw=lw, alpha=alpha, label=specs[i].label if i == worst else None)
        axes[1].plot(prog, h, lw=lw, alpha=alpha)
        spec = specs[i]
        if np.isfinite(spec.fail_engine1_progress):
            fx, fy, _ = path.ground(np.array([spec.fail_engine1_progress]))
            axes[0].plot(fy, fx, "rx", ms=10, label="engine failure")
            axes[1].axvline(spec.fail_engine1_progress, color="r", ls=":", label="engine failure")
        if spec.shear > 0:
            st = path.starts
            axis = st[4] + (path.altitude(np.array([st[4]]))[0][0] - 400.0) / np.tan(-path.glide)
            axes[1].axvspan(axis - 1000.0, axis + 1000.0, color="orange", alpha=0.15, label="windshear vortices")
    axes[0].set_xlabel("east [m]")
    axes[0].set_ylabel("north [m]")
    axes[0].set_aspect("equal", adjustable="datalim")
    axes[1].set_xlabel("progress along the path [m]")
    axes[1].set_ylabel("altitude [m]")
    for ax, loc in zip(axes, ("upper left", "upper right")):
        ax.grid(True, alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        unique = dict(zip(labels, handles))
        ax.legend(unique.values(), unique.keys(), fontsize=7, loc=loc)
    fig.tight_layout()
    figs["track"] = fig
    figs["histories"] = _histories(rec, idx, worst)
    figs["controls"] = _controls(rec, idx, worst)
    return figs


def _progress(rec, i, path):
    """Progress along the path of each sample: the projection nearest the
    ground distance flown so far (one vectorised projection)."""
    x, y, t = rec.channel("x", i), rec.channel("y", i), rec.time(i)
    vg = np.hypot(rec.channel("uV", i), rec.channel("vV", i))
    flown = np.concatenate(([0.0], np.cumsum(0.5 * (vg[1:] + vg[:-1]) * np.diff(t))))
    return path.project(x, y, flown - 50.0)


def _histories(rec, idx, worst):
    fig, axes = plt.subplots(4, 2, figsize=(12, 9), sharex=True)
    for ax, (name, unit) in zip(axes.ravel(), _TIME_SERIES):
        _lines(ax, rec, idx, worst, None, lambda i, name=name: _series(rec, i, name))
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def _controls(rec, idx, worst):
    fig, axes = plt.subplots(5, 2, figsize=(12, 10), sharex=True)
    for j, (a, name) in enumerate(zip(P.ACTUATORS, INCREMENTS)):
        def pos(i, name=name):
            return rec.channel(f"{name}_pos", i) * DEG

        def rate(i, name=name):
            t, p = rec.time(i), pos(i)
            return np.gradient(p, t) if t.size > 1 else np.zeros_like(p)

        _lines(axes[j, 0], rec, idx, worst, None, pos, lw=(1.4, 0.7))
        _lines(axes[j, 1], rec, idx, worst, None, rate, lw=(1.4, 0.7))
        for lim in (a.min, a.max):
            axes[j, 0].axhline(lim * DEG, color="r", ls="--", lw=0.8)
        for lim in (-a.rate, a.rate):
            axes[j, 1].axhline(lim * DEG, color="r", ls="--", lw=0.8)
        axes[j, 0].set_ylabel(f"{name} [deg]")
        axes[j, 1].set_ylabel(f"{name} rate [deg/s]")
        for ax in axes[j]:
            ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def _manoeuvre_figure(rec, i, spec, records):
    from rcam_bench.evaluation import scenarios as S

    step = spec.extra["step"]
    t = rec.time(i)
    if "dh" in step:
        y, target, label = -rec.channel("z", i) - (-rec.trim.state[11, i]), step["dh"], "h - h0 [m]"
    elif "dVA" in step:
        y, target, label = rec.channel("VA", i) - S.VA_REF, step["dVA"], "VA - 80 [m/s]"
    else:
        y = rec.channel("e_lat", i) + np.where(t >= S.MANOEUVRE_STEP_TIME, step["dlateral"], 0.0)
        target, label = step["dlateral"], "lateral displacement [m]"
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, y, label="response")
    ax.step([0, S.MANOEUVRE_STEP_TIME, t[-1]], [0, target, target], "k--", where="post", label="reference")
    ax.axhspan(0.95 * target, 1.05 * target, color="g", alpha=0.1, label="5 % band")
    marks = {r["criterion"].split(".")[-1]: r["value"] for r in records}
    if marks.get("rise") is not None:
        ax.axvline(S.MANOEUVRE_STEP_TIME + marks["rise"], color="b", ls=":", label=f"rise {marks['rise']:.1f} s")
    if marks.get("settling") is not None:
        ax.axvline(S.MANOEUVRE_STEP_TIME + marks["settling"], color="g", ls=":",
                   label=f"settled {marks['settling']:.1f} s")
    if marks.get("overshoot") is not None:
        ax.axhline(target * (1 + marks["overshoot"] / 100.0), color="m", ls=":",
                   label=f"overshoot {marks['overshoot']:.1f} %")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(label)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return fig


ANALYSIS_CONDITIONS = ((80.0, 120000.0), (70.0, 120000.0))
"""(VA [m/s], mass [kg]) of the report's open-loop analysis sections."""


def report_analyses(progress=None) -> list[dict]:
    """The report's analysis sections (data and figures), from the user cache when it holds them."""
    from rcam_bench.analysis.cache import cached

    def compute():
        if progress:
            progress("computing the open-loop analysis (once per version; cached for later reports) ...")
        out = []
        for va, mass in ANALYSIS_CONDITIONS:
            a = json.loads(json.dumps(analyze(va, mass).to_dict(), default=_plain))
            images = {k: analysis_plots.png_base64(f(a)) for k, f in analysis_plots.FIGURES.items()}
            out.append({"d": a, "images": images, "prefix": f"a{int(va)}-", "title": f"{va:g} m/s"})
        return out

    payload, _ = cached([list(c) for c in ANALYSIS_CONDITIONS], compute)
    return payload


def _plain(value):
    """JSON for numpy values in the analysis."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")


def build_report(results, data: dict, with_analysis: bool = True, progress=None) -> str:
    """The report as one HTML string (``data`` is results.json's content); ``progress``
    is called with a line of text before slow steps."""
    png = analysis_plots.png_base64
    scen_sections = []
    records_by_scen: dict[str, list] = {}
    for r in data["records"]:
        records_by_scen.setdefault(r["scenario"], []).append(r)
    for flight in results.flights:
        rec = flight.record
        groups: dict[str, list] = {}
        for i, s in enumerate(flight.specs):
            groups.setdefault(s.scenario, []).append(i)
        for scen, idx in groups.items():
            section = {"name": scen, "records": records_by_scen.get(scen, []), "images": {}, "margins": None,
                       "aircraft": [dict(flight.specs[i].to_dict(),
                                         end_reason=rec.end_reason[i] if rec else "not flown") for i in idx]}
            if rec is not None and flight.name == "path":
                section["images"] = {k: png(f) for k, f in _path_figures(rec, idx, flight.specs, results.path).items()}
            elif rec is not None and flight.name == "manoeuvres":
                section["images"] = {"response": png(_manoeuvre_figure(rec, idx[0], flight.specs[idx[0]],
                                                                      records_by_scen.get(scen, []))),
                                     "histories": png(_histories(rec, idx, idx[0]))}
            elif rec is not None and flight.name == "margins":
                section["margins"] = _margin_rows(results)
            scen_sections.append(section)
    analyses = report_analyses(progress) if with_analysis else []
    from rcam_bench import __version__

    return _env().get_template("evaluation.html.j2").render(d=data, scenarios=scen_sections, analyses=analyses,
                                                           version=__version__)


def _margin_rows(results):
    from rcam_bench.evaluation.evaluate import aircraft_view, margins

    flight = next(f for f in results.flights if f.name == "margins")
    m = margins({i: aircraft_view(flight, i, s) for i, s in enumerate(flight.specs)}, flight.specs)
    return [{"case": k, "stable": v} for k, v in m["stable"].items()]


def write_report(results, data: dict, out_dir: Path, with_analysis: bool = True, progress=None) -> Path:
    path = out_dir / "report.html"
    path.write_text(build_report(results, data, with_analysis, progress), encoding="utf-8")
    return path
