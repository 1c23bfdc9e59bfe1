"""The isolated controller process (started by :class:`~rcam_bench.plugins.runner.IsolatedRunner`).

It reads its start message, confines itself (:func:`rcam_bench.plugins.sandbox.confine`),
reports what was applied, and only then imports the plugin. Messages are
packets of a SOCK_SEQPACKET socket: JSON objects, except the two of every
step, ``S`` + t (float64) and ``K``. Arrays travel through one sealed memfd
that the scorer maps too. Nothing here is pickled.
"""

from __future__ import annotations

import json
import math
import mmap
import os
import signal
import socket
import struct
import sys
import traceback

MAX_PACKET = 1 << 20
STEP = b"S"
OK = b"K"
_T = struct.Struct("<d")


def _send(sock: socket.socket, obj: dict) -> None:
    data = json.dumps(obj, allow_nan=False).encode()
    if len(data) > MAX_PACKET - 1024:  # keep under the scorer's cap: cut the long text fields
        for key in ("detail", "message", "doc"):
            if isinstance(obj.get(key), str):
                obj[key] = obj[key][:20000]
        data = json.dumps(obj, allow_nan=False).encode()[: MAX_PACKET - 1024]
    sock.send(data)


def _error(sock, kind: str, message: str, detail: str, phase: str) -> None:
    _send(sock, {"kind": "error", "error": kind, "message": message, "detail": detail, "phase": phase})


def _claimed_time(ts):
    """A sample time as JSON can carry it (the loader's float, or what is no
    number as it is): JSON has no inf or nan, so a non-finite one travels as
    its name, and what is no number as ``{"repr": ...}``, for the scorer's message."""
    if isinstance(ts, float):
        return ts if math.isfinite(ts) else str(ts)
    try:
        text = repr(ts)
    except Exception:  # the plugin's own object: its repr may fail
        text = f"<a {type(ts).__name__}>"
    return {"repr": text[:80]}


def main(fd: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sock = socket.socket(fileno=fd)
    start = json.loads(sock.recv(MAX_PACKET))
    sys.path[:] = [p for p in start["sys_path"] if isinstance(p, str)]

    # Everything of rcam-bench the child needs is imported before the sandbox closes.
    import numpy as np

    from rcam_bench.controller import INCREMENTS, MEASUREMENTS, REFERENCES, Channels, ControllerInfo
    from rcam_bench.errors import ControllerError, InvalidControllerOutput, PluginLoadError
    from rcam_bench.flightplan import BatchPlan
    from rcam_bench.plugins.loader import _plugin_traceback, load_controller
    from rcam_bench.plugins.runner import validate_increments
    from rcam_bench.plugins.sandbox import Limits, confine

    applied = confine(Limits(**start["limits"]), start["private_dir"], start.get("scorer_pid"))
    os.chdir(start["private_dir"])
    _send(sock, {"kind": "confined", "confinement": applied})

    def hint(exc: BaseException) -> str:
        if isinstance(exc, PermissionError):
            return " (denied by the sandbox of --isolate)"
        if isinstance(exc, RuntimeError) and "new thread" in str(exc):
            return " (the sandbox limits the controller's threads and address space)"
        if isinstance(exc, MemoryError):
            return f" (the sandbox limits the controller's address space to {start['limits']['memory'] / 2**30:g} GiB)"
        return ""

    try:
        controller, identity = load_controller(start["spec"], start["params"])
    except (PluginLoadError, ControllerError) as exc:
        _error(sock, type(exc).__name__, str(exc), getattr(exc, "detail", ""), getattr(exc, "phase", "load"))
        return
    except BaseException as exc:  # anything else the import did
        _error(sock, "PluginLoadError", f"loading the controller failed: {type(exc).__name__}: {exc}{hint(exc)}",
               traceback.format_exc(), "load")
        return
    sample_time = identity.sample_time
    _send(sock, {"kind": "identity", "name": identity.name, "version": identity.version,
                 "qualname": identity.qualname, "doc": identity.doc,
                 "sample_time": _claimed_time(sample_time)})

    n = 0
    meas = refs = out = None
    while True:
        try:
            packet, fds, _, _ = socket.recv_fds(sock, MAX_PACKET, 1)
        except OSError:
            return
        if not packet:
            return
        if packet[:1] == STEP:
            t = _T.unpack(packet[1:9])[0]
            try:
                result = controller.step(t, Channels(MEASUREMENTS, meas), Channels(REFERENCES, refs))
                out[:] = validate_increments(result, n, t)
            except InvalidControllerOutput as exc:
                _send(sock, {"kind": "invalid", "message": str(exc)})
                continue
            except BaseException as exc:
                _error(sock, "ControllerError",
                       f"controller step raised {type(exc).__name__}: {exc}{hint(exc)} at t = {t:.2f} s",
                       _plugin_traceback(exc), "step")
                continue
            sock.send(OK)
            continue
        msg = json.loads(packet)
        if msg["op"] == "reset":
            n = int(msg["n"])
            buf = mmap.mmap(fds[0], 0)
            os.close(fds[0])
            rows = (len(MEASUREMENTS), len(REFERENCES), len(INCREMENTS), len(INCREMENTS))
            views, offset = [], 0
            for k in rows:
                views.append(np.ndarray((k, n), dtype=np.float64, buffer=buf, offset=offset))
                offset += 8 * k * n
            meas, refs, out, trim_controls = views
            try:
                where = msg.get("flight_plan")
                plan = None if where is None else BatchPlan.from_json(
                    bytes(buf[where["offset"]:where["offset"] + where["bytes"]]))
                controller.reset(n, ControllerInfo(n=n, sample_time=msg["sample_time"],
                                                   trim_controls=trim_controls.copy(),
                                                   evaluation_version=msg["evaluation_version"],
                                                   flight_plan=plan))
            except BaseException as exc:
                _error(sock, "ControllerError", f"controller reset raised {type(exc).__name__}: {exc}{hint(exc)}",
                       _plugin_traceback(exc), "reset")
                continue
            sock.send(OK)
        elif msg["op"] == "close":
            return


if __name__ == "__main__":
    main(int(sys.argv[1]))
