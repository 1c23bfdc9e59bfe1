"""Figures of the open-loop analysis, drawn from its data (degrees at this edge)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

DEG = 180.0 / np.pi


def _arr(v):
    return np.array([np.nan if x is None else x for x in v], dtype=float)


def trim_curves(d):
    tc = d["trim_curves"]
    va = np.array(tc["VA"])
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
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
            ax.legend(fontsize=8)
    fig.suptitle("Level trim against airspeed")
    fig.tight_layout()
    return fig


def pole_map(d):
    fig, ax = plt.subplots(figsize=(7, 5))
    for case in d["modes"]:
        re = [m["real"] for m in case["modes"]]
        im = [m["imag"] for m in case["modes"]]
        ax.plot(re + re, im + [-v for v in im], "o", ms=4, label=case["case"], alpha=0.7)
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("real [1/s]")
    ax.set_ylabel("imaginary [rad/s]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    ax.set_title("Poles across the envelope")
    fig.tight_layout()
    return fig


def bode(d):
    fr = d["frequency_responses"]
    w = np.array(fr["omega"])
    pairs = fr["pairs"]
    cols = 4
    rows = int(np.ceil(len(pairs) / cols))
    fig, axes = plt.subplots(2 * rows, cols, figsize=(14, 3.2 * rows), sharex=True)
    for k, p in enumerate(pairs):
        r, c = 2 * (k // cols), k % cols
        axes[r, c].semilogx(w, _arr(p["mag_db"]))
        axes[r, c].set_title(f"{p['input']} -> {p['output']}", fontsize=9)
        axes[r, c].set_ylabel("dB", fontsize=8)
        axes[r + 1, c].semilogx(w, _arr(p["phase_deg"]))
        axes[r + 1, c].set_ylabel("deg", fontsize=8)
        for ax in (axes[r, c], axes[r + 1, c]):
            ax.grid(True, which="both", alpha=0.3)
    for k in range(len(pairs), rows * cols):
        axes[2 * (k // cols), k % cols].axis("off")
        axes[2 * (k // cols) + 1, k % cols].axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("omega [rad/s]")
    fig.suptitle("Frequency responses (SI units, rad)")
    fig.tight_layout()
    return fig


def performance(d):
    p = d["performance"]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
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
    for ax in axes:
        ax.set_xlabel("VA [m/s]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Steady-flight performance, three masses")
    fig.tight_layout()
    return fig


def turning(d):
    t = d["turning"]
    va = np.array(t["VA"])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    axes[0].plot(va, _arr(t["radius_nz_limited"]), "--", label="nz 1.15")
    axes[0].plot(va, _arr(t["radius_lift_limited"]), "--", label="CLmax 2.75")
    axes[0].plot(va, _arr(t["min_radius"]), "k", label="minimum radius")
    axes[0].axvline(t["crossing_speed"], color="k", ls=":")
    axes[0].set_ylim(0, 4000)
    axes[0].set_ylabel("radius [m]")
    axes[1].plot(va, _arr(t["max_turn_rate"]) * DEG, "k")
    axes[1].axhline(3.0, color="g", ls="--", label="rate one")
    axes[1].set_ylabel("max turn rate [deg/s]")
    for ax in axes:
        ax.set_xlabel("VA [m/s]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Turning performance")
    fig.tight_layout()
    return fig


def windshear(d):
    w = d["windshear"]
    h = np.array(w["altitude"])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for c in w["cases"]:
        axes[0].plot(h, _arr(c["along_track"]), label=f"{c['scenario']} along track (+ tail)")
        axes[0].plot(h, _arr(c["down"]), "--", label=f"{c['scenario']} down")
        axes[1].plot(h, _arr(c["f_factor"]), label=c["scenario"])
    for ax in axes:
        ax.invert_xaxis()
        ax.set_xlabel("altitude on the glide path [m]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("wind [m/s]")
    axes[1].set_ylabel("F-factor [-]")
    fig.suptitle("Windshear along G1 (still-air pass at 80 m/s)")
    fig.tight_layout()
    return fig


def backside(d):
    b = d["backside"]
    fig, ax = plt.subplots(figsize=(7, 4))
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


def png_base64(fig) -> str:
    import base64
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")
