"""The report's open-loop analysis, computed once per version and kept in the user cache.

The analysis does not depend on the controller, so the report reuses it
from ``<user cache>/analysis/<key>.json``. The key hashes everything the
analysis is made of: rcam-bench's version, the source of its model,
environment and analysis packages, and the versions of numpy, scipy,
python-control and matplotlib. A file is used only when its key and the
sha256 of its content both match; a stale, corrupt or unreadable cache is
recomputed (and rewritten atomically), never trusted.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from rcam_bench.model.backend import package_version, user_cache_dir

SCHEMA = "rcam-bench-analysis-cache/1"
_PACKAGES = ("model", "environment", "analysis")


def cache_key(conditions) -> str:
    """The key of the analysis at ``conditions`` for this installation."""
    import control
    import matplotlib
    import numpy
    import scipy

    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    digest.update(f"{SCHEMA} {package_version()} {sys.version_info[:2]} {numpy.__version__} {scipy.__version__} "
                  f"{control.__version__} {matplotlib.__version__} {json.dumps(conditions)}".encode())
    for pkg in _PACKAGES:
        for path in sorted((root / pkg).glob("*.py")):
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:32]


def _payload_digest(payload) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def load(key: str):
    """The cached payload for ``key``, or None when missing, stale or corrupt."""
    path = user_cache_dir() / "analysis" / f"{key}.json"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        if doc.get("schema") != SCHEMA or doc.get("key") != key:
            return None
        if doc.get("sha256") != _payload_digest(doc["payload"]):
            return None
        return doc["payload"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def store(key: str, payload) -> Path | None:
    """Write ``payload`` for ``key`` atomically; None when the cache cannot be written."""
    folder = user_cache_dir() / "analysis"
    doc = {"schema": SCHEMA, "key": key, "sha256": _payload_digest(payload), "payload": payload}
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=".json")
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(doc, fh)
        os.replace(tmp, folder / f"{key}.json")
        return folder / f"{key}.json"
    except OSError:
        return None


def cached(conditions, compute: Callable[[], object]) -> tuple[object, bool]:
    """(payload, came from the cache) for ``conditions``: the cache's, or ``compute()`` stored."""
    key = cache_key(conditions)
    payload = load(key)
    if payload is not None:
        return payload, True
    payload = compute()
    store(key, payload)
    return payload, False
