"""Figures of the open-loop analysis, drawn from its data (degrees at this edge)."""

from __future__ import annotations

import contextlib
import json
import threading

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure, SubplotParams
from matplotlib.ticker import NullLocator

DEG = 180.0 / np.pi


_SPARE = threading.local()
"""``figures``: this thread's figures kept for the next figure of the same layout, inside
:func:`reusing` (a thread of its own never shares one)."""


def subplots(nrows=1, ncols=1, *, figsize, reuse: bool = False, **kwargs):
    """A figure and its axes drawn outside pyplot: no global backend set, no
    figure manager to close; a user's own matplotlib state is untouched.

    With ``reuse``, inside :func:`reusing`, the last figure of the same
    layout is handed back emptied (:func:`_empty`) instead of a new one:
    building the axes and their ticks is a third of a report figure's
    drawing, and a report draws each layout once per scenario. A recycled
    figure draws the same PNG as a new one (tests/report). The figure must
    be drawn before the next one of its layout is asked for."""
    key = (nrows, ncols, tuple(figsize), repr(sorted(kwargs.items())))
    spare = getattr(_SPARE, "figures", None) if reuse else None
    if spare is not None and key in spare:
        fig, axes = spare[key]
        _empty(fig)
        return fig, axes
    fig = Figure(figsize=figsize)
    axes = fig.subplots(nrows, ncols, **kwargs)
    for ax in np.atleast_1d(axes).flat:
        # At most 6 ticks an axis: matplotlib builds every tick as several artists, and
        # ticks are most of a figure's drawing time.
        ax.locator_params(nbins=5)
    if spare is not None:
        spare[key] = fig, axes
    return fig, axes


@contextlib.contextmanager
def reusing():
    """Within it, figures asked for with ``reuse`` are recycled by layout (:func:`subplots`)."""
    outer = getattr(_SPARE, "figures", None)
    _SPARE.figures = {} if outer is None else outer
    try:
        yield
    finally:
        _SPARE.figures = outer


def _empty(fig) -> None:
    """Back to the state :func:`subplots` builds: the data, texts, legends,
    titles, labels, limits, colour cycle, dpi and margins go back; the axes,
    their ticks and the settings a figure function applies the same way
    every time (grid, shared axes, tick visibility, aspect) stay."""
    for ax in fig.axes:
        for artist in (*ax.lines, *ax.patches, *ax.collections, *ax.texts, *ax.images, *ax.tables, *ax.artists):
            artist.remove()
        if ax.legend_ is not None:
            ax.legend_.remove()
        for loc in ("left", "center", "right"):
            ax.set_title("", loc=loc)
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.set_prop_cycle(None)  # the colours start again at C0
        ax.relim()
        # A new axes' limits (for a panel left without data), each set alone: on shared axes a
        # set_xlim that emits sets the siblings too and turns their autoscaling off.
        ax.set_xlim(0.0, 1.0, emit=False)
        ax.set_ylim(0.0, 1.0, emit=False)
        ax.autoscale(True)
    for legend in list(fig.legends):
        legend.remove()
    fig.suptitle("")
    # A new figure's dpi and margins (png_base64 and the figure function changed them): a limit drawn
    # across the axes (axhline) gets its data limits through the display transform of the moment.
    fig.set_dpi(matplotlib.rcParams["figure.dpi"])
    new = SubplotParams()
    fig.subplots_adjust(left=new.left, bottom=new.bottom, right=new.right, top=new.top, wspace=new.wspace,
                        hspace=new.hspace)


def cmap(name):
    return matplotlib.colormaps[name]


def _legend_below(ax, ncol=2):
    """A legend under its axes, off the curves."""
    ax.legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=ncol, frameon=False)


def _against_airspeed(axes, ncol):
    """Airspeed on x, a grid, and each panel's legend below it."""
    for ax in axes:
        ax.set_xlabel("VA [m/s]")
        ax.grid(True, alpha=0.3)
        _legend_below(ax, ncol=ncol)


def _arr(v):
    return np.array([np.nan if x is None else x for x in v], dtype=float)


