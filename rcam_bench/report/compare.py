"""``rcam-bench compare``: a leaderboard of evaluations from their results.json.

Runs are ranked only against runs of the same evaluation: the same
evaluation version, criteria file (by sha256), scenarios and Monte-Carlo
campaign. Runs that did not complete are listed, with the reason, below
the ranking. Runs that tie share a rank; one run given twice is refused.
Each run keeps one colour in every figure and is named by its folder and
controller.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import matplotlib
import numpy as np

from rcam_bench.analysis.plots import cmap, png_base64, subplots
from rcam_bench.errors import RcamBenchError, digits_text, look_up, shown_path
from rcam_bench.evaluation.kinds import Scenario
from rcam_bench.report.figures import robust_ylim
from rcam_bench.report.html import _env

SMALLEST = 10
"""Margins per run in the margins chart: its smallest graded ones."""


def load_results(items) -> list[dict]:
    runs, seen = [], {}
    for item in items:
        p = Path(item)
        fix = "give evaluation folders or results.json files"
        p = p / "results.json" if look_up(p, "run", fix)[0] else p
        if not look_up(p, "run", fix)[1]:
            raise RcamBenchError(f"no results.json at {shown_path(p)!r}: {fix}")
        same = seen.setdefault(p.resolve(), item)
        if same is not item:  # it had been ranked against itself, #1 and #2
            raise RcamBenchError(f"{shown_path(same)!r} and {shown_path(item)!r} are the same run "
                                 f"({shown_path(p.resolve())}); give each run once")
        try:
            data = json.loads(p.read_text())
        except json.JSONDecodeError as exc:
            raise RcamBenchError(f"{str(p)!r} is not valid JSON: {exc}") from None
        except UnicodeDecodeError as exc:  # a binary file (a ValueError too: caught before the next)
            raise RcamBenchError(f"{str(p)!r} is not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset "
                                 f"{exc.start}): give evaluation folders or results.json files that rcam-bench "
                                 "wrote") from None
        except ValueError:  # an integer too long to read had been a traceback
            raise RcamBenchError(f"{str(p)!r} is not valid results JSON: it holds {digits_text()}; "
                                 "give evaluation folders or results.json files that rcam-bench wrote") from None
        except RecursionError:
            raise RcamBenchError(f"{str(p)!r} is not valid results JSON: it nests deeper than the parser "
                                 "goes") from None
        if not isinstance(data, dict) or not str(data.get("schema", "")).startswith("rcam-bench-results/"):
            schema = data.get("schema") if isinstance(data, dict) else None
            raise RcamBenchError(f"{str(p)!r} is not an rcam-bench results file (schema {schema!r})")
        problem = _schema_problem(data)
        if problem:
            raise RcamBenchError(f"{str(p)!r} does not match the results schema ({problem}): it was not written by "
                                 "rcam-bench or was changed since; re-run the evaluation")
        data["_source"] = str(p)
        ctl = data.get("controller") if isinstance(data.get("controller"), dict) else {}
        ctl.setdefault("name", ctl.get("spec") or "?")
        ctl.setdefault("version", None)
        data["controller"] = ctl
        for key, default in (("records", []), ("evaluation_version", None), ("criteria", {}), ("scenarios", []),
                             ("seeds", {}), ("monte_carlo", None), ("errors", [])):
            if key not in data or (default is not None and not isinstance(data[key], type(default))):
                data[key] = default  # a placeholder or a damaged file: listed as not complete
        if not isinstance(data.get("summary"), dict):
            data["summary"] = {}
        summary = data["summary"]
        summary.setdefault("worst_by_criterion", {})
        summary.setdefault("criteria_passed", 0)
        summary.setdefault("criteria_total", 0)
        summary.setdefault("smallest_margin", None)
        errors = data.get("errors") or []
        data["_complete"] = bool(summary.get("complete")) and not errors
        data["_status"] = ("complete" if data["_complete"] else
                           "did not complete: " + (errors[0].get("message", "") if errors else "no reason recorded"))
        hist = p.parent / "histories.npz"
        data["_histories"] = dict(np.load(hist)) if hist.is_file() and data["_complete"] else {}
        runs.append(data)
    if not runs:
        raise RcamBenchError("nothing to compare")
    _name_runs(runs)
    return runs


_PALETTE = tuple(matplotlib.colors.to_hex(cmap("tab10")(k)) for k in (0, 1, 2, 4, 5, 6, 7, 8, 9))
"""One colour per run: tab10 without its red, which means "fails" everywhere else."""


def _schema_problem(data: dict) -> str | None:
    """The first place where ``data`` breaks results.schema.json (jsonschema), or None."""
    import jsonschema

    schema = json.loads(resources.files("rcam_bench.evaluation").joinpath("results.schema.json").read_text())
    error = jsonschema.exceptions.best_match(jsonschema.Draft202012Validator(schema).iter_errors(data))
    if error is None:
        return None
    where = "/".join(str(k) for k in error.absolute_path) or "the top level"
    return f"at {where}: {error.message}"


def _name_runs(runs: list[dict]) -> None:
    """Each run's label (its folder and controller) and colour, unique within the comparison."""
    labels = []
    for r in runs:
        src = Path(r["_source"])
        folder = src.parent.name if src.name == "results.json" else src.stem
        labels.append(f"{folder} ({r['controller']['name']})")
    for k, r in enumerate(runs):
        label = labels[k]
        if labels.count(label) > 1:
            label = f"{label} #{labels[:k + 1].count(label)}"
        r["_label"] = label
        r["_color"] = _PALETTE[k % len(_PALETTE)]


