"""The sandbox of ``--isolate``: what confines the controller's process and
what protects the scorer from it.

Threat model (docs/ci-gating.md has the whole account): the submission is
arbitrary Python run as the same OS user as rcam-bench. Under
``--isolate`` it must not change the verdict, the exit code, the files
written, the recorded identity or any later run, nor read the scorer's
memory or environment.

The child, before it imports the plugin (:func:`confine`):

- resource limits, soft = hard: address space, CPU time, file size, open
  files, no core dumps;
- every capability dropped (when run as root) and ``no_new_privs``, so the
  limits cannot be raised again and nothing regains privileges by exec;
- Landlock: read-only everywhere but its private folder, ``/proc`` hidden
  except its own entry, TCP bind/connect denied (ABI >= 4), signals and
  abstract unix sockets scoped to its own domain (ABI >= 6);
- an environment reduced to what Python needs, stdout and stderr through
  capped pipes to the scorer.

The scorer (:func:`protect_scorer`): not dumpable (no ``/proc/<pid>/mem``,
``environ`` or ptrace for its peers), a child subreaper so that every
descendant of the controller, double forks and new sessions included, is
found and killed (:func:`kill_descendants`) before anything is written.
"""

from __future__ import annotations

import ctypes
import os
import resource
import signal
import sys
import threading
import time
from dataclasses import dataclass

from rcam_bench.cache import READ_ONLY as READ_ONLY_CACHE
from rcam_bench.model.backend import user_cache_dir
from rcam_bench.plugins import landlock

PR_SET_DUMPABLE = 4
PR_CAPBSET_DROP = 24
PR_SET_SECUREBITS = 28
PR_SET_CHILD_SUBREAPER = 36
PR_SET_PDEATHSIG = 1
PR_CAP_AMBIENT = 47
PR_CAP_AMBIENT_CLEAR_ALL = 4
# SECBIT_NOROOT, _LOCKED, NO_SETUID_FIXUP, _LOCKED, KEEP_CAPS_LOCKED, NO_CAP_AMBIENT_RAISE, _LOCKED
_SECUREBITS = 0x01 | 0x02 | 0x04 | 0x08 | 0x20 | 0x40 | 0x80
_CAP_VERSION_3 = 0x20080522

GIB = 1 << 30
MIB = 1 << 20


@dataclass(frozen=True)
class Limits:
    """Resource limits of the isolated controller process.

    Attributes
    ----------
    memory: address space. [bytes]
    cpu_time: CPU time of the process, all threads. [s]
    file_size: largest file it may write (in its private folder). [bytes]
    open_files: open file descriptors.
    threads: threads of the process and its descendants together.
    processes: descendant processes alive at once.
    output: bytes of stdout and of stderr relayed to the log, each.
    """

    memory: int = 4 * GIB
    cpu_time: int = 3600
    file_size: int = 64 * MIB
    open_files: int = 256
    threads: int = 256
    processes: int = 8
    output: int = 1 * MIB

    def to_dict(self) -> dict:
        return {"memory_bytes": self.memory, "cpu_time_s": self.cpu_time, "file_size_bytes": self.file_size,
                "open_files": self.open_files, "threads": self.threads, "processes": self.processes,
                "output_bytes_per_stream": self.output, "core_dumps": False}


_libc = landlock.load_libc


def printable(text: str, keep: str = "\t") -> str:
    """``text`` with every control character but those in ``keep`` shown as
    "?": nothing a controller says can move the cursor or forge a line."""
    return "".join(ch if ch.isprintable() or ch in keep else "?" for ch in text)


# --- the scorer ------------------------------------------------------------------

_protected = False


def protect_scorer() -> dict:
    """Make this process non-dumpable and a child subreaper (Linux; idempotent).

    Returns what was set, for the record.
    """
    global _protected
    done = {"dumpable": True, "subreaper": False}
    if sys.platform != "linux":
        return done
    libc = _libc()
    if libc.prctl(PR_SET_DUMPABLE, 0, 0, 0, 0) == 0:
        done["dumpable"] = False
    if libc.prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) == 0:
        done["subreaper"] = True
    _protected = True
    return done


