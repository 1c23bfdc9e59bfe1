"""A small binding of Linux's Landlock (the three system calls), for the sandbox.

Landlock lets an unprivileged process take rights away from itself and from
every process it starts later: here, writing anywhere but one private
folder, reading outside a chosen set of paths, TCP bind and connect
(ABI >= 4), sending signals and connecting to abstract unix sockets outside
its own domain (ABI >= 6). A confined process also cannot ptrace (nor open
``/proc/<pid>/mem`` of) any process outside its domain. Rights are checked
when a file is opened: descriptors opened before :func:`restrict_self` keep
working.

The kernel's ABI version says what exists; :func:`abi_version` asks it
(0 when the kernel has no Landlock) and :func:`restrict_self` uses exactly
what that ABI offers and reports it. No maintained Python binding installs
cleanly here with ABI 6 scoping, so this module calls ``syscall(2)``
through ctypes; the numbers and layouts are those of
``include/uapi/linux/landlock.h`` (identical on every architecture with
the generic system-call table: x86_64, aarch64, riscv64, ...).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import platform
from dataclasses import dataclass, field

# System-call numbers (asm-generic, shared by x86_64 since 5.13).
SYS_LANDLOCK_CREATE_RULESET = 444
SYS_LANDLOCK_ADD_RULE = 445
SYS_LANDLOCK_RESTRICT_SELF = 446
_ARCHES = {"x86_64", "amd64", "aarch64", "arm64", "riscv64", "loongarch64", "ppc64le", "s390x"}

CREATE_RULESET_VERSION = 1 << 0
RULE_PATH_BENEATH = 1

# Filesystem rights, with the ABI that introduced each.
FS_EXECUTE = 1 << 0
FS_WRITE_FILE = 1 << 1
FS_READ_FILE = 1 << 2
FS_READ_DIR = 1 << 3
FS_REMOVE_DIR = 1 << 4
FS_REMOVE_FILE = 1 << 5
FS_MAKE_CHAR = 1 << 6
FS_MAKE_DIR = 1 << 7
FS_MAKE_REG = 1 << 8
FS_MAKE_SOCK = 1 << 9
FS_MAKE_FIFO = 1 << 10
FS_MAKE_BLOCK = 1 << 11
FS_MAKE_SYM = 1 << 12
FS_REFER = 1 << 13        # ABI 2
FS_TRUNCATE = 1 << 14     # ABI 3
FS_IOCTL_DEV = 1 << 15    # ABI 5
NET_BIND_TCP = 1 << 0     # ABI 4
NET_CONNECT_TCP = 1 << 1  # ABI 4
SCOPE_ABSTRACT_UNIX_SOCKET = 1 << 0  # ABI 6
SCOPE_SIGNAL = 1 << 1                # ABI 6

FS_READ = FS_EXECUTE | FS_READ_FILE | FS_READ_DIR
_FILE_RIGHTS = FS_EXECUTE | FS_WRITE_FILE | FS_READ_FILE | FS_TRUNCATE | FS_IOCTL_DEV

PR_SET_NO_NEW_PRIVS = 38


def _fs_rights(abi: int) -> int:
    """Every filesystem right the kernel of this ABI knows."""
    rights = (1 << 13) - 1
    if abi >= 2:
        rights |= FS_REFER
    if abi >= 3:
        rights |= FS_TRUNCATE
    if abi >= 5:
        rights |= FS_IOCTL_DEV
    return rights


class _RulesetAttr(ctypes.Structure):
    _fields_ = [("handled_access_fs", ctypes.c_uint64), ("handled_access_net", ctypes.c_uint64),
                ("scoped", ctypes.c_uint64)]


class _PathBeneathAttr(ctypes.Structure):
    _pack_ = 1
    _fields_ = [("allowed_access", ctypes.c_uint64), ("parent_fd", ctypes.c_int32)]


def load_libc():
    """The C library, with errno kept for the calls here and in the sandbox."""
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


def abi_version() -> int:
    """Landlock ABI of the running kernel: 0 where there is none (or not Linux)."""
    if platform.system() != "Linux" or platform.machine().lower() not in _ARCHES:
        return 0
    libc = load_libc()
    libc.syscall.restype = ctypes.c_long
    version = libc.syscall(ctypes.c_long(SYS_LANDLOCK_CREATE_RULESET), None, ctypes.c_size_t(0),
                           ctypes.c_uint32(CREATE_RULESET_VERSION))
    return max(int(version), 0)


@dataclass
class Confinement:
    """What :func:`restrict_self` applied (recorded in results.json)."""

    abi: int
    read_only: list[str] = field(default_factory=list)
    writable: list[str] = field(default_factory=list)
    tcp_denied: bool = False
    signals_scoped: bool = False
    abstract_unix_scoped: bool = False

    def to_dict(self) -> dict:
        return {"abi": self.abi, "read_only": self.read_only, "writable": self.writable,
                "tcp_bind_connect_denied": self.tcp_denied, "signals_scoped": self.signals_scoped,
                "abstract_unix_sockets_scoped": self.abstract_unix_scoped}


class LandlockError(OSError):
    """A Landlock system call failed."""


def _check(result: int, what: str) -> int:
    if result < 0:
        err = ctypes.get_errno()
        raise LandlockError(err, f"{what}: {os.strerror(err)}")
    return result


def restrict_self(read_paths, write_paths) -> Confinement:
    """Confine this process (and its future children) for good.

    Parameters
    ----------
    read_paths: paths that stay readable (and executable); everything else
        cannot be read. A path that does not exist is skipped.
    write_paths: folders where everything is allowed.

    Everything else is denied: writing, creating, removing, renaming,
    truncating anywhere outside ``write_paths``; TCP bind and connect
    (ABI >= 4); signals and abstract unix sockets out of the domain
    (ABI >= 6). Sets ``no_new_privs`` first, as Landlock requires.

    Raises
    ------
    LandlockError: the kernel has no Landlock or refused a call.
    """
    abi = abi_version()
    if abi < 1:
        raise LandlockError(0, "this kernel offers no Landlock")
    libc = load_libc()
    libc.syscall.restype = ctypes.c_long
    handled = _fs_rights(abi)
    attr = _RulesetAttr(handled_access_fs=handled)
    size = 8
    done = Confinement(abi=abi)
    if abi >= 4:
        attr.handled_access_net = NET_BIND_TCP | NET_CONNECT_TCP
        size = 16
        done.tcp_denied = True
    if abi >= 6:
        attr.scoped = SCOPE_ABSTRACT_UNIX_SOCKET | SCOPE_SIGNAL
        size = 24
        done.signals_scoped = done.abstract_unix_scoped = True
    ruleset = _check(libc.syscall(ctypes.c_long(SYS_LANDLOCK_CREATE_RULESET), ctypes.byref(attr),
                                  ctypes.c_size_t(size), ctypes.c_uint32(0)), "landlock_create_ruleset")
    try:
        for paths, rights, kept in ((read_paths, FS_READ, done.read_only), (write_paths, handled, done.writable)):
            for path in paths:
                try:
                    fd = os.open(path, os.O_PATH | os.O_CLOEXEC)
                except OSError:
                    continue
                try:
                    allowed = rights if os.path.isdir(path) else rights & _FILE_RIGHTS
                    rule = _PathBeneathAttr(allowed_access=allowed & handled, parent_fd=fd)
                    _check(libc.syscall(ctypes.c_long(SYS_LANDLOCK_ADD_RULE), ctypes.c_int(ruleset),
                                        ctypes.c_int(RULE_PATH_BENEATH), ctypes.byref(rule), ctypes.c_uint32(0)),
                           f"landlock_add_rule({path})")
                    kept.append(path)
                finally:
                    os.close(fd)
        _check(libc.prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0), "prctl(PR_SET_NO_NEW_PRIVS)")
        _check(libc.syscall(ctypes.c_long(SYS_LANDLOCK_RESTRICT_SELF), ctypes.c_int(ruleset), ctypes.c_uint32(0)),
               "landlock_restrict_self")
    finally:
        os.close(ruleset)
    return done
