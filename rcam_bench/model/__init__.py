"""The RCAM plant: parameters, equations of motion, actuators, trim and linearisation."""

from rcam_bench.model.equations import derivatives, evaluate, outputs
from rcam_bench.model.linearize import LinearModel, Mode, linearize
from rcam_bench.model.parameters import Aircraft
from rcam_bench.model.signals import CONTROLS, INPUTS, MEASURED_OUTPUTS, OUTPUTS, STATES, WINDS
from rcam_bench.model.trim import TrimResult, stall_speed, trim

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
    "derivatives",
    "evaluate",
    "linearize",
    "outputs",
    "stall_speed",
    "trim",
]