def trim_curves(d):
    tc = d["trim_curves"]
    va = np.array(tc["VA"])
    fig, axes = subplots(2, 2, figsize=(11, 7), sharex=True)
    for col, key in enumerate(("by_mass", "by_xcg")):
        for label, c in tc[key].items():
            axes[0, col].plot(va, _arr(c["dT"]) * DEG, label=label)
            axes[1, col].plot(va, _arr(c["TH"]) * DEG, label=label)
        axes[0, col].set_title("mass (cg 0.23 c)" if key == "by_mass" else "cg (120 t)")
        axes[0, col].set_ylabel("tailplane dT [deg]")
        axes[1, col].set_ylabel("throttle per engine [deg]")
        axes[1, col].set_xlabel("VA [m/s]")
        for ax in axes[:, col]:
            ax.grid(True, alpha=0.3)
        _legend_below(axes[1, col], ncol=3)
    fig.suptitle("Level trim against airspeed")
    fig.tight_layout()
    return fig


_MODE_MARKERS = {"short period": "o", "phugoid": "s", "dutch roll": "D", "roll": "^", "spiral": "v",
                 "heading": "P"}


def pole_map(d):
    """The modes of every case: one colour per case (a qualitative map of
    distinct colours), one marker per mode, named; the whole plane and,
    beside it, the slow modes near the origin. Legends sit outside."""
    cases = d["modes"]
    colors = cmap("tab20")(np.linspace(0, 1, 20))[: max(len(cases), 1)] if len(cases) <= 20 else \
        cmap("turbo")(np.linspace(0, 1, len(cases)))
    fig, axes = subplots(1, 2, figsize=(13, 5.2), gridspec_kw={"width_ratios": (1.3, 1)})
    slow = 0.0
    for color, case in zip(colors, cases):
        for m in case["modes"]:
            marker = _MODE_MARKERS.get(m["name"], "x")
            for ax in axes:
                ax.plot([m["real"]] * 2, [m["imag"], -m["imag"]], marker, color=color, ms=6, ls="none",
                        mec="k", mew=0.4, alpha=0.9)
            if m["name"] in ("phugoid", "spiral", "heading"):
                slow = max(slow, abs(m["real"]), abs(m["imag"]))
    nominal = cases[0] if cases else {"modes": []}
    for m in nominal["modes"]:
        if m["imag"] >= 0:
            axes[0].annotate(m["name"], (m["real"], m["imag"]), textcoords="offset points", xytext=(6, 6), fontsize=8)
            if abs(m["real"]) <= 1.3 * slow and abs(m["imag"]) <= 1.3 * slow:
                axes[1].annotate(m["name"], (m["real"], m["imag"]), textcoords="offset points", xytext=(6, 6),
                                 fontsize=8)
    lim = 1.3 * max(slow, 1e-3)
    axes[1].set_xlim(-lim, 0.35 * lim)
    axes[1].set_ylim(-lim, lim)
    axes[1].set_title("near the origin: the slow modes", fontsize=9)
    axes[0].set_title("all modes (mirrored below the axis)", fontsize=9)
    for ax in axes:
        ax.axvline(0, color="k", lw=0.8)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xlabel("real [1/s]")
        ax.set_ylabel("imaginary [rad/s]")
        ax.grid(True, alpha=0.3)
    from matplotlib.lines import Line2D

    case_handles = [Line2D([], [], color=c, marker="o" if case["modes"] else "", ls="none", mec="k", mew=0.4,
                           label=case["case"] + ("" if case["modes"] else ": no equilibrium"))
                    for c, case in zip(colors, cases)]
    mode_handles = [Line2D([], [], color="0.5", marker=mk, ls="none", mec="k", mew=0.4, label=name)
                    for name, mk in _MODE_MARKERS.items()]
    first = fig.legend(handles=case_handles, loc="upper left", bbox_to_anchor=(0.805, 0.93), fontsize=7.5,
                       title="case", title_fontsize=8, frameon=False)
    fig.add_artist(first)
    fig.legend(handles=mode_handles, loc="lower left", bbox_to_anchor=(0.805, 0.05), fontsize=7.5, title="mode",
               title_fontsize=8, frameon=False)
    fig.suptitle("Poles across the envelope")
    fig.subplots_adjust(left=0.06, right=0.8, wspace=0.22, top=0.88, bottom=0.1)
    return fig


