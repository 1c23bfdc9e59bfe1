"""``rcam-bench compare``: a leaderboard of evaluations from their results.json."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rcam_bench.analysis.plots import png_base64  # noqa: E402
from rcam_bench.errors import RcamBenchError  # noqa: E402
from rcam_bench.report.html import _env  # noqa: E402


def load_results(items) -> list[dict]:
    runs = []
    for item in items:
        p = Path(item)
        p = p / "results.json" if p.is_dir() else p
        if not p.is_file():
            raise RcamBenchError(f"no results.json at {str(p)!r}: give evaluation folders or results.json files")
        try:
            data = json.loads(p.read_text())
        except json.JSONDecodeError as exc:
            raise RcamBenchError(f"{str(p)!r} is not valid JSON: {exc}") from None
        if not str(data.get("schema", "")).startswith("rcam-bench-results/"):
            raise RcamBenchError(f"{str(p)!r} is not an rcam-bench results file (schema {data.get('schema')!r})")
        data["_source"] = str(p)
        ctl = data.setdefault("controller", {}) or {}
        ctl.setdefault("name", ctl.get("spec", "?"))
        ctl.setdefault("version", None)
        data["controller"] = ctl
        errors = data.get("errors") or []
        data["_status"] = ("complete" if data.get("summary", {}).get("complete") else
                           "did not complete: " + (errors[0]["message"] if errors else "no reason recorded"))
        hist = p.parent / "histories.npz"
        data["_histories"] = dict(np.load(hist)) if hist.is_file() else {}
        runs.append(data)
    if not runs:
        raise RcamBenchError("nothing to compare")
    return runs


def comparable(runs: list[dict]) -> str | None:
    """Why these runs cannot be ranked against each other, or None: they must
    share the evaluation version and the criteria file (by its sha256)."""
    def criteria_of(r):
        c = r.get("criteria") or {}
        return c.get("sha256")

    first = runs[0]
    for r in runs[1:]:
        if r.get("evaluation_version") != first.get("evaluation_version"):
            return (f"cannot rank runs of different evaluation versions: {first['_source']} is "
                    f"{first.get('evaluation_version')}, {r['_source']} is {r.get('evaluation_version')}")
        a, b = criteria_of(first), criteria_of(r)
        if a and b and a != b:
            return (f"cannot rank runs of different criteria files: {first['_source']} used "
                    f"{(first.get('criteria') or {}).get('source')} (sha256 {a[:12]}), {r['_source']} used "
                    f"{(r.get('criteria') or {}).get('source')} (sha256 {b[:12]})")
    return None


def rank(runs: list[dict]) -> list[dict]:
    def key(r):
        s = r["summary"]
        sm = s["smallest_margin"]["margin"] if s.get("smallest_margin") else -np.inf
        return (-s["criteria_passed"], -sm)

    return sorted(runs, key=key)


def _margins_figure(ranked):
    ids = list(dict.fromkeys(cid for r in ranked for cid in r["summary"]["worst_by_criterion"]))
    fig, ax = plt.subplots(figsize=(12, max(4, 0.22 * len(ids))))
    y = np.arange(len(ids))
    h = 0.8 / max(len(ranked), 1)
    for k, r in enumerate(ranked):
        w = r["summary"]["worst_by_criterion"]
        m = [np.nan if w.get(c, {}).get("margin") is None else np.clip(w[c]["margin"], -2, 2) for c in ids]
        ax.barh(y + k * h, m, height=h, label=r["controller"].get("name", "?"))
    ax.axvline(0, color="k", lw=0.8)
    ax.set_yticks(y + 0.4 - h / 2, ids, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("worst-scenario margin (clipped to [-2, 2]; negative fails)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


OVERLAYS = (("nominal", ("e_lat", "e_vert", "dVA")), ("crosswind", ("e_lat", "e_vert", "dVA")),
            ("altitude-step", ("h", "dVA")), ("airspeed-step", ("VA", "e_vert")), ("lateral-step", ("e_lat", "phi")))


def _overlay_figures(ranked):
    """Key time histories of the runs overlaid, for the scenarios they share."""
    figs = {}
    for scen, channels in OVERLAYS:
        have = [r for r in ranked if f"{scen}/0/t" in r["_histories"]]
        if not have:
            continue
        fig, axes = plt.subplots(1, len(channels), figsize=(4.2 * len(channels), 3.2))
        for ax, ch in zip(np.atleast_1d(axes), channels):
            for r in have:
                h = r["_histories"]
                t = h[f"{scen}/0/t"]
                y = {"dVA": lambda: h[f"{scen}/0/VA"] - h[f"{scen}/0/VA_ref"], "h": lambda: -h[f"{scen}/0/z"],
                     "phi": lambda: np.degrees(h[f"{scen}/0/phi"])}.get(ch, lambda: h[f"{scen}/0/{ch}"])()
                ax.plot(t, y, label=r["controller"].get("name", "?"))
            ax.set_title(f"{scen}: {ch}", fontsize=9)
            ax.set_xlabel("t [s]")
            ax.grid(True, alpha=0.3)
        np.atleast_1d(axes)[0].legend(fontsize=7)
        fig.tight_layout()
        figs[scen] = png_base64(fig)
    return figs


def write_compare(runs, out_dir: Path):
    ranked = rank(runs)
    ids = list(dict.fromkeys(cid for r in ranked for cid in r["summary"]["worst_by_criterion"]))
    out_dir.mkdir(parents=True, exist_ok=True)
    html = _env().get_template("compare.html.j2").render(runs=ranked, ids=ids,
                                                        image=png_base64(_margins_figure(ranked)),
                                                        overlays=_overlay_figures(ranked))
    path = out_dir / "compare.html"
    path.write_text(html, encoding="utf-8")
    return path, ranked
