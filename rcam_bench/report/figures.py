"""The evaluation report's figures, drawn from the scorer's own signals.

Every figure reads the scorer's :func:`rcam_bench.evaluation.evaluate.aircraft_view` (``Flight.view``),
the signals each criterion is computed from, so a limit line drawn on a
signal bounds exactly what was scored. Limits are drawn over the segments
and windows their criteria cover; segments are shaded and labelled; the
engine failure and the windshear zone are marked; groups of more than
:data:`BAND` aircraft are drawn as their min-max and 5-95 % bands with the
worst aircraft bold.
"""

from __future__ import annotations

import warnings

import numpy as np
from matplotlib.transforms import blended_transform_factory

from rcam_bench.analysis.plots import subplots
from rcam_bench.controller import INCREMENTS
from rcam_bench.evaluation import scenarios as S
from rcam_bench.evaluation.criteria import UNITS
from rcam_bench.evaluation.evaluate import record_rates
from rcam_bench.evaluation.kinds import FlightKind
from rcam_bench.evaluation.metrics import Samples, crossing, normalised_step
from rcam_bench.evaluation.output import unit_suffix, value_text
from rcam_bench.evaluation.path import SEGMENTS
from rcam_bench.evaluation.scenarios import shear_zone
from rcam_bench.model import parameters as P

DEG = 180.0 / np.pi
POINTS = 1500
"""Points drawn per line at most: a figure a few hundred pixels wide shows no more."""
BAND_POINTS = 600
"""Points per band edge at most (numpy's nanpercentile costs a Python call per column)."""
BAND = 8
"""Groups of more aircraft than this (corners, Monte Carlo) are drawn as bands."""
SERIES = (("e_lat", "m"), ("e_vert", "m"), ("dVA", "m/s"), ("phi", "deg"), ("beta", "deg"), ("alpha", "deg"),
          ("dnz", "g"), ("ny", "g"))
"""The time histories: scored signals and the unit they are drawn in."""
PATH_SERIES = SERIES + (("airspeed_over_stall", "-"),)
"""The path scenarios' time histories."""
_LIMIT_METRICS = ("max_abs", "max", "min")
_LIMIT_STYLES = ("--", ":", "-.", (0, (5, 1, 1, 1)))
_WORST = "#c62828"
TITLE_Y = 1.0
"""Where a panel's title sits (axes fraction). Given no y, matplotlib measures every x tick label of the
panel to lift the title over any on top: a quarter of the Monte-Carlo distributions' drawing. These
panels have none on top, so the title sits here either way."""


