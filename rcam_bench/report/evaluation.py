"""The evaluation report (report.html): summary, criteria, flights, manoeuvres,
margins and the open-loop analysis, one self-contained file.

Figures are drawn from the flights' recorded channels; every number in the
tables is read from results.json's data.
"""

from __future__ import annotations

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
        x, y = rec.channel("x", i), rec.channel("y", i)
        prog = _progress(rec, i, path)
        axes[0].plot(y, x, lw=lw, alpha=alpha, label=specs[i].label if i == worst else None)
        axes[1].plot(prog, -rec.channel("z", i), lw=lw, alpha=alpha)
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
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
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
        for i in idx:
            lw, alpha = (1.6, 1.0) if i == worst else (0.7, 0.45)
            ax.plot(rec.time(i), _series(rec, i, name), lw=lw, alpha=alpha)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def _controls(rec, idx, worst):
    fig, axes = plt.subplots(5, 2, figsize=(12, 10), sharex=True)
    for j, (a, name) in enumerate(zip(P.ACTUATORS, INCREMENTS)):
        for i in idx:
            lw, alpha = (1.4, 1.0) if i == worst else (0.7, 0.45)
            t = rec.time(i)
            pos = rec.channel(f"{name}_pos", i) * DEG
            axes[j, 0].plot(t, pos, lw=lw, alpha=alpha)
            rate = np.gradient(pos, t) if t.size > 1 else np.zeros_like(pos)
            axes[j, 1].plot(t, rate, lw=lw, alpha=alpha)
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
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def build_report(results, data: dict, with_analysis: bool = True) -> str:
    """The report as one HTML string (``data`` is results.json's content)."""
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
    analyses = []
    if with_analysis:
        for va in (80.0, 70.0):
            a = analyze(va, 120000.0).to_dict()
            analyses.append({"d": a, "images": {k: png(f(a)) for k, f in analysis_plots.FIGURES.items()},
                             "prefix": f"a{int(va)}-", "title": f"{va:g} m/s"})
    from rcam_bench import __version__

    return _env().get_template("evaluation.html.j2").render(d=data, scenarios=scen_sections, analyses=analyses,
                                                           version=__version__)


def _margin_rows(results):
    from rcam_bench.evaluation.evaluate import aircraft_view, margins

    flight = next(f for f in results.flights if f.name == "margins")
    m = margins({i: aircraft_view(flight, i, s) for i, s in enumerate(flight.specs)}, flight.specs)
    return [{"case": k, "stable": v} for k, v in m["stable"].items()]


def write_report(results, data: dict, out_dir: Path, with_analysis: bool = True) -> Path:
    path = out_dir / "report.html"
    path.write_text(build_report(results, data, with_analysis), encoding="utf-8")
    return path
