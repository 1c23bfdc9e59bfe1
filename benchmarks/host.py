"""How fast the machine was while a figure was measured.

These machines are virtual and shared, and the same code runs up to twice
as long from one minute to the next. Two readings tell a slow machine
from slow code:

- *steal*, the time the kernel counts its vCPUs waited for the host
  (/proc/stat): a default evaluation flew in 19.8 s with 0.8 CPU-s stolen
  and in 38.3 s with 19.5 CPU-s stolen, a minute apart;
- the *loop*, 10^7 additions in Python, for what steal does not count (a
  host that runs the vCPU, but slower): 0.70 s in fast minutes, 1.6 s in
  slow ones, with no steal.

Elsewhere (no /proc/stat) steal is unknown.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

_STAT = Path("/proc/stat")


def _cpu() -> tuple[int, int] | None:
    """(steal, total) jiffies of all CPUs since boot, or None where the kernel does not say."""
    try:
        fields = _STAT.read_text().splitlines()[0].split()
    except OSError:
        return None
    if fields[0] != "cpu" or len(fields) < 9:
        return None
    ticks = [int(v) for v in fields[1:9]]  # user nice system idle iowait irq softirq steal
    return ticks[7], sum(ticks)


class Stolen:
    """``with Stolen() as s: ...`` then ``s.text()``: the share of the machine's CPU time stolen meanwhile."""

    def __enter__(self):
        self.start, self.end = _cpu(), None
        return self

    def __exit__(self, *exc):
        self.end = _cpu()
        return False

    def share(self) -> float | None:
        end = self.end or _cpu()
        if self.start is None or end is None or end[1] == self.start[1]:
            return None
        return (end[0] - self.start[0]) / (end[1] - self.start[1])

    def text(self) -> str:
        share = self.share()
        if share is None:
            return "steal: unknown"
        seconds = (((self.end or _cpu())[0] - self.start[0]) / os.sysconf("SC_CLK_TCK"))
        return f"steal {100 * share:.0f} % ({seconds:.1f} CPU-s taken by the host)"


def loop_seconds() -> float:
    """The seconds of 10^7 additions in Python (timed on 10^6 of them, 0.1 s)."""
    t0 = time.perf_counter()
    total = 0
    for i in range(1_000_000):
        total += i
    return 10 * (time.perf_counter() - t0)


def machine_text(stolen: Stolen | None = None) -> str:
    """``loop 0.81 s, steal 2 % (...)``: the loop now, and the steal over ``stolen`` if given."""
    return f"loop {loop_seconds():.2f} s" + (f", {stolen.text()}" if stolen is not None else "")