def _stat(pid: int) -> tuple[int, int] | None:
    """(parent pid, start time in clock ticks) of a process, None if gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            data = f.read()
    except OSError:
        return None
    fields = data[data.rfind(b")") + 2:].split()
    return int(fields[1]), int(fields[19])


def now_ticks() -> int | None:
    """The current time in the clock ticks of /proc/<pid>/stat's start times (None off Linux)."""
    try:
        with open("/proc/uptime") as f:
            return int(float(f.read().split()[0]) * os.sysconf("SC_CLK_TCK")) - 1
    except OSError:
        return None


def start_time(pid: int) -> int | None:
    st = _stat(pid)
    return None if st is None else st[1]


def process_table() -> dict[int, tuple[int, int]]:
    """{pid: (ppid, start time)} of every process visible in /proc."""
    table = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            st = _stat(int(name))
            if st is not None:
                table[int(name)] = st
    return table


def descendants(root: int, table=None) -> list[int]:
    """Every live descendant of process ``root`` (not ``root`` itself)."""
    table = process_table() if table is None else table
    children: dict[int, list[int]] = {}
    for pid, (ppid, _) in table.items():
        children.setdefault(ppid, []).append(pid)
    found, todo = [], [root]
    while todo:
        for c in children.get(todo.pop(), []):
            found.append(c)
            todo.append(c)
    return found


def thread_count(pid: int) -> int:
    try:
        return len(os.listdir(f"/proc/{pid}/task"))
    except OSError:
        return 0


_OWN: set[int] = set()
"""Processes rcam-bench started for the run itself (the recording's writer): never a controller's leftover."""


def own_process(pid: int, mine: bool = True) -> None:
    """Spare process ``pid`` from :func:`kill_descendants` (``mine`` False: no longer)."""
    if mine:
        _OWN.add(pid)
    else:
        _OWN.discard(pid)


def kill_descendants(since: int | None, exclude=(), rounds: int = 50) -> list[int]:
    """Kill every descendant of this process started at or after ``since``
    (clock ticks; None: all), other than ``exclude``, until none is left;
    reap those that were ours. Returns the pids killed.

    The processes of :func:`own_process` are spared too. ``exclude`` is a
    set of pids, or a callable that returns them, asked
    again each round after the process table is read: a dask nanny restarts
    a killed worker meanwhile, and the new worker is the scorer's, not a
    controller's leftover (it was killed, and its nanny's next one, three
    times over, when the set was taken once). With a callable, a process is
    killed the second time it is found outside the set, 10 ms apart, so a
    worker whose nanny has not yet recorded its pid is not mistaken for one.
    """
    if sys.platform != "linux":
        return []
    me, killed, seen = os.getpid(), [], set()
    asked = callable(exclude)
    for _ in range(rounds):
        table = process_table()
        spared = (set(exclude()) if asked else set(exclude)) | _OWN
        targets = [p for p in descendants(me, table) if p not in spared and p != me
                   and (since is None or table[p][1] >= since)]
        if not targets:
            break
        for pid in targets:
            if asked and pid not in seen:
                continue
            try:
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
            except OSError:
                pass
        seen = set(targets)
        time.sleep(0.01)
        _reap(spared)
    return sorted(set(killed))


def _reap(exclude=()) -> None:
    """Reap zombies that were reparented to this process (subreaper)."""
    for pid, (ppid, _) in process_table().items():
        if ppid == os.getpid() and pid not in exclude:
            try:
                os.waitpid(pid, os.WNOHANG)
            except ChildProcessError:
                pass


# --- the child ---------------------------------------------------------------------

NOGROUP = 65534
"""The group a child run as root moves to: the kernel lets a process change
another's resource limits (prlimit) only when its real, effective and saved
uid and gid all match the target's, so a child in another group cannot
lower the scorer's limits (to make it unable to write its results)."""


