"""The report's figure pieces on synthetic data, where the right picture is known."""

from __future__ import annotations

import numpy as np
import pytest

from rcam_bench.analysis.plots import subplots
from rcam_bench.report import figures as F


@pytest.mark.parametrize("n", [5, 40])
def test_a_divergence_at_the_end_of_one_flight_clips_the_axis_to_the_bulk_and_says_so(n):
    """Lines (n <= BAND) or bands (n > BAND): one aircraft's last samples run
    away to 1 000; the axis keeps the others' +-1 in view and names the peak
    that it cut off (the peak is drawn: it is the worst aircraft's line)."""
    t = np.linspace(0.0, 100.0, 5001)
    ys = [np.sin(0.1 * t + k) for k in range(n)]
    ys[2] = ys[2].copy()
    ys[2][-20:] = 1000.0
    fig, ax = subplots(figsize=(6, 3))
    drawn = F.band_or_lines(ax, [t] * n, ys, worst=2)
    F.robust_ylim(ax, drawn)
    lo, hi = ax.get_ylim()
    assert -1.3 < lo < -0.9 and 0.9 < hi < 1.3
    texts = [a.get_text() for a in ax.texts]
    assert texts == ["axis clipped: max 1e+03"]
    if n > F.BAND:  # the bands' samples (at most BAND_POINTS + 1 a band, the last kept) and the worst line
        stack, worst = drawn
        assert stack.shape[0] == n and stack.shape[1] <= F.BAND_POINTS + 1 and worst is ys[2]
        assert np.array_equal(stack[:, -1], [y[-1] for y in ys])


@pytest.mark.parametrize("on_grid", [False, True])
def test_bands_of_aircraft_that_end_apart_are_the_percentiles_of_every_aircraft_at_the_drawn_samples(on_grid):
    """Bands over 30 aircraft of unequal lengths (on their own times, and
    interpolated on a progress grid): at every x drawn, the band holds what
    numpy's nanpercentile and nanmin/nanmax give over every aircraft's full
    samples there (NaN beyond each one's end)."""
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 300.0, 15001)
    ends = rng.integers(2000, t.size + 1, 30)
    ends[4] = t.size
    ys = [np.cumsum(rng.normal(size=e)) for e in ends]
    xs = [t[:e] for e in ends]
    grid = np.linspace(0.0, 300.0, 2500) if on_grid else None
    fig, ax = subplots(figsize=(6, 3))
    stack, worst = F.band_or_lines(ax, xs, ys, worst=3, grid=grid)
    full = np.full((30, (t if grid is None else grid).size), np.nan)
    for r, (x, y) in enumerate(zip(xs, ys)):
        if grid is None:
            full[r, : y.size] = y
        else:
            inside = grid <= x[-1]
            full[r, inside] = np.interp(grid[inside], x, y)
    minmax, pct = ax.collections[:2]
    drawn_x = np.unique(minmax.get_paths()[0].vertices[:, 0])
    cols = np.searchsorted(t if grid is None else grid, drawn_x)
    assert cols.size == stack.shape[1] <= F.BAND_POINTS + 1 and cols[-1] == full.shape[1] - 1
    np.testing.assert_array_equal(stack, full[:, cols])
    p5, p95 = np.nanpercentile(full[:, cols], [5, 95], axis=0)
    vertices = {tuple(v) for path in pct.get_paths() for v in path.vertices}
    assert all((x, a) in vertices and (x, b) in vertices for x, a, b in zip(drawn_x, p5, p95))
    lo, hi = np.nanmin(full[:, cols], axis=0), np.nanmax(full[:, cols], axis=0)
    vertices = {tuple(v) for path in minmax.get_paths() for v in path.vertices}
    assert all((x, a) in vertices and (x, b) in vertices for x, a, b in zip(drawn_x, lo, hi))
    assert worst is ys[3]


