"""Rendering reports with jinja2 templates shipped in the package."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import jinja2

from rcam_bench import __version__
from rcam_bench.analysis import Analysis, plots
from rcam_bench.evaluation.output import limit_text, margin_text, unit_suffix, value_text

DEG = 180.0 / math.pi


TEMPLATES = ("evaluation.html.j2", "compare.html.j2", "analysis.html.j2", "_analysis.html.j2")


@functools.cache
def _env() -> jinja2.Environment:
    """One environment per process; templates, once loaded, are never re-read
    from disk (``auto_reload=False``), so :func:`rcam_bench.report.preload`
    fixes them before an isolated controller runs."""
    env = jinja2.Environment(loader=jinja2.PackageLoader("rcam_bench.report", "templates"),
                             autoescape=jinja2.select_autoescape(["html", "j2"]), undefined=jinja2.StrictUndefined,
                             auto_reload=False)
    env.filters["deg"] = lambda v, p=2: "-" if v is None else f"{v * DEG + 0.0:.{p}f}".replace("-0.00", "0.00")
    env.filters["num"] = lambda v, p=3: "-" if v is None else f"{v:.{p}g}" if abs(v) < 1e-3 and v != 0 else \
        f"{v:.{p}f}"
    env.filters["value"] = value_text
    env.filters["unit"] = unit_suffix
    env.filters["limit"] = limit_text
    env.filters["margin"] = margin_text
    return env


def render_analysis(analysis: Analysis) -> str:
    """The analysis report as one self-contained HTML string."""
    data = analysis.to_dict()
    images = plots.images(data)
    return _env().get_template("analysis.html.j2").render(
        analyses=[{"d": data, "images": images, "prefix": "", "title": None}], version=__version__)


def write_analysis(analysis: Analysis, out_dir: Path) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "analysis.html"
    path.write_text(render_analysis(analysis), encoding="utf-8")
    return path