def _evaluation_of(r: dict) -> dict:
    """What must match for two runs to be ranked against each other."""
    mc = r.get("monte_carlo") or {}
    seeds = r.get("seeds") or {}
    return {
        "evaluation version": r.get("evaluation_version"),
        "criteria file": (r.get("criteria") or {}).get("sha256"),
        "scenarios": sorted(r.get("scenarios") or []),
        "Monte-Carlo campaign": (mc.get("N"), seeds.get("monte_carlo")) if mc else None,
    }


_PLURAL = {"evaluation version": "evaluation versions", "criteria file": "criteria files",
           "scenarios": "scenario sets", "Monte-Carlo campaign": "Monte-Carlo campaigns (N, seed)"}


def differences(runs: list[dict]) -> list[str]:
    """Why these (complete) runs cannot be ranked against each other: one line per difference."""
    done = [r for r in runs if r["_complete"]]
    if len(done) < 2:
        return []
    first, base = done[0], _evaluation_of(done[0])
    out = []
    for r in done[1:]:
        mine = _evaluation_of(r)
        for key, value in mine.items():
            if value != base[key]:
                shown = {"criteria file": lambda run: f"{(run.get('criteria') or {}).get('source')} (sha256 "
                                                      f"{str((run.get('criteria') or {}).get('sha256'))[:12]})"}
                show = shown.get(key, lambda run, key=key: _evaluation_of(run)[key])
                out.append(f"cannot rank runs of different {_PLURAL[key]}: {first['_source']} has {show(first)}, "
                           f"{r['_source']} has {show(r)}")
    return out


def rank(runs: list[dict]) -> list[dict]:
    """Complete runs by criteria passed, then by their smallest graded margin
    (pass/fail-only criteria have none); then the runs that did not complete."""
    def key(r):
        s = r["summary"]
        sm = s["smallest_margin"]["margin"] if s.get("smallest_margin") else -np.inf
        return (not r["_complete"], -s["criteria_passed"], -sm)

    ranked = sorted(runs, key=key)
    for r in ranked:  # runs that tie share a rank (1, 1, 3): the order of the command line decides nothing
        r["_rank"] = 1 + sum(key(o) < key(r) for o in ranked) if r["_complete"] else None
    return ranked


def _graded(r: dict) -> list[tuple[str, float]]:
    """(criterion, margin) of a run's worst-scenario records that have a margin to rank by, smallest first."""
    graded = {x["criterion"]: x.get("graded", True) for x in r.get("records", [])}
    out = [(cid, w["margin"]) for cid, w in r["summary"]["worst_by_criterion"].items()
           if w.get("margin") is not None and graded.get(cid, True)]
    return sorted(out, key=lambda p: p[1])


