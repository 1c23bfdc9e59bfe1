"""rcam-bench: a benchmark for flight controllers on the GARTEUR RCAM.

The library API the CLI wraps::

    import rcam_bench
    point = rcam_bench.trim(VA=70.0, gamma=0.0)
    model = rcam_bench.linearize(point)
    model.modes()
"""

from importlib.metadata import PackageNotFoundError, version

from rcam_bench.evaluation.evaluate import Results, evaluate
from rcam_bench.evaluation.simulator import FlightRecord, fly, simulate
from rcam_bench.model import Aircraft, LinearModel, TrimResult, linearize, trim

try:
    __version__ = version("rcam-bench")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0+unknown"

__all__ = [
    "Aircraft", "FlightRecord", "LinearModel", "Results", "TrimResult", "__version__", "evaluate", "fly",
    "linearize", "simulate", "trim",
]