def _minor_grid(ax, at):
    """The minor gridlines of a log x axis at ``at``, one collection (its 40
    minor ticks a panel were a third of the figure's 4 s, 28 panels)."""
    ax.xaxis.set_minor_locator(NullLocator())
    ax.vlines(at, 0.0, 1.0, transform=ax.get_xaxis_transform(), colors=matplotlib.rcParams["grid.color"],
              linewidths=matplotlib.rcParams["grid.linewidth"], alpha=0.3)


def bode(d):
    """Magnitude over phase of each input-output pair, two pairs a row,
    large enough to read, with frequency ticks on every panel."""
    fr = d["frequency_responses"]
    w = np.array(fr["omega"])
    pairs = fr["pairs"]
    cols = 2
    rows = int(np.ceil(len(pairs) / cols))
    decades = 10.0 ** np.arange(np.floor(np.log10(w[0])), np.ceil(np.log10(w[-1])))
    minor = (decades[:, None] * np.arange(2, 10)).ravel()
    minor = minor[(minor > w[0]) & (minor < w[-1])]
    fig = Figure(figsize=(13, 4.4 * rows + 0.6))
    outer = fig.add_gridspec(rows, cols, hspace=0.42, wspace=0.2, left=0.07, right=0.98,
                             top=1 - 0.6 / fig.get_figheight(), bottom=0.45 / fig.get_figheight())
    for k, p in enumerate(pairs):
        inner = outer[k // cols, k % cols].subgridspec(2, 1, hspace=0.32)
        mag, ph = fig.add_subplot(inner[0]), fig.add_subplot(inner[1])
        mag.semilogx(w, _arr(p["mag_db"]), color="C0")
        mag.set_title(f"{p['input']} -> {p['output']}", fontsize=10)
        mag.set_ylabel("magnitude [dB]", fontsize=8)
        ph.semilogx(w, _arr(p["phase_deg"]), color="C1")
        ph.set_ylabel("phase [deg]", fontsize=8)
        ph.set_xlabel("omega [rad/s]", fontsize=8)
        for ax in (mag, ph):
            ax.grid(True, alpha=0.3)
            ax.set_xlim(w[0], w[-1])
            ax.tick_params(labelsize=8)
            _minor_grid(ax, minor)
    fig.suptitle("Frequency responses (SI units, rad)", y=1 - 0.15 / fig.get_figheight())
    return fig


def performance(d):
    p = d["performance"]
    fig, axes = subplots(1, 3, figsize=(14, 5.6))
    for q in d["performance_by_mass"]:
        va = np.array(q["VA"])
        label = f"{q['mass'] / 1000:.0f} t"
        axes[0].plot(va, _arr(q["thrust_required"]) / 1000, label=f"thrust required, {label}")
        axes[0].axvline(q["stall_speed"], color="k", ls=":", lw=0.8)
        axes[1].plot(va, _arr(q["power_required"]) / 1e6, label=f"power required, {label}")
        axes[2].plot(va, _arr(q["gamma_max"]) * DEG, label=f"max gamma, {label}")
        axes[2].plot(va, _arr(q["gamma_min"]) * DEG, "--", label=f"min gamma, {label}")
    va = np.array(p["VA"])
    axes[0].axhline(p["thrust_available"] / 1000, color="r", label="full thrust")
    axes[0].set_ylabel("[kN] (dotted: stall speeds)")
    axes[1].plot(va, _arr(p["power_available"]) / 1e6, "r", label="power available")
    axes[1].set_ylabel("[MW]")
    axes[2].set_ylabel("gamma [deg] (full thrust / idle)")
    _against_airspeed(axes, ncol=1)
    fig.suptitle("Steady-flight performance, three masses")
    fig.tight_layout()
    return fig


def turning(d):
    t = d["turning"]
    va = np.array(t["VA"])
    fig, axes = subplots(1, 2, figsize=(11, 4.6))
    axes[0].plot(va, _arr(t["radius_nz_limited"]), "--", label="nz 1.15")
    axes[0].plot(va, _arr(t["radius_lift_limited"]), "--", label="CLmax 2.75")
    axes[0].plot(va, _arr(t["min_radius"]), "k", label="minimum radius")
    axes[0].axvline(t["crossing_speed"], color="k", ls=":")
    axes[0].set_ylim(0, 4000)
    axes[0].set_ylabel("radius [m]")
    axes[1].plot(va, _arr(t["max_turn_rate"]) * DEG, "k")
    axes[1].axhline(3.0, color="g", ls="--", label="rate one")
    axes[1].set_ylabel("max turn rate [deg/s]")
    _against_airspeed(axes, ncol=3)
    fig.suptitle("Turning performance")
    fig.tight_layout()
    return fig


def windshear(d):
    w = d["windshear"]
    h = np.array(w["altitude"])
    fig, axes = subplots(1, 2, figsize=(11, 5))
    for c in w["cases"]:
        axes[0].plot(h, _arr(c["along_track"]), label=f"{c['scenario']} along track (+ tail)")
        axes[0].plot(h, _arr(c["down"]), "--", label=f"{c['scenario']} down")
        axes[1].plot(h, _arr(c["f_factor"]), label=c["scenario"])
    for ax in axes:
        ax.invert_xaxis()
        ax.set_xlabel("altitude on the glide path [m]")
        ax.grid(True, alpha=0.3)
        _legend_below(ax, ncol=2)
    axes[0].set_ylabel("wind [m/s]")
    axes[1].set_ylabel("F-factor [-]")
    fig.suptitle("Windshear along G1 (still-air pass at 80 m/s)")
    fig.tight_layout()
    return fig


def backside(d):
    b = d["backside"]
    fig, ax = subplots(figsize=(7, 4))
    ax.plot(b["VA"], _arr(b["zero"]), "o-")
    ax.axhline(0, color="k", lw=0.8)
    if b["crossing_speed"]:
        ax.axvline(b["crossing_speed"], color="r", ls=":", label=f"crosses at {b['crossing_speed']:.1f} m/s")
        ax.legend()
    ax.set_xlabel("VA [m/s]")
    ax.set_ylabel("slow zero of gamma/dT [1/s]")
    ax.grid(True, alpha=0.3)
    ax.set_title("Back side of the power curve")
    fig.tight_layout()
    return fig


FIGURES = {"trim_curves": trim_curves, "modes": pole_map, "frequency_responses": bode,
           "performance": performance, "turning": turning, "windshear": windshear, "backside": backside}


ALSO_READS = {"performance": ("performance_by_mass",)}
"""Each figure of :data:`FIGURES` draws the section of its name, and these figures the sections listed too."""


def images(d, drawn: dict | None = None) -> dict[str, str]:
    """Every figure of an analysis (:data:`FIGURES`), drawn from its data, as base64 PNGs.

    ``drawn`` keeps the figures drawn so far by the data they draw: a figure
    whose sections another analysis shares (the performance at another
    airspeed) is that figure, not drawn again."""
    drawn = {} if drawn is None else drawn
    out = {}
    for name, figure in FIGURES.items():
        key = (name, json.dumps([d[section] for section in (name, *ALSO_READS.get(name, ()))], sort_keys=True))
        if key not in drawn:
            drawn[key] = png_base64(figure(d))
        out[name] = drawn[key]
    return out


_UNHINTED = threading.Lock()
"""Held while a figure draws unhinted: the setting is one of matplotlib's process-wide rcParams, set and
put back around the draw, so two threads drawing at once would put back each other's."""


def png_base64(fig, dpi: float = 90) -> str:
    """The figure as a base64 PNG of at most 256 colours (Pillow's fast
    octree quantisation): a third of the bytes of a full-colour PNG, so a
    whole report with its 40 figures stays a few MB.

    Text is drawn without FreeType's hinting. matplotlib 3.11 hints with the
    font's own instructions by default, which makes a tick label's layout and
    rendering about 1.5 times as slow (400 labels: 1.0 s against 0.65 s);
    at these sizes unhinted text reads the same. The pixels go to Pillow
    without numpy's copy of the RGB view."""
    import base64
    import io

    from PIL import Image

    fig.set_dpi(dpi)
    canvas = FigureCanvasAgg(fig)
    with _UNHINTED, matplotlib.rc_context({"text.hinting": "no_hinting"}):
        canvas.draw()
    image = Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba(), "raw", "RGBA", 0, 1)
    buf = io.BytesIO()
    image.convert("RGB").quantize(colors=256, method=Image.Quantize.FASTOCTREE).save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode("ascii")
