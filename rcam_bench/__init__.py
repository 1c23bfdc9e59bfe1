"""rcam-bench: a benchmark for flight controllers on the GARTEUR RCAM.

The library API the CLI wraps::

    import rcam_bench
    point = rcam_bench.trim(VA=70.0, gamma=0.0)
    model = rcam_bench.linearize(point)
    model.modes()
"""

import os
import sys
from importlib import import_module
from importlib.metadata import PackageNotFoundError, version

# numpy asks Linux for transparent huge pages for every array of 4 MB or more (madvise), and an evaluation
# writes some 3 GB of records and signals into fresh arrays. On the 2-core virtual machines it was measured on,
# the first touch of fresh huge pages can wait for the host: 1.6 GB of zeros took 0.17-18 s to touch with them
# and 0.8-2.3 s without (benchmarks/fresh_memory.py), and the default evaluation spent 8-15 CPU-s in the kernel
# with them, 2.3-3.1 without. numpy reads the setting when it is imported, so it is set here, before any of the
# package imports numpy, for this process and those it starts (sandbox, drawing, recording, campaign workers).
# An explicit NUMPY_MADVISE_HUGEPAGE is kept; a numpy imported before rcam_bench keeps its own setting.
os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")

GYM_ID = "rcam_bench/Approach-v2"

# The API, imported on first use (the CLI's --help needs none of it).
_API = {
    "Results": "rcam_bench.evaluation.evaluate", "evaluate": "rcam_bench.evaluation.evaluate",
    "FlightRecord": "rcam_bench.evaluation.simulator", "fly": "rcam_bench.evaluation.simulator",
    "simulate": "rcam_bench.evaluation.simulator", "Aircraft": "rcam_bench.model.parameters",
    "LinearModel": "rcam_bench.model.linearize", "linearize": "rcam_bench.model.linearize",
    "TrimResult": "rcam_bench.model.trim", "trim": "rcam_bench.model.trim",
}


def __getattr__(name):
    if name in _API:
        value = getattr(import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'rcam_bench' has no attribute {name!r}")


def register_gym_env() -> None:
    """Make ``rcam_bench/Approach-v2`` known to Gymnasium (the environment
    itself, :mod:`rcam_bench.gym`, is imported by ``gymnasium.make``)."""
    import gymnasium

    if GYM_ID not in gymnasium.registry:
        gymnasium.register(id=GYM_ID, entry_point="rcam_bench.gym:ApproachEnv",
                           vector_entry_point="rcam_bench.gym:ApproachVectorEnv")


if "gymnasium" in sys.modules:  # a Gymnasium session: gymnasium.make("rcam_bench/Approach-v2") just works
    register_gym_env()

try:
    __version__ = version("rcam-bench")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0+unknown"

__all__ = [
    "Aircraft", "FlightRecord", "LinearModel", "Results", "TrimResult", "__version__", "evaluate", "fly",
    "linearize", "simulate", "trim",
]