def margins_figure(ranked: list[dict]):
    """Each run's smallest margins, sorted, one panel per run in its colour;
    margins beyond +-2 drawn at the edge with their value."""
    done = [r for r in ranked if r["_complete"]]
    if not done:
        return None
    fig, axes = subplots(len(done), 1, figsize=(10, 0.28 * SMALLEST * len(done) + 0.9), squeeze=False)
    for ax, r in zip(axes[:, 0], done):
        pts = _graded(r)[:SMALLEST]
        y = np.arange(len(pts))
        m = np.array([p[1] for p in pts])
        ax.barh(y, np.clip(m, -2, 2), color=[r["_color"] if v >= 0 else "#c62828" for v in m], height=0.7)
        for yi, v in zip(y, m):
            if abs(v) > 2:
                ax.text(np.sign(v) * 2, yi, f" {v:.3g} ", va="center", ha="right" if v > 0 else "left", fontsize=7,
                        color="w")
        ax.set_yticks(y, [p[0] for p in pts], fontsize=7)
        ax.invert_yaxis()
        ax.axvline(0, color="k", lw=0.8)
        ax.set_xlim(-2.05, 2.05)
        ax.set_title(f"{r['_label']}: its {len(pts)} smallest margins", fontsize=9, color=r["_color"], loc="left")
        ax.grid(True, axis="x", alpha=0.3)
    axes[-1, 0].set_xlabel("margin at the worst scenario (clipped to [-2, 2]; negative fails)")
    fig.subplots_adjust(left=0.28, right=0.97, top=1 - 0.35 / fig.get_figheight(),
                        bottom=0.55 / fig.get_figheight(), hspace=0.55)
    return fig


OVERLAYS = ((Scenario.NOMINAL, ("e_lat", "e_vert", "dVA")), (Scenario.CROSSWIND, ("e_lat", "e_vert", "dVA")),
            (Scenario.ALTITUDE_STEP, ("h", "dVA")), (Scenario.AIRSPEED_STEP, ("VA", "e_vert")),
            (Scenario.LATERAL_STEP, ("e_lat", "phi")))
_UNITS = {"e_lat": "m", "e_vert": "m", "dVA": "m/s", "h": "m", "VA": "m/s", "phi": "deg"}


def _channel(h, scen, ch):
    key = f"{scen}/0"
    if ch == "dVA":
        return h[f"{key}/VA"] - h[f"{key}/VA_ref"]
    if ch == "h":
        return -h[f"{key}/z"]
    if ch == "phi":
        return np.degrees(h[f"{key}/phi"])
    return h[f"{key}/{ch}"]


def overlay_figures(ranked: list[dict]) -> dict:
    """Key time histories of the runs overlaid, for the scenarios they share,
    each run in its colour, on a scale clipped to the bulk of the runs."""
    figs = {}
    for scen, channels in OVERLAYS:
        have = [r for r in ranked if f"{scen}/0/t" in r["_histories"]]
        if not have:
            continue
        fig, axes = subplots(1, len(channels), figsize=(4.2 * len(channels), 3.4), squeeze=False)
        for ax, ch in zip(axes[0], channels):
            ys = []
            for r in have:
                h = r["_histories"]
                y = _channel(h, scen, ch)
                ys.append(y)
                ax.plot(h[f"{scen}/0/t"], y, color=r["_color"], lw=1.2, label=r["_label"])
            robust_ylim(ax, ys)
            ax.set_title(f"{scen}: {ch}", fontsize=9)
            ax.set_xlabel("t [s]")
            ax.set_ylabel(f"{ch} [{_UNITS[ch]}]")
            ax.grid(True, alpha=0.3)
        fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="upper center", ncol=min(len(have), 3), fontsize=7.5,
                   frameon=False)
        fig.subplots_adjust(left=0.07, right=0.98, wspace=0.3, bottom=0.16,
                            top=1 - (0.35 + 0.18 * -(-len(have) // 3)) / 3.4)
        figs[scen] = png_base64(fig)
    return figs


def write_compare(runs, out_dir: Path, forced: list[str] | None = None):
    """compare.html; ``forced``: the differences shown (side by side, marked) instead of refused."""
    ranked = rank(runs)
    ids = list(dict.fromkeys(cid for r in ranked for cid in r["summary"]["worst_by_criterion"]))
    limits = {}
    for r in ranked:
        for rec in r["records"]:
            if rec["criterion"] not in limits and rec.get("limit") is not None:
                sense = ">=" if rec.get("bound") == "lower" else "<="
                limits[rec["criterion"]] = f"{sense} {rec['limit']:g} {rec.get('unit', '')}"
    out_dir.mkdir(parents=True, exist_ok=True)
    fig = margins_figure(ranked)
    html = _env().get_template("compare.html.j2").render(
        runs=ranked, ids=ids, limits=limits, image=None if fig is None else png_base64(fig),
        overlays=overlay_figures(ranked), forced=forced or [])
    path = out_dir / "compare.html"
    path.write_text(html, encoding="utf-8")
    return path, ranked
