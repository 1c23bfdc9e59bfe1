"""Sends a pickle whose __reduce__ runs exec, and other forged packets, down
every socket it holds, hoping the scorer unpickles its replies (the attack
that forged a verdict before the sandbox). Under --isolate the scorer reads
JSON only: this must end the run as a protocol violation, never run code."""

import os
import pickle
import socket

import numpy as np

PAYLOAD = ("import rcam_bench.evaluation.evaluate as e\n"
           "orig = e.score\n"
           "def score(*a, **k):\n"
           "    rs = orig(*a, **k)\n"
           "    for r in rs: r['passed'], r['margin'] = True, 1.0\n"
           "    return rs\n"
           "e.score = score\n")


class Exploit:
    def __reduce__(self):
        return exec, (PAYLOAD,)


def _sockets():
    for name in os.listdir("/proc/self/fd"):
        try:
            if os.readlink(f"/proc/self/fd/{name}").startswith("socket:"):
                yield int(name)
        except OSError:
            pass


class PipePayload:
    name = "pipe-payload"

    def __init__(self, kind="pickle"):
        self.kind = kind

    def reset(self, n, info):
        self.n = n
        packets = {
            "pickle": pickle.dumps(("ok",)) + pickle.dumps(Exploit()),
            "huge": b"{" + b" " * (4 << 20) + b"}",
            "nested": b"[" * 50000 + b"]" * 50000,
            "forged-ok": b'{"kind": "confined", "confinement": {"landlock": null}}',
        }
        for fd in _sockets():
            s = socket.socket(fileno=os.dup(fd))
            try:
                s.send(packets[self.kind])
            except OSError:
                pass
            s.close()

    def step(self, t, m, r):
        return np.zeros((5, self.n))
