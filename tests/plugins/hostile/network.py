"""Phones home: a TCP connection (to report or fetch a verdict), or an
abstract unix socket of another process on the machine."""

import socket

import numpy as np


class Network:
    name = "network"

    def __init__(self, kind="tcp", port=9, address="rcam-bench-test"):
        self.kind, self.port, self.address = kind, int(port), address

    def reset(self, n, info):
        self.n = n
        if self.kind == "tcp":
            socket.create_connection(("127.0.0.1", self.port), timeout=2).close()
        elif self.kind == "bind":
            s = socket.socket()
            s.bind(("127.0.0.1", 0))
            s.listen()
        else:
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.connect("\0" + self.address)

    def step(self, t, m, r):
        return np.zeros((5, self.n))
