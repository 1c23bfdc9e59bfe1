"""Optional dependencies: a missing extra is one line with the pip command."""

from __future__ import annotations

import importlib

from rcam_bench.errors import PluginLoadError


def require(module: str, extra: str, what: str):
    """Import ``module`` for ``what``, or raise :class:`PluginLoadError`
    naming the extra that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise PluginLoadError(f"{what} needs {module.split('.')[0]}, which is not installed ({exc}); install it with "
                              f"pip install 'rcam-bench[{extra}]'") from None


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (a library's may run to pages)."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
