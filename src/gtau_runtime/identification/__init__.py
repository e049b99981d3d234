"""Parameter identification (issue 5, in progress): so far the identifiability analysis.

``base_parameters(phi, names)`` reduces a stacked regressor to its base parameters (rank,
parameters identifiable alone, combinations, parameters with no effect).
"""

from gtau_runtime.identification.base import BaseParameters, base_parameters

__all__ = ["BaseParameters", "base_parameters"]
