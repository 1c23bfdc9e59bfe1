"""The report's open-loop analysis, computed once per version and kept in the user cache.

The analysis does not depend on the controller, so the report reuses it
from ``<user cache>/analysis/<key>.json`` (:mod:`rcam_bench.cache`). The
key hashes everything the analysis is made of: rcam-bench's version, the
source of its model, environment and analysis packages, and the versions
of numpy, scipy, python-control and matplotlib. A file is used only when
its key and the sha256 of its content both match; a stale, corrupt or
unreadable cache is recomputed (and rewritten atomically), never trusted.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable

from rcam_bench import cache as _cache
from rcam_bench.model.backend import package_version

KIND = "analysis"
SCHEMA = _cache.schema(KIND)
_PACKAGES = ("model", "environment", "analysis")


def cache_key(conditions) -> str:
    """The key of the analysis at ``conditions`` for this installation."""
    digest = hashlib.sha256()
    digest.update(f"{SCHEMA} {package_version()} {_cache.versions('numpy', 'scipy', 'control', 'matplotlib')} "
                  f"{json.dumps(conditions)}".encode())
    for pkg in _PACKAGES:
        _cache.source_digest(sorted((_cache.PACKAGE / pkg).glob("*.py")), digest)
    return digest.hexdigest()[:32]


def load(key: str):
    """The cached analysis for ``key``, or None when missing, stale or corrupt."""
    return _cache.load(KIND, key)


def cached(conditions, compute: Callable[[], object]) -> tuple[object, bool]:
    """(payload, came from the cache) for ``conditions``: the cache's, or ``compute()`` stored."""
    return _cache.cached(KIND, cache_key(conditions), compute)
