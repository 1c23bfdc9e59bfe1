"""Results worth keeping between runs, in the user cache, checked before they are used.

A cached document lives in ``<user cache>/<kind>/<key>.json``, its key a
hash of everything the result is made of (the caller's business: see
:func:`source_digest` and :func:`versions`). A document is used only when
its schema, its key and the sha256 of its payload all match; a stale,
corrupt or unreadable file is recomputed and rewritten atomically, never
trusted. A cache that cannot be written (read-only, or a sandbox) only
costs the computation. Every change of the sources makes new keys: when an
entry is written, those of its kind unused for a month (a read marks an
entry used) are removed.

Three kinds use it: the report's open-loop analysis
(:mod:`rcam_bench.analysis.cache`), a controller's design
(:func:`rcam_bench.design.cached_design`) and solved trims
(:class:`rcam_bench.model.trim._TrimCache`, each entry also checked to be
an equilibrium before it is used).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import sys
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

from rcam_bench.model.backend import package_version, remove_unused, user_cache_dir

PACKAGE = Path(__file__).resolve().parent
"""rcam-bench's own source folder."""


def schema(kind: str) -> str:
    """The schema line of a ``kind``'s documents (a changed layout gets a new number)."""
    return f"rcam-bench-{kind}-cache/1"


def versions(*distributions: str) -> str:
    """rcam-bench's version, Python's and those of ``distributions`` (read
    from their metadata: nothing is imported), as one line for a key."""
    found = []
    for name in distributions:
        try:
            found.append(f"{name} {importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            found.append(f"{name} missing")
    return f"rcam-bench {package_version()}; python {sys.version_info[:2]}; " + "; ".join(found)


def source_digest(paths: Iterable[Path], digest=None):
    """``digest`` (a new sha256 by default) updated with each file's name and bytes, in the order given."""
    digest = hashlib.sha256() if digest is None else digest
    for path in paths:
        path = Path(path)
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest


def _payload_digest(payload) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


READ_ONLY = "RCAM_BENCH_READ_ONLY_CACHE"
"""An environment variable naming a user cache that is read, never written,
where this process's own has no entry: an isolated controller's process
(whose own cache is its private folder, discarded after the run) reads the
scorer's designs through it (:func:`rcam_bench.plugins.sandbox.child_environment`)."""


def load(kind: str, key: str):
    """The cached payload of ``kind`` for ``key``, or None when missing, stale or corrupt."""
    payload = _load_from(user_cache_dir(), kind, key)
    if payload is None and os.environ.get(READ_ONLY):
        payload = _load_from(Path(os.environ[READ_ONLY]), kind, key)
    return payload


def _load_from(folder: Path, kind: str, key: str):
    path = folder / kind / f"{key}.json"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        if doc.get("schema") != schema(kind) or doc.get("key") != key:
            return None
        if doc.get("sha256") != _payload_digest(doc["payload"]):
            return None
        if folder == user_cache_dir():
            _touch(path)  # in use: kept when entries of other sources are removed (see store)
        return doc["payload"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError, RecursionError):  # nesting past the parser too
        return None


def store(kind: str, key: str, payload) -> Path | None:
    """Write ``payload`` of ``kind`` for ``key`` atomically; None when the cache cannot be written."""
    folder = user_cache_dir() / kind
    doc = {"schema": schema(kind), "key": key, "sha256": _payload_digest(payload), "payload": payload}
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=".json")
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(doc, fh)
        os.replace(tmp, folder / f"{key}.json")
    except OSError:
        return None
    remove_unused(folder.glob("*.json"), folder / f"{key}.json")  # entries of earlier sources, unused a month
    return folder / f"{key}.json"


def _touch(path: Path) -> None:
    try:
        os.utime(path)
    except OSError:  # a read-only cache: its entries are never removed either
        pass


def cached(kind: str, key: str, compute: Callable[[], object]) -> tuple[object, bool]:
    """(payload, came from the cache): the cache's for ``key``, or ``compute()`` stored.

    The payload must survive JSON unchanged (a computed one is passed
    through JSON before it is returned, so a first run and a cached one
    hand their caller the same values)."""
    payload = load(kind, key)
    if payload is not None:
        return payload, True
    value = compute()
    try:
        payload = json.loads(json.dumps(value))
    except TypeError as exc:  # an array, a set: a document is plain JSON
        raise TypeError(f"a cached {kind} must be plain JSON (dicts, lists, numbers, strings; an array's "
                        f".tolist()): {exc}") from None
    store(kind, key, payload)
    return payload, False