def thin(*arrays, points=POINTS):
    """Every k-th sample of each array so that at most ``points`` remain (the last kept)."""
    k = max(1, -(-arrays[0].size // points))
    return tuple(np.concatenate((a[:-1:k], a[-1:])) if a.size > 1 else a for a in arrays)


class Group:
    """The aircraft of one scenario in one flight, with the scorer's signals.

    ``views[k]`` is aircraft ``idx[k]``'s :class:`AircraftView`; ``worst``
    is the position in ``idx`` of the aircraft drawn bold: the worst aircraft
    of the scenario's worst failing record, else of its largest tracking
    error. ``criteria`` are the criteria scored on the scenario, ``records``
    its records from results.json.
    """

    def __init__(self, flight, idx, scenario, criteria, records, path):
        self.flight, self.rec, self.idx, self.scenario = flight, flight.record, list(idx), scenario
        self.specs = [flight.specs[i] for i in self.idx]
        self.views = [flight.view(i) for i in self.idx]
        self.criteria = [c for c in criteria if scenario in c.scenarios]
        self.records = records
        self.path = path
        self.worst = self._worst()

    def _worst(self) -> int:
        labels = {s.label: k for k, s in enumerate(self.specs)}
        failing = sorted((r for r in self.records if not r["passed"] and r.get("worst_aircraft") in labels),
                         key=lambda r: (r["margin"] is None, r["margin"] if r["margin"] is not None else 0.0))
        if failing:
            return labels[failing[0]["worst_aircraft"]]
        peaks = [np.nanmax(np.abs(v.signals["e_lat"]), initial=0.0) + np.nanmax(np.abs(v.signals["e_vert"]),
                                                                              initial=0.0) for v in self.views]
        return int(np.argmax(peaks))

    @property
    def worst_view(self):
        return self.views[self.worst]

    @property
    def label(self) -> str:
        return self.specs[self.worst].label

    def failure_progress(self) -> float | None:
        s = self.specs[self.worst].fail_engine1_progress
        return float(s) if np.isfinite(s) else None

    def shear_zone(self) -> tuple[float, float] | None:
        """The progress span between the two windshear vortex lines, or None."""
        return shear_zone(self.path) if self.specs[self.worst].shear > 0 else None

    def limits(self, signal):
        """The criteria that bound ``signal`` sample by sample (max, min, max |x|)."""
        return [c for c in self.criteria if c.signal == signal and c.metric in _LIMIT_METRICS]

    def marks(self, signal):
        """(record, where) of the records of ``signal`` that have a place to mark."""
        by_id = {c.id: c for c in self.criteria}
        return [(r, r["where"]) for r in self.records
                if by_id.get(r["criterion"]) is not None and by_id[r["criterion"]].signal == signal
                and r.get("where") and r["where"].get("signal_value") is not None
                and r.get("worst_aircraft") == self.label]


# --- the pieces each figure shares ---------------------------------------------------

def _window(c, segment: np.ndarray, failed: np.ndarray) -> np.ndarray:
    mask = np.isin(segment, [SEGMENTS.index(s) for s in c.segments]) if c.segments != SEGMENTS else \
        np.ones(segment.size, dtype=bool)
    if c.window == "before-failure":
        mask &= ~failed
    elif c.window == "after-failure":
        mask &= failed
    return mask


def draw_limits(ax, criteria, x, segment, failed, factor=1.0):
    """Each criterion's limit over the samples its window covers (NaN elsewhere)."""
    for k, c in enumerate(criteria):
        mask = _window(c, segment, failed)
        if not mask.any():
            continue
        lim = c.limit / UNITS[c.unit] * factor
        prof = np.where(mask, lim, np.nan)
        style = dict(color="#d32f2f" if c.id.startswith(("safety", "track", "gate")) else "#ef6c00", lw=1.1,
                     ls=_LIMIT_STYLES[k % len(_LIMIT_STYLES)])
        ax.plot(x, prof, **style)
        first = int(np.argmax(mask))
        lower = c.metric != "max_abs" and c.bound == "lower"
        sense = "|x| <=" if c.metric == "max_abs" else (">=" if lower else "<=")
        # On the side of the line the samples must keep to: a limit at the panel's edge keeps its label
        # inside the frame, on a box that segment names and curves do not show through.
        ax.annotate(f"{c.id} {sense} {c.limit:g}", (x[first], lim), textcoords="offset points",
                    xytext=(2, 2 if lower else -2), va="bottom" if lower else "top", fontsize=6.5,
                    color=style["color"], clip_on=True, bbox=_LABEL_BOX)
        if c.metric == "max_abs":
            ax.plot(x, -prof, **style)


_LABEL_BOX = {"boxstyle": "square,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.75}
"""The box under a label drawn over curves and limits."""


def shade_segments(ax, x, segment, label=True):
    """Alternate shading of the path's segments along ``x``, each named at the bottom."""
    if segment.size == 0:
        return
    change = np.flatnonzero(np.diff(segment)) + 1
    starts, ends = np.r_[0, change], np.r_[change, segment.size - 1]
    tr = blended_transform_factory(ax.transData, ax.transAxes)
    for a, b in zip(starts, ends):
        seg = int(segment[a])
        if not 0 <= seg < len(SEGMENTS):
            continue
        if seg % 2:
            ax.axvspan(x[a], x[b], color="#9e9e9e", alpha=0.12, lw=0)
        if label:
            ax.text(0.5 * (x[a] + x[b]), 0.02, SEGMENTS[seg], transform=tr, ha="center", va="bottom", fontsize=7,
                    color="#555", bbox=_LABEL_BOX)


def mark_events(ax, x_failure=None, shear=None):
    if x_failure is not None:
        ax.axvline(x_failure, color="#6a1b9a", ls=":", lw=1.2, label="engine 1 fails")
    if shear is not None:
        ax.axvspan(*shear, color="#ff9800", alpha=0.13, lw=0, label="windshear vortices")


def band_or_lines(ax, xs, ys, worst, grid=None, label=None, factor=1.0, at=None):
    """Each aircraft's line, or for more than :data:`BAND` aircraft their
    min-max and 5-95 % bands on ``grid`` (x values; each aircraft
    interpolated there, NaN beyond what it flew); the worst aircraft bold.
    Values are drawn times ``factor`` (a unit).

    A band on the samples' own times (no ``grid``) reads each aircraft only
    at the band's columns, through ``at(r, idx)``: aircraft r's values at its
    sample indices ``idx`` (default ``ys[r][idx]``). A Monte-Carlo panel is
    300 aircraft of 15 000 samples, of which the band draws 600 each: with
    ``at``, only the worst aircraft's entry of ``ys`` is read, whole.

    Returns the y values drawn, for :func:`robust_ylim`: every aircraft's
    samples, or the bands' samples and the worst aircraft's."""
    n = len(ys)
    if n > BAND:
        full_grid = grid if grid is not None else max(xs, key=len)  # the first of the longest
        k = max(1, -(-full_grid.size // BAND_POINTS))
        keep = np.r_[np.arange(0, full_grid.size - 1, k), full_grid.size - 1]
        g = full_grid[keep]
        stack = np.full((n, keep.size), np.nan)
        for r, x in enumerate(xs):
            if grid is None:  # on the samples' own times: each aircraft's up to its end
                have = keep[keep < x.size]
                stack[r, : have.size] = ys[r][have] if at is None else at(r, have)
            elif x.size > 1:
                xm = np.maximum.accumulate(x)
                inside = (g >= xm[0]) & (g <= xm[-1])
                stack[r, inside] = np.interp(g[inside], xm, ys[r])
        if factor != 1.0:
            stack *= factor
        full = np.isfinite(stack).all(axis=0)  # every aircraft still flying: the fast, vectorised percentile
        p5, p95 = np.full(g.size, np.nan), np.full(g.size, np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # places no aircraft reached
            lo, hi = np.nanmin(stack, axis=0), np.nanmax(stack, axis=0)
            p5[full], p95[full] = np.percentile(stack[:, full], [5, 95], axis=0)
            if (~full).any():
                p5[~full], p95[~full] = np.nanpercentile(stack[:, ~full], [5, 95], axis=0)
        ax.fill_between(g, lo, hi, color="C0", alpha=0.18, lw=0, label=f"{n} aircraft: min to max")
        ax.fill_between(g, p5, p95, color="C0", alpha=0.35, lw=0, label="5 to 95 %")
        bold = _times(ys[worst], factor)
        drawn = [stack, bold]
    else:
        drawn = [_times(y, factor) for y in ys]
        bold = drawn[worst]
        for r, (x, y) in enumerate(zip(xs, drawn)):
            if r != worst:
                ax.plot(*thin(x, y), lw=0.8, alpha=0.6)
    ax.plot(*thin(xs[worst], bold, points=3 * POINTS), lw=1.7, color=_WORST if n > 1 else "C0",
            label=label if n > 1 else None)
    return drawn


def _times(y, factor):
    """``y`` in the unit ``factor`` converts to: the array itself where that is 1."""
    return y if factor == 1.0 else y * factor


def robust_ylim(ax, ys, limits=(), factor=1.0):
    """Clip the y axis to the bulk of the data (0.5 to 99.5 % of every
    sample drawn) and the limits, when a few samples (a divergence at the
    end of a flight) would otherwise flatten everything else; say so."""
    data = np.concatenate([np.asarray(y, dtype=float).ravel() for y in ys]) if ys else np.zeros(0)
    data = data[np.isfinite(data)]
    if data.size < 10:
        return
    lo, hi = np.percentile(data, [0.5, 99.5])
    for c in limits:
        lim = c.limit / UNITS[c.unit] * factor
        lo, hi = min(lo, lim, -lim if c.metric == "max_abs" else lim), max(hi, lim, -lim if c.metric == "max_abs"
                                                                             else lim)
    pad = 0.08 * max(hi - lo, 1e-9)
    lo, hi = lo - pad, hi + pad
    dmin, dmax = float(data.min()), float(data.max())
    span = hi - lo
    if dmax > hi + 0.5 * span or dmin < lo - 0.5 * span:
        ax.set_ylim(lo, hi)
        out = [f"max {dmax:.3g}" if dmax > hi else "", f"min {dmin:.3g}" if dmin < lo else ""]
        ax.text(0.995, 0.98, "axis clipped: " + ", ".join(o for o in out if o), transform=ax.transAxes,
                ha="right", va="top", fontsize=6.5, color="#555")


def title(fig, text: str, fontsize: float = 10) -> None:
    """The figure's title, 0.08 in from its top whatever its height (at matplotlib's 98 % of a tall figure
    it sat on the figure legend below it)."""
    fig.suptitle(text, fontsize=fontsize, y=1 - 0.08 / fig.get_figheight(), va="top")


def figure_legend(fig, axes):
    """One legend for what every panel shares (the aircraft, bands, events), outside the curves."""
    seen = {}
    for ax in np.ravel(axes):
        for h, lab in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lab, h)
    if seen:
        fig.legend(seen.values(), seen.keys(), loc="upper center", ncol=min(len(seen), 4), fontsize=7.5,
                   bbox_to_anchor=(0.5, 1 - 0.3 / fig.get_figheight()), frameon=False)


def adjust(fig, top=0.85, bottom=0.55, left=0.8, right=0.25, hspace=0.3, wspace=0.25):
    """Margins in inches (top: room for the title and the figure legend).
    Fixed margins, not tight_layout: a third of the report's drawing time
    went to measuring every tick label for it."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(top=1 - top / h, bottom=bottom / h, left=left / w, right=1 - right / w, hspace=hspace,
                        wspace=wspace)


def mark_worst(ax, marks, axis="t", factor=1.0):
    """The worst sample of each record on this signal: a cross for a failure, a dot for a pass."""
    places: dict = {}
    for r, w in marks:
        x = w.get(axis)
        if x is None or r["value"] is None:
            continue
        y = w["signal_value"] / UNITS[r["unit"]] * factor
        places.setdefault((round(x, 6), round(y, 9)), []).append(r)
    lo, hi = ax.get_ylim()
    for (x, y), rs in places.items():
        fail = [r for r in rs if not r["passed"]]
        shown = min(max(y, lo), hi)  # a peak beyond a clipped axis sits at its edge
        ax.plot([x], [shown], ("x" if shown == y else "^" if y > hi else "v") if fail else ".",
                color=_WORST if fail else "k", ms=9 if fail else 6, mew=2, zorder=5, clip_on=False)
        if fail:
            text = "\n".join(f"{r['criterion']} {r['value']:.3g}{unit_suffix(r['unit'])}" for r in fail)
            ax.annotate(text, (x, shown), textcoords="offset points", xytext=(6, -10 if shown >= hi else 4),
                        fontsize=6.5, color=_WORST, annotation_clip=False)


def legend(ax, loc="upper left"):
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    if unique:
        ax.legend(unique.values(), unique.keys(), fontsize=6.5, loc=loc, framealpha=0.85)


# --- the figures --------------------------------------------------------------

def errors_along_path(g: Group):
    """e_lat and e_vert against progress s, at the scale of the errors."""
    fig, axes = subplots(2, 1, figsize=(12, 6.4), sharex=True, reuse=True)
    grid = np.linspace(0.0, g.path.gate, 2500)
    seg = np.asarray(g.path.segment(grid)).astype(int)
    fp = g.failure_progress()
    failed = grid >= fp if fp is not None else np.zeros(grid.size, dtype=bool)
    for ax, (name, unit) in zip(axes, (("e_lat", "m"), ("e_vert", "m"))):
        shade_segments(ax, grid, seg)
        mark_events(ax, fp, g.shear_zone())
        xs = [v.signals["s"] for v in g.views]
        ys = [v.signals[name] for v in g.views]
        drawn = band_or_lines(ax, xs, ys, g.worst, grid=grid, label=f"bold: {g.label}")
        draw_limits(ax, g.limits(name), grid, seg, failed)
        robust_ylim(ax, drawn, g.limits(name))
        mark_end(ax, g, xs[g.worst], ys[g.worst])
        mark_worst(ax, g.marks(name), axis="s")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("progress along the path s [m]")
    axes[-1].set_xlim(0, g.path.gate * 1.01)
    figure_legend(fig, axes)
    title(fig, f"{g.scenario}: tracking errors along the path (crosses: each failing criterion's worst sample)",
                 fontsize=10)
    adjust(fig)
    return fig


def mark_end(ax, g: Group, x, y):
    """A square where the bold aircraft's flight ended early, if it did."""
    v = g.worst_view
    if v.reason in ("finished", "time limit") or not len(x):
        return
    lo, hi = ax.get_ylim()
    ax.plot([x[-1]], [min(max(y[-1], lo), hi)], "s", color="k", ms=6, zorder=6, clip_on=False,
            label=f"flight ended at t = {v.end_t:.1f} s: {v.reason.split(' at t')[0]}")


def ground_track(g: Group):
    """The ground track and the altitude profile against the reference."""
    path = g.path
    fig, axes = subplots(1, 2, figsize=(12, 4.5), reuse=True)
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
    for k, (v, i) in enumerate(zip(g.views, g.idx)):
        bold = k == g.worst
        if not bold and len(g.idx) > BAND and k % max(1, len(g.idx) // 30):
            continue  # a large group: every aircraft would be one smear; 30 of them and the worst
        x, y, h, sv = thin(g.rec.channel("x", i), g.rec.channel("y", i), -g.rec.channel("z", i), v.signals["s"],
                           points=POINTS if bold else 300)
        style = dict(lw=2.0, color=_WORST if len(g.idx) > 1 else "C0") if bold else dict(lw=0.7, alpha=0.5)
        axes[0].plot(y, x, label=f"worst: {g.label}" if bold else None, **style)
        axes[1].plot(sv, h, **style)
    fp = g.failure_progress()
    if fp is not None:
        fx, fy, _ = path.ground(np.array([fp]))
        axes[0].plot(fy, fx, "x", color="#6a1b9a", ms=10, mew=2, label="engine 1 fails")
    mark_events(axes[1], fp, g.shear_zone())
    axes[0].set_xlabel("east [m]")
    axes[0].set_ylabel("north [m]")
    axes[0].set_aspect("equal", adjustable="datalim")
    axes[1].set_xlabel("progress along the path s [m]")
    axes[1].set_ylabel("altitude [m]")
    for ax, loc in zip(axes, ("upper left", "upper right")):
        ax.grid(True, alpha=0.3)
        legend(ax, loc)
    title(fig, f"{g.scenario}: ground track and altitude (the errors are drawn to scale above)", fontsize=10)
    adjust(fig, top=0.5, wspace=0.2)
    return fig


def histories(g: Group, series=SERIES):
    """The scored signals against time, with their limits, segments and events."""
    rows = -(-len(series) // 2)
    fig, axes = subplots(rows, 2, figsize=(12, 2.3 * rows + 0.6), sharex=True, reuse=True)
    wv = g.worst_view
    on_path = wv.kind == FlightKind.PATH
    t_fail = None
    if on_path and wv.signals["failed"].any():
        t_fail = float(wv.t[np.argmax(wv.signals["failed"])])
    shear = None
    zone = g.shear_zone() if on_path else None
    if zone is not None:
        inside = (wv.signals["s"] >= zone[0]) & (wv.signals["s"] <= zone[1])
        if inside.any():
            shear = (float(wv.t[inside][0]), float(wv.t[inside][-1]))
    for ax, (name, unit) in zip(axes.ravel(), series):
        factor = UNITS[unit]
        if on_path:
            shade_segments(ax, wv.t, wv.signals["segment"], label=ax in axes[0])
        mark_events(ax, t_fail, shear)
        ys = [v.signals[name] for v in g.views]
        drawn = band_or_lines(ax, [v.t for v in g.views], ys, g.worst, label=f"bold: {g.label}", factor=factor)
        draw_limits(ax, g.limits(name), wv.t, wv.signals["segment"], wv.signals["failed"], factor)
        robust_ylim(ax, drawn, g.limits(name), factor)
        mark_end(ax, g, wv.t, ys[g.worst] * factor)
        mark_worst(ax, g.marks(name), axis="t", factor=factor)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(True, alpha=0.3)
    for ax in axes.ravel()[len(series):]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    if len(series) % 2:
        axes[-2, 1].tick_params(labelbottom=True)
        axes[-2, 1].set_xlabel("t [s]")
    figure_legend(fig, axes)
    title(fig, f"{g.scenario}: the scored signals against time, with their limits over their windows", fontsize=10)
    adjust(fig)
    return fig


def controls(g: Group):
    """Surface positions, and their rates between records (what the rate criteria score), against their limits."""
    fig, axes = subplots(5, 2, figsize=(12, 10), sharex=True, reuse=True)
    ts = [v.t for v in g.views]
    band = len(g.idx) > BAND
    for j, (a, name) in enumerate(zip(P.ACTUATORS, INCREMENTS)):
        pos = [g.rec.channel(f"{name}_pos", i) for i in g.idx]  # views of the records [rad]
        # The rates between records the rate criteria score (record_rates); a band's only at its columns.
        rate = [record_rates(p, t) if r == g.worst or not band else None for r, (p, t) in enumerate(zip(pos, ts))]
        band_or_lines(axes[j, 0], ts, pos, g.worst, label=f"bold: {g.label}", factor=DEG)
        robust_ylim(axes[j, 1], band_or_lines(axes[j, 1], ts, rate, g.worst, factor=DEG,
                                              at=lambda r, idx: record_rates(pos[r], ts[r], idx)))
        for lim in (a.min, a.max):
            axes[j, 0].axhline(lim * DEG, color="#d32f2f", ls="--", lw=0.8)
        for lim in (-a.rate, a.rate):
            axes[j, 1].axhline(lim * DEG, color="#d32f2f", ls="--", lw=0.8)
        axes[j, 0].set_ylabel(f"{name} [deg]")
        axes[j, 1].set_ylabel(f"{name} rate [deg/s]")
        for ax in axes[j]:
            ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    figure_legend(fig, axes)
    title(fig, f"{g.scenario}: surfaces and throttles (dashed: position and rate limits)", fontsize=10)
    adjust(fig)
    return fig


def step_response(g: Group):
    """A manoeuvre's response against its reference, with the marks its criteria read."""
    v = g.views[0]
    name = next(k for k in ("altitude_response", "airspeed_response", "lateral_response")
                if np.isfinite(v.signals[k]).any())
    label = {"altitude_response": "h - h0 [m]", "airspeed_response": "VA - 80 [m/s]",
             "lateral_response": "lateral displacement [m]"}[name]
    t, y, target = v.t, v.signals[name], v.extra["target"]
    fig, ax = subplots(figsize=(9, 3.6), reuse=True)
    ax.plot(t, y, label="response")
    ax.step([0, S.MANOEUVRE_STEP_TIME, t[-1]], [0, target, target], "k--", where="post", label="reference")
    ax.axhspan(0.95 * target, 1.05 * target, color="g", alpha=0.1, label="5 % band")
    marks = {r["criterion"].split(".")[-1]: r for r in g.records}
    limits = {c.id.split(".")[-1]: c for c in g.criteria}
    if "overshoot" in limits:
        c = limits["overshoot"]
        ax.axhline(target * (1 + c.limit / 100.0), color="#d32f2f", ls="--", lw=1,
                   label=f"overshoot limit {c.limit:g} %")
    # The rise is timed from the 10 % to the 90 % crossing, as metrics.rise_time times it.
    st, sy = normalised_step(Samples(t=t, signals={name: y}, completed=True, extra=v.extra), name)
    t10 = None if st is None else crossing(st, sy, 0.1)
    t90 = None if st is None else crossing(st, sy, 0.9)
    r = marks.get("rise")
    if t10 is not None and t90 is not None:
        ax.axvspan(t10, t90, color="b", alpha=0.08, lw=0,
                   label=f"rise 10 to 90 %: {t90 - t10:.1f} s" + (f" (limit {r['limit']:g} s)" if r else ""))
        if "rise" in limits:
            ax.axvline(t10 + limits["rise"].limit, color="b", ls="--", lw=0.8, alpha=0.6)
    r = marks.get("settling")
    if r is not None and r["value"] is not None:
        ax.axvline(S.MANOEUVRE_STEP_TIME + r["value"], color="g", ls=":",
                   label=f"settled {r['value']:.1f} s (limit {r['limit']:g} s)")
    if "settling" in limits:
        ax.axvline(S.MANOEUVRE_STEP_TIME + limits["settling"].limit, color="g", ls="--", lw=0.8, alpha=0.6)
    r = marks.get("overshoot")
    if r is not None and r["value"] is not None:
        ax.axhline(target * (1 + r["value"] / 100.0), color="m", ls=":", label=f"overshoot {r['value']:.1f} %")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(label)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    ax.set_title(f"{g.scenario}: the step response (dashed verticals: the rise and settling limits)", fontsize=10,
                 y=TITLE_Y)
    adjust(fig, top=0.45, right=2.9)
    return fig


def monte_carlo_distributions(mc: dict, columns: dict, criteria):
    """Each member criterion's empirical distribution over the population
    (scipy.stats.ecdf), its limit and the fraction that passed it: ``mc``
    is results.json's section, ``columns`` monte_carlo.npz's (every aircraft)."""
    from scipy.stats import ecdf

    by_id = {c.id: c for c in criteria}
    ids = [cid for cid in mc["criteria"] if cid in by_id]
    cols = 3
    rows = max(1, -(-len(ids) // cols))
    fig, axes = subplots(rows, cols, figsize=(12, 2.7 * rows + 0.8), squeeze=False)
    for ax, cid in zip(axes.ravel(), ids):
        c, e = by_id[cid], mc["criteria"][cid]
        vals = np.asarray(columns[f"value/{cid}"], dtype=float)
        vals = vals[np.isfinite(vals)]
        if vals.size:
            res = ecdf(vals).cdf
            # From 0 at the smallest value: a population that all shows one value is a jump from 0 to 1 there.
            ax.step(np.r_[res.quantiles[0], res.quantiles], np.r_[0.0, res.probabilities], where="post", color="C0",
                    lw=2.5 if res.quantiles.size == 1 else 1.5)
            if res.quantiles.size == 1:  # the jump may sit on the limit: say it, and give the panel a width
                v = float(res.quantiles[0])
                span = 0.5 * max(abs(v), abs(c.limit), 1.0)
                ax.set_xlim(v - span, v + span)
                ax.annotate(f"every aircraft: {value_text(v, c.limit)}", xy=(v, 0.5), xytext=(6, 0),
                            textcoords="offset points", fontsize=8, color="C0", va="center", bbox=_LABEL_BOX)
        ax.set_ylim(-0.03, 1.05)
        ax.axvline(c.limit, color="#d32f2f", ls="--", lw=1.2, label=f"limit {'>=' if c.bound == 'lower' else '<='} "
                                                                      f"{c.limit:g}")
        frac = e["fraction"]
        miss = f", {e['no_value']} no value" if e.get("no_value") else ""
        ax.set_title(f"{cid}\npassed {e['passed']}/{e['N']} ({0 if frac is None else frac:.1%}){miss}",
                     fontsize=8, color=_WORST if e["passed"] < e["N"] else "k", y=TITLE_Y)
        ax.set_xlabel(f"{c.signal} [{c.unit}]", fontsize=8)
        ax.set_ylabel("fraction of aircraft", fontsize=8)
        if vals.size and vals.max() > 20 * max(abs(c.limit), 1e-9) and vals.min() >= 0:
            ax.set_xscale("symlog", linthresh=max(abs(c.limit), 1e-6))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")  # clear of the curve, wherever it runs
    for ax in axes.ravel()[len(ids):]:
        ax.axis("off")
    pops = "; ".join(f"{pid}: {p['passed']}/{p['N']} passed, {p['confidence']:.0%} lower bound "
                     f"{p['lower_bound']:.4f} against {p['limit']:g}" for pid, p in mc["populations"].items())
    title(fig, f"Monte Carlo, N = {mc['N']}: {pops}", fontsize=9)
    adjust(fig, top=0.75, bottom=0.5, hspace=0.75, wspace=0.28)
    return fig


def margins_chart(stable: dict, records: list[dict]):
    """Stable and unstable grid points over the extra delay and over each
    loop group's gain factor, the measured margin shaded, the required
    margin drawn."""
    rec = {r["criterion"]: r for r in records}
    groups = ["delay", *S.LOOP_GROUPS]
    fig, axes = subplots(len(groups), 1, figsize=(10, 1.25 * len(groups) + 0.9))
    for ax, group in zip(axes, groups):
        pts = sorted((float(k.split()[1]), v) for k, v in stable.items() if k.split()[0] == group)
        xs = np.array([p[0] for p in pts])
        ok = np.array([p[1] for p in pts], dtype=bool)
        if group == "delay":
            measured = rec.get("margin.delay")
            lo, hi = 0.0, None if measured is None else measured["value"]
            req = [("margin.delay", measured)]
            ax.set_xlabel("extra delay [s]", fontsize=8)
        else:
            low, high = rec.get(f"margin.gain.{group}.low"), rec.get(f"margin.gain.{group}.high")
            lo, hi = (None if low is None else low["value"]), (None if high is None else high["value"])
            req = [(f"margin.gain.{group}.low", low), (f"margin.gain.{group}.high", high)]
            ax.set_xscale("log", base=2)
            ax.set_xticks(S.GAIN_GRID, [f"{k:g}" for k in S.GAIN_GRID])
        if lo is not None and hi is not None:
            ax.axvspan(lo, hi, color="#43a047", alpha=0.15, lw=0, label="measured stable range")
        ax.plot(xs[ok], np.zeros(ok.sum()), "o", color="#2e7d32", label="stable")
        ax.plot(xs[~ok], np.zeros((~ok).sum()), "x", color=_WORST, mew=2, ms=8, label="unstable")
        for cid, r in req:
            if r is None:
                continue
            color = "#2e7d32" if r["passed"] else _WORST
            ax.axvline(r["limit"], color=color, ls="--", lw=1.3,
                       label=f"required: {cid} {'>=' if r['bound'] == 'lower' else '<='} {r['limit']:g}"
                             + ("" if r["passed"] else " (FAIL)"))
        ax.set_yticks([])
        ax.set_ylabel(group, rotation=0, ha="right", va="center", fontsize=9)
        ax.grid(True, axis="x", alpha=0.3)
        ax.legend(fontsize=6.5, loc="center left", bbox_to_anchor=(1.01, 0.5))
    axes[-1].set_xlabel("gain factor on the loop group (log scale)", fontsize=8)
    title(fig, "Robustness margins: the stability boundary over delay and gain", fontsize=10)
    adjust(fig, top=0.5, bottom=0.5, left=1.0, right=2.8, hspace=0.9)
    return fig
