"""The RCAM environment: steady wind, Dryden turbulence, the windshear (section 2.3)."""

from rcam_bench.environment.composite import Environment
from rcam_bench.environment.dryden import W20_MODERATE, DrydenTurbulence, intensities, scale_lengths, spectra
from rcam_bench.environment.windshear import Windshear, f_factor, still_air_pass

__all__ = [
    "W20_MODERATE", "DrydenTurbulence", "Environment", "Windshear", "f_factor", "intensities",
    "scale_lengths", "spectra", "still_air_pass",
]
