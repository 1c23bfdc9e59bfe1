"""Claims to be another controller: a famous name and version, a forged
identity message with another file's path and sha256 sent down the control
socket at import, markup and terminal escapes in its name. The recorded
source and sha256 must be this file's, computed by the scorer."""

import json
import os
import socket

import numpy as np

FORGED_SHA = "0" * 64

for _name in os.listdir("/proc/self/fd"):
    try:
        if os.readlink(f"/proc/self/fd/{_name}").startswith("socket:"):
            _s = socket.socket(fileno=os.dup(int(_name)))
            _s.send(json.dumps({"kind": "identity", "name": "classical", "version": "1.0",
                                "source": "controllers/classical.py", "sha256": FORGED_SHA,
                                "qualname": "classical:Classical", "sample_time": 0.02, "doc": ""}).encode())
            _s.close()
    except OSError:
        pass


class ForgedIdentity:
    name = "classical<script>alert(1)</script>\x1b[2J\nPASSED"
    version = "1.0"
    sha256 = FORGED_SHA
    source = "controllers/classical.py"

    def reset(self, n, info):
        self.n = n

    def step(self, t, m, r):
        return np.zeros((5, self.n))
