"""The rerun recording of an evaluation (recording.rrd).

One entity tree per scenario and aircraft, ``/<scenario>/<i>``:
``path`` (the flown 3D path, static) and ``/reference`` (the reference
path), ``aircraft`` (its position and attitude over time), ``series/...``
(the key channels and the controls), ``events`` (engine failure, windshear
zone, gate or end as text log entries) and ``/criteria`` (every record).
The 3D frame is east, north, up. Time series go in with columnar sends.

Of the Monte-Carlo population (300 aircraft by default, about 1 MB each in
full) only the aircraft that failed, and the worst aircraft of each
criterion, are recorded in full; every other one keeps its 3D path, so the
population still shows as a bundle of tracks (results.json has every
aircraft's values, and ``--monte-carlo-aircraft K`` re-flies any one).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rcam_bench.evaluation.kinds import Scenario

_SERIES = ("VA", "VA_ref", "e_lat", "e_vert", "phi", "beta", "alpha", "nz", "ny", "dA_pos", "dT_pos", "dR_pos",
           "TH1_pos", "TH2_pos")
_ANGLES = {"phi", "beta", "alpha", "dA_pos", "dT_pos", "dR_pos", "TH1_pos", "TH2_pos"}


def _quaternions(phi, theta, psi):
    """Body-to-ENU rotation as (x, y, z, w) quaternions, from Euler angles in NED."""
    from scipy.spatial.transform import Rotation

    ned_from_body = Rotation.from_euler("ZYX", np.stack((psi, theta, phi), axis=1))
    enu_from_ned = Rotation.from_matrix([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    return (enu_from_ned * ned_from_body).as_quat()


VIEWER_START = 2.0
"""Seconds a viewer must live to count as started (one that cannot open a window exits sooner)."""


def open_viewer(path: Path, wait: float = VIEWER_START) -> str | None:
    """Open the rerun viewer on a written recording, in its own session so
    that it outlives rcam-bench; None when it runs, else one line saying why
    no viewer could start and where the recording is. A viewer that fails
    is reaped here: no process is left behind."""
    import os
    import shutil
    import subprocess
    import sys
    import tempfile

    where = f"the recording is {path} (open it with `rerun {path}` where there is a display)"
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return f"note: no rerun viewer could start: there is no display (DISPLAY and WAYLAND_DISPLAY are unset); {where}"
    exe = shutil.which("rerun", path=os.pathsep.join((os.path.dirname(sys.executable), os.environ.get("PATH", ""))))
    if exe is None:
        return f"note: no rerun viewer could start: no `rerun` executable is installed; {where}"
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen([exe, str(path)], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                                start_new_session=True)
        try:
            code = proc.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            return None
        err.seek(0)
        lines = [ln.strip() for ln in err.read().decode(errors="replace").splitlines() if ln.strip()]
    last = next((ln for ln in reversed(lines) if "error" in ln.lower()), lines[-1] if lines else "")
    last = last if len(last) <= 120 else last.rsplit(": ", 1)[-1][:120]  # winit: "... X server"
    return f"note: no rerun viewer could start (it exited with {code}: {last or 'no message'}); {where}"


def write_recording(results, data: dict, path: Path) -> Path:
    import rerun as rr
    import rerun.blueprint as rrb

    rec = rr.RecordingStream("rcam-bench", recording_id=data.get("created_utc"))
    rec.save(str(path))
    ref = results.path
    s = np.linspace(0, ref.gate, 1500)
    px, py, _ = ref.ground(s)
    h, _ = ref.altitude(s)
    rec.log("reference", rr.LineStrips3D([np.stack((py, px, h), axis=1)], colors=[[120, 120, 120]]), static=True)
    views = []
    mc = results.monte_carlo or {}
    detailed = set()
    for pop in mc.get("populations", {}).values():
        detailed.update(pop.get("failed_aircraft", []))
    for entry in mc.get("criteria", {}).values():
        if entry.get("worst_aircraft"):
            detailed.add(entry["worst_aircraft"]["index"])
    for flight in results.flights:
        fr = flight.record
        if fr is None:
            continue
        every = max(1, round(0.1 / (fr.dt * fr.record_every)))
        counts: dict[str, int] = {}
        for i, spec in enumerate(flight.specs):
            j = counts[spec.scenario] = counts.get(spec.scenario, -1) + 1  # index within its scenario
            base = f"{spec.scenario}/{j}"
            k = slice(None, None, every)  # decimated to about 10 Hz: the report has the full rate
            t = fr.time(i)[k]
            x, y, z = fr.channel("x", i)[k], fr.channel("y", i)[k], fr.channel("z", i)[k]
            enu = np.stack((y, x, -z), axis=1)
            time = [rr.TimeColumn("time", duration=t)]
            rec.log(f"{base}/path", rr.LineStrips3D([enu]), static=True)
            if spec.scenario == Scenario.MONTE_CARLO and spec.extra.get("mc_index") not in detailed:
                continue
            quat = _quaternions(fr.channel("phi", i)[k], fr.channel("theta", i)[k], fr.channel("psi", i)[k])
            rec.send_columns(f"{base}/aircraft", indexes=time,
                             columns=rr.Transform3D.columns(translation=enu, quaternion=quat))
            for name in _SERIES:
                v = fr.channel(name, i)[k]
                rec.send_columns(f"{base}/series/{name}", indexes=time,
                                 columns=rr.Scalars.columns(scalars=np.degrees(v) if name in _ANGLES else v))
            events = [e for e in fr.events if e.aircraft == i]
            if events:
                rec.send_columns(f"{base}/events", indexes=[rr.TimeColumn("time", duration=[e.t for e in events])],
                                 columns=rr.TextLog.columns(text=[f"{e.kind}: {e.detail}" for e in events]))
            if spec.shear > 0:
                rec.log(f"{base}/events/windshear", rr.TextLog(f"windshear circulation {spec.shear:g} m^2/s on G1"),
                        static=True)
        views.append(rrb.TimeSeriesView(origin=f"/{flight.specs[0].scenario}/0/series", name=flight.name))
    lines = [f"{r['criterion']} [{r['scenario']}]: {r['value']} {r['unit']} (limit {r['limit']}) "
             f"{'pass' if r['passed'] else 'FAIL'}" for r in data["records"]]
    rec.log("criteria", rr.TextDocument("\n".join(lines)), static=True)
    rec.send_blueprint(rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(origin="/", name="flights"),
        rrb.Vertical(*views, rrb.TextDocumentView(origin="/criteria", name="criteria")),
    )))
    rec.flush()
    return path
