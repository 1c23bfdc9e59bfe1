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

import os
from pathlib import Path

import numpy as np

from rcam_bench.errors import RcamBenchError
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


def payload(results, data: dict) -> dict:
    """Everything the recording holds, as arrays and text: the reference
    path, each aircraft's decimated samples (angles in degrees), its events,
    the views and the criteria. Built where the run is; written by
    :func:`write_payload`, in this process or in a :class:`Recorder`."""
    ref = results.path
    s = np.linspace(0, ref.gate, 1500)
    px, py, _ = ref.ground(s)
    h, _ = ref.altitude(s)
    mc = results.monte_carlo or {}
    detailed = set()
    for pop in mc.get("populations", {}).values():
        detailed.update(pop.get("failed_aircraft", []))
    for entry in mc.get("criteria", {}).values():
        if entry.get("worst_aircraft"):
            detailed.add(entry["worst_aircraft"]["index"])
    aircraft, views = [], []
    for flight in results.flights:
        fr = flight.record
        if fr is None:
            continue
        every = max(1, round(0.1 / (fr.dt * fr.record_every)))
        counts: dict[str, int] = {}
        for i, spec in enumerate(flight.specs):
            j = counts[spec.scenario] = counts.get(spec.scenario, -1) + 1  # index within its scenario
            k = slice(None, None, every)  # decimated to about 10 Hz: the report has the full rate
            x, y, z = fr.channel("x", i)[k], fr.channel("y", i)[k], fr.channel("z", i)[k]
            one = {"base": f"{spec.scenario}/{j}", "t": fr.time(i)[k], "enu": np.stack((y, x, -z), axis=1)}
            aircraft.append(one)
            if spec.scenario == Scenario.MONTE_CARLO and spec.extra.get("mc_index") not in detailed:
                continue  # its 3D path only
            one["euler"] = tuple(fr.channel(name, i)[k] for name in ("phi", "theta", "psi"))
            one["series"] = {name: np.degrees(fr.channel(name, i)[k]) if name in _ANGLES else fr.channel(name, i)[k]
                             for name in _SERIES}
            one["events"] = [(e.t, f"{e.kind}: {e.detail}") for e in fr.events if e.aircraft == i]
            one["shear"] = f"windshear circulation {spec.shear:g} m^2/s on G1" if spec.shear > 0 else None
        views.append((f"/{flight.specs[0].scenario}/0/series", str(flight.name)))
    lines = [f"{r['criterion']} [{r['scenario']}]: {r['value']} {r['unit']} (limit {r['limit']}) "
             f"{'pass' if r['passed'] else 'FAIL'}" for r in data["records"]]
    return {"recording_id": data.get("created_utc"), "reference": np.stack((py, px, h), axis=1),
            "aircraft": aircraft, "views": views, "criteria": "\n".join(lines)}


def write_payload(p: dict, path: Path) -> Path:
    """recording.rrd from a :func:`payload`."""
    import rerun as rr
    import rerun.blueprint as rrb

    # rerun disables every stream made while RERUN is off (0, false), a file's too, and its calls then do
    # nothing: a user's RERUN=off had left the run without its recording, an error after the flight. The
    # recording is a file of the run, left out by --no-rerun; the setting is put back once the stream is made.
    before = os.environ.get("RERUN")
    os.environ["RERUN"] = "on"
    try:
        rec = rr.RecordingStream("rcam-bench", recording_id=p["recording_id"])
    finally:
        if before is None:
            os.environ.pop("RERUN", None)
        else:
            os.environ["RERUN"] = before
    rec.save(str(path))
    rec.log("reference", rr.LineStrips3D([p["reference"]], colors=[[120, 120, 120]]), static=True)
    for one in p["aircraft"]:
        base = one["base"]
        time = [rr.TimeColumn("time", duration=one["t"])]
        rec.log(f"{base}/path", rr.LineStrips3D([one["enu"]]), static=True)
        if "euler" not in one:
            continue
        rec.send_columns(f"{base}/aircraft", indexes=time,
                         columns=rr.Transform3D.columns(translation=one["enu"], quaternion=_quaternions(*one["euler"])))
        for name, values in one["series"].items():
            rec.send_columns(f"{base}/series/{name}", indexes=time, columns=rr.Scalars.columns(scalars=values))
        if one["events"]:
            rec.send_columns(f"{base}/events", indexes=[rr.TimeColumn("time", duration=[t for t, _ in one["events"]])],
                             columns=rr.TextLog.columns(text=[text for _, text in one["events"]]))
        if one["shear"]:
            rec.log(f"{base}/events/windshear", rr.TextLog(one["shear"]), static=True)
    rec.log("criteria", rr.TextDocument(p["criteria"]), static=True)
    rec.send_blueprint(rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(origin="/", name="flights"),
        rrb.Vertical(*(rrb.TimeSeriesView(origin=origin, name=name) for origin, name in p["views"]),
                     rrb.TextDocumentView(origin="/criteria", name="criteria")),
    )))
    rec.flush()
    rec.disconnect()  # the file closed, its footer written, before this returns
    return path


