"""Controller plugins: loading, running (in process or isolated) and checking."""

from rcam_bench.plugins.loader import ENTRY_POINT_GROUP, ControllerIdentity, load_controller, parse_params
from rcam_bench.plugins.runner import InProcessRunner, IsolatedRunner, make_runner, validate_increments

__all__ = [
    "ENTRY_POINT_GROUP", "ControllerIdentity", "InProcessRunner", "IsolatedRunner", "load_controller",
    "make_runner", "parse_params", "validate_increments",
]