def test_a_band_read_at_its_columns_is_the_band_of_the_whole_series_in_the_unit_drawn():
    """The controls figure's rate band: 30 aircraft of unequal lengths, whose
    rates between records (the scorer's record_rates) are read only at the
    band's columns, in deg/s. The band is that of every aircraft's whole
    rate series; the other aircraft are never read whole (their entries are
    None); the bold line is the worst aircraft's whole series."""
    from rcam_bench.evaluation.evaluate import record_rates

    rng = np.random.default_rng(11)
    t = np.arange(15001) * 0.01
    ends = rng.integers(2000, t.size + 1, 30)
    pos = [np.cumsum(rng.normal(scale=1e-3, size=e)) for e in ends]
    whole = [record_rates(p, t[: p.size]) for p in pos]
    ys = [whole[r] if r == 5 else None for r in range(30)]
    fig, ax = subplots(figsize=(6, 3))
    read = []

    def at(r, idx):
        read.append(idx.size)
        return record_rates(pos[r], t[: pos[r].size], idx)

    stack, worst = F.band_or_lines(ax, [t[:e] for e in ends], ys, worst=5, factor=F.DEG, at=at)
    minmax = ax.collections[0]
    cols = np.searchsorted(t, np.unique(minmax.get_paths()[0].vertices[:, 0]))
    full = np.full((30, t.size), np.nan)
    for r, w in enumerate(whole):
        full[r, : w.size] = w * F.DEG
    np.testing.assert_array_equal(stack, full[:, cols])
    assert len(read) == 30 and max(read) == cols.size <= F.BAND_POINTS + 1
    np.testing.assert_array_equal(worst, whole[5] * F.DEG)
    np.testing.assert_array_equal(ax.lines[-1].get_ydata(), F.thin(t[: ends[5]], worst, points=3 * F.POINTS)[1])


def test_without_an_outlier_the_axis_is_left_to_matplotlib():
    t = np.linspace(0.0, 10.0, 1001)
    ys = [np.sin(t + k) * (1 + 0.1 * k) for k in range(20)]
    fig, ax = subplots(figsize=(6, 3))
    F.robust_ylim(ax, F.band_or_lines(ax, [t] * 20, ys, worst=0))
    assert ax.get_autoscaley_on() and not ax.texts


def _slow_pid():
    import os
    import time

    time.sleep(0.3)
    return os.getpid(), time.monotonic()


def test_the_recording_is_written_meanwhile_once_in_this_process_while_the_pool_draws():
    import os
    import time

    from rcam_bench.report import render

    calls = []
    out = render.render([_slow_pid] * 4, processes=2, meanwhile=lambda: calls.append((os.getpid(), time.monotonic())))
    assert len(calls) == 1 and calls[0][0] == os.getpid()
    assert {pid for pid, _ in out} - {os.getpid()}, "drawn by the pool"
    assert calls[0][1] < max(t for _, t in out), "called while the figures were still being drawn"
    calls.clear()
    out = render.render([_slow_pid] * 2, processes=1, meanwhile=lambda: calls.append((os.getpid(), time.monotonic())))
    assert len(calls) == 1 and calls[0][1] > max(t for _, t in out), "drawn here: after the figures"

    def fails():
        raise OSError("disk full")

    t0 = time.monotonic()
    with pytest.raises(OSError, match="disk full"):
        render.render([_slow_pid] * 40, processes=2, meanwhile=fails)
    assert time.monotonic() - t0 < 0.3 * 40 / 2, "the figures not yet started were cancelled"


def test_a_figure_is_the_same_png_whatever_the_user_s_text_hinting_and_leaves_it_as_it_was():
    """png_base64 draws its text unhinted inside an rc_context: the bytes do
    not depend on the caller's matplotlib settings (though hinting does change
    the pixels), the caller's setting is put back, and threads drawing at once
    neither change the bytes nor leave the setting changed."""
    from concurrent.futures import ThreadPoolExecutor

    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from rcam_bench.analysis.plots import png_base64

    def figure():
        fig, ax = subplots(figsize=(4, 2))
        ax.plot(np.linspace(0, 300, 50), np.sin(np.linspace(0, 9, 50)))
        ax.set_ylabel("e_lat [m]")
        ax.set_title("track.e_lat.turn |x| <= 20", fontsize=8)
        fig.set_dpi(90)
        return fig

    def pixels(hinting):
        canvas = FigureCanvasAgg(figure())
        with matplotlib.rc_context({"text.hinting": hinting}):
            canvas.draw()
        return bytes(canvas.buffer_rgba())

    assert pixels("force_autohint") != pixels("no_hinting")
    pngs = set()
    for hinting in ("force_autohint", "no_autohint", "default"):
        with matplotlib.rc_context({"text.hinting": hinting}):
            pngs.add(png_base64(figure()))
            assert matplotlib.rcParams["text.hinting"] == hinting
    assert len(pngs) == 1
    with matplotlib.rc_context({"text.hinting": "force_autohint"}):
        with ThreadPoolExecutor(4) as pool:
            drawn = set(pool.map(lambda _: png_base64(figure()), range(16)))
        assert matplotlib.rcParams["text.hinting"] == "force_autohint"
    assert drawn == pngs