class RecordingError(RcamBenchError):
    """The recording could not be written (by rerun, here or in its own process)."""


def write_recording(results, data: dict, path: Path) -> Path:
    """recording.rrd of an evaluation, written in this process (rerun's own errors as a RecordingError)."""
    p = payload(results, data)
    try:
        return write_payload(p, path)
    except OSError:
        raise
    except Exception as exc:  # rerun's RuntimeError ("Failed to create file: ...")
        raise _failed(f"{type(exc).__name__}: {exc}") from None


def _failed(what: str) -> RecordingError:
    return RecordingError(f"the recording could not be written ({what}); --no-rerun leaves it out")


class Recorder:
    """The recording's writer, a process of its own (``python -m rcam_bench.report.recording``).

    Started before the flight, it imports rerun (most of a short run's
    recording time) on the other core while the run flies; :meth:`send`
    hands it the :func:`payload` once the run is scored, and :meth:`wait`
    waits for recording.rrd. The terminal's Ctrl-C does not reach it (the
    run decides, and :meth:`close` kills it); it dies with the thread that
    started it (PR_SET_PDEATHSIG), and is never taken for a controller's
    leftover (:func:`rcam_bench.plugins.sandbox.own_process`)."""

    def __init__(self):
        import os
        import subprocess
        import sys
        import tempfile

        from rcam_bench.plugins.sandbox import own_process

        self._err = tempfile.TemporaryFile()
        # In a process group of its own, so that the terminal's Ctrl-C (sent to the foreground group) is
        # the run's alone to act on; -P: the working folder is not put on its path (a rerun.py or
        # numpy.py there is not what it imports).
        self._proc = subprocess.Popen([sys.executable, "-P", "-m", __name__, str(os.getpid())],
                                      stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._err,
                                      process_group=0)
        own_process(self._proc.pid)
        self._path: Path | None = None

    @property
    def pid(self) -> int:
        return self._proc.pid

    def send(self, p: dict, path: Path) -> None:
        """Hand over what to write, and where (returns once the process has read it)."""
        import pickle

        self._path = Path(path)
        try:
            pickle.dump((str(path), p), self._proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self._proc.stdin.close()
        except BrokenPipeError:
            pass  # it has ended: wait() says why

    def wait(self) -> Path:
        """The recording once it is written; an OSError, or a RecordingError, saying why it is not."""
        import json

        code = self._proc.wait()
        if code == 0 and self._path is not None:
            return self._path
        self._err.seek(0)
        said = self._err.read().decode(errors="replace").strip().splitlines()
        try:
            why = json.loads(said[-1]) if said else {}
        except ValueError:
            why = None
        if not isinstance(why, dict):  # not its own one line (a crash before it could say one)
            why = {"error": said[-1][:200]}
        if "oserror" in why:
            raise OSError(*why["oserror"])
        raise _failed(why.get("error") or (f"its process ended by signal {-code}" if code < 0
                                           else f"its process ended with exit code {code}"))

    def close(self) -> None:
        """End the process if it still runs (a run that failed or was interrupted), and reap it."""
        from rcam_bench.plugins.sandbox import own_process

        if self._proc.poll() is None:
            self._proc.kill()
        self._proc.wait()
        for f in (self._proc.stdin, self._err):
            try:
                f.close()
            except OSError:
                pass
        own_process(self._proc.pid, mine=False)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def _main(argv: list[str]) -> int:
    """The :class:`Recorder`'s process: rerun imported at once, then one payload from stdin written."""
    import json
    import pickle
    import signal
    import sys

    from rcam_bench.plugins.sandbox import die_with_scorer

    die_with_scorer(int(argv[0]))
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C is the run's to act on
    # Now, while the run flies: rerun (0.6 s) and scipy's rotations for the attitudes (0.2-0.3 s) are
    # nearly all of a short run's recording.
    import rerun  # noqa: F401
    import rerun.blueprint  # noqa: F401
    import scipy.spatial.transform  # noqa: F401

    try:
        path, p = pickle.load(sys.stdin.buffer)
    except EOFError:  # the run ended without a recording
        return 0
    try:
        write_payload(p, Path(path))
    except OSError as exc:
        sys.stderr.write(json.dumps({"oserror": [exc.errno, exc.strerror, exc.filename]}) + "\n")
        return 1
    except Exception as exc:  # noqa: BLE001 - said in one line to the run, which fails with it
        sys.stderr.write(json.dumps({"error": f"{type(exc).__name__}: {exc}"}) + "\n")
        return 1
    return 0


if __name__ == "__main__":
    import os
    import sys

    code = _main(sys.argv[1:])
    sys.stderr.flush()
    os._exit(code)  # the file is closed: the interpreter's and rerun's teardown took 0.15-0.2 s
