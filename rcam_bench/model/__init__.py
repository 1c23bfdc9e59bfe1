"""The RCAM plant: parameters, equations of motion, actuators, trim and linearisation."""

from importlib import import_module

from rcam_bench.model.signals import CONTROLS, INPUTS, MEASURED_OUTPUTS, OUTPUTS, STATES, WINDS

# Imported on first use: linearize needs python-control, trim scipy.
_API = {
    "dynamics": "equations",
    "LinearModel": "linearize", "Mode": "linearize", "linearize": "linearize", "Aircraft": "parameters",
    "TrimResult": "trim", "stall_speed": "trim", "trim": "trim",
}


def __getattr__(name):
    if name in _API:
        value = getattr(import_module(f"rcam_bench.model.{_API[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'rcam_bench.model' has no attribute {name!r}")


__all__ = [
    "CONTROLS",
    "INPUTS",
    "MEASURED_OUTPUTS",
    "OUTPUTS",
    "STATES",
    "WINDS",
    "Aircraft",
    "LinearModel",
    "Mode",
    "TrimResult",
    "dynamics",
    "linearize",
    "stall_speed",
    "trim",
]