def leave_group() -> int | None:
    """Move to group NOGROUP with no supplementary groups, where permitted (as
    root); the new gid, or None where it stays."""
    try:
        os.setgroups([])
        os.setresgid(NOGROUP, NOGROUP, NOGROUP)
    except (OSError, AttributeError):
        return None
    return NOGROUP


def drop_capabilities() -> bool:
    """Drop every capability for good (a no-op without any). True if none is left."""
    libc = _libc()
    libc.prctl(PR_SET_SECUREBITS, _SECUREBITS, 0, 0, 0)  # needs CAP_SETPCAP; fails harmlessly without
    for cap in range(64):
        if libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0) != 0 and ctypes.get_errno() == 22:  # EINVAL: past the last
            break
    libc.prctl(PR_CAP_AMBIENT, PR_CAP_AMBIENT_CLEAR_ALL, 0, 0, 0)

    class Header(ctypes.Structure):
        _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]

    class Data(ctypes.Structure):
        _fields_ = [("effective", ctypes.c_uint32), ("permitted", ctypes.c_uint32),
                    ("inheritable", ctypes.c_uint32)]

    header, data = Header(_CAP_VERSION_3, 0), (Data * 2)()
    libc.capset(ctypes.byref(header), data)
    with open("/proc/self/status") as f:
        eff = next((line.split()[1] for line in f if line.startswith("CapEff:")), "1")
    return int(eff, 16) == 0


SCORER_LIMITS = ("RLIMIT_AS", "RLIMIT_CPU", "RLIMIT_FSIZE", "RLIMIT_NOFILE", "RLIMIT_NPROC", "RLIMIT_DATA",
                 "RLIMIT_STACK")


def own_limits() -> dict[str, tuple[int, int]]:
    """This process's resource limits, to notice a controller that changed them."""
    return {k: resource.getrlimit(getattr(resource, k)) for k in SCORER_LIMITS if hasattr(resource, k)}


def restore_limits(before: dict[str, tuple[int, int]]) -> list[str]:
    """Put back what changed (as far as the hard limits still allow); the names that changed."""
    changed = []
    for k, old in before.items():
        kind = getattr(resource, k)
        now = resource.getrlimit(kind)
        if now != old:
            changed.append(f"{k} {old} -> {now}")
            try:
                hard = now[1]
                soft = old[0] if hard == resource.RLIM_INFINITY or (old[0] != resource.RLIM_INFINITY
                                                                       and old[0] <= hard) else hard
                resource.setrlimit(kind, (soft, hard))
            except (OSError, ValueError):
                pass
    return changed


def _set_limit(kind: int, value: int) -> None:
    _, hard = resource.getrlimit(kind)
    if hard != resource.RLIM_INFINITY and value > hard:
        value = hard
    resource.setrlimit(kind, (value, value))


def apply_limits(limits: Limits) -> None:
    """Resource limits, soft and hard, on this process."""
    _set_limit(resource.RLIMIT_AS, limits.memory)
    _set_limit(resource.RLIMIT_CPU, limits.cpu_time)
    _set_limit(resource.RLIMIT_FSIZE, limits.file_size)
    _set_limit(resource.RLIMIT_NOFILE, limits.open_files)
    _set_limit(resource.RLIMIT_CORE, 0)


def read_paths() -> list[str]:
    """What the confined child may read: the whole tree but /proc (only its
    own entry and a few system-wide files) and /dev (only the harmless
    character devices)."""
    top = [os.path.join("/", e) for e in sorted(os.listdir("/")) if e not in ("proc", "dev")]
    return top + ["/proc/self", "/proc/cpuinfo", "/proc/meminfo", "/proc/stat", "/proc/sys/kernel",
                  "/dev/null", "/dev/zero", "/dev/urandom", "/dev/random"]


def die_with_scorer(scorer_pid: int | None) -> None:
    """The kernel kills this (child) process when the scorer's thread that
    started it ends, however it ends: a scorer killed (SIGKILL, a CI
    job's timeout) leaves no controller behind, even one asleep in a step,
    which no closed socket would wake. A scorer already gone: exit now."""
    if sys.platform != "linux" or scorer_pid is None:
        return
    _libc().prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != scorer_pid:  # it died before the line above
        os._exit(1)


def confine(limits: Limits, private_dir: str, scorer_pid: int | None = None) -> dict:
    """Confine the calling (child) process before the plugin is imported.

    Returns what was applied, for the record; ``landlock`` is None where
    the kernel has none, with the reason in ``landlock_error``.
    """
    apply_limits(limits)
    gid = leave_group()
    caps_dropped = drop_capabilities()
    applied = {"limits": limits.to_dict(), "capabilities_dropped": caps_dropped, "landlock": None,
               "landlock_error": None, "no_new_privs": False, "gid": gid}
    if not hasattr(os, "O_PATH"):
        applied["landlock_error"] = "not Linux"
    else:
        try:
            applied["landlock"] = landlock.restrict_self(read_paths(), [private_dir, "/dev/null"]).to_dict()
        except OSError as exc:
            applied["landlock_error"] = str(exc)
    libc = _libc()
    if libc.prctl(landlock.PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) == 0:
        applied["no_new_privs"] = True
    die_with_scorer(scorer_pid)  # last: a change of group (leave_group) clears the setting
    return applied


def child_environment(private_dir: str) -> dict[str, str]:
    """The child's environment: what Python and the numerical libraries need,
    nothing of the scorer's (no tokens, no keys)."""
    keep = ("PATH", "LANG", "LC_ALL", "LC_CTYPE", "TZ", "VIRTUAL_ENV", "PYTHONHASHSEED")
    env = {k: os.environ[k] for k in keep if k in os.environ}
    for k, v in os.environ.items():
        # Threading and CPU-kernel choices of the numerical libraries change results; keep them equal.
        if k.startswith(("OPENBLAS_", "OMP_", "MKL_", "NUMBA_", "GOTO_", "BLIS_")):
            env[k] = v
    env.update(HOME=private_dir, TMPDIR=private_dir, MPLCONFIGDIR=private_dir, MPLBACKEND="Agg",
               NUMBA_CACHE_DIR=private_dir, PYTHONDONTWRITEBYTECODE="1")
    # The scorer's user cache, read only (rcam_bench.cache): a reference controller's design
    # (rcam_bench.design.cached_design) is not computed again in every isolated run; the
    # child writes only into its private folder.
    env[READ_ONLY_CACHE] = str(user_cache_dir())
    return env


# --- the child's output --------------------------------------------------------------

class OutputRelay(threading.Thread):
    """Reads one of the child's streams and relays it to the scorer's stderr,
    each line prefixed (so nothing the plugin prints passes for rcam-bench's
    own output) and stripped of control characters, up to a cap; the rest
    is counted and dropped."""

    def __init__(self, stream, label: str, cap: int, sink=None):
        super().__init__(daemon=True, name=f"rcam-bench-relay-{label}")
        self.stream, self.label, self.cap = stream, label, cap
        self.sink = sink
        self.total = 0
        self.shown = 0
        self._pending = b""

    def _emit(self, raw: bytes) -> None:
        text = raw.decode("utf-8", "replace")
        clean = printable(text)
        sink = self.sink or sys.stderr
        try:
            sink.write(f"  [controller {self.label}] {clean}\n")
            sink.flush()
        except (OSError, ValueError):
            pass

    def run(self) -> None:
        while True:
            try:
                chunk = os.read(self.stream.fileno(), 65536)
            except OSError:
                break
            if not chunk:
                break
            self.total += len(chunk)
            room = self.cap - self.shown
            if room > 0:
                part = chunk[:room]
                self.shown += len(part)
                self._pending += part
                *lines, self._pending = self._pending.split(b"\n")
                for line in lines:
                    self._emit(line.rstrip(b"\r"))
        if self._pending:
            self._emit(self._pending)
            self._pending = b""

    @property
    def dropped(self) -> int:
        return self.total - self.shown

    def summary(self) -> dict:
        return {"bytes": self.total, "relayed": self.shown, "dropped": self.dropped}
