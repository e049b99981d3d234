"""Parameter identification of the Gantry-Tau.

    result = gt.identify(model, data | [run1, run2, ...], method="ols" | "wls" | "physical",
                         friction=None | "viscous" | ..., known={"ma1": 5.8}, decimate=None,
                         parameterization="named" | "barycentric")
    result.params, result.std, result.fit, result.runs, result.identifiable, result.report()
    result.validate(other_experiment)

``data``: an ``Experiment`` (q, qd, qdd, tau; ``disconnected=True`` for a run with the Tau
structure taken off), measurements (t, q, tau) filtered and differentiated
(``Experiment.from_measurements``, ``load_experiment`` for CSV/NPZ), a ``Regression`` built once
with ``regression(model, experiment, friction)``, or a list of them (one estimate, friction per
kind of run). Base parameters come from ``structural_base`` (column-pivoted QR,
``base_parameters``). The inertial parameters are the named ones (the 19 of ``[inertial]`` and the
actuator masses ma1..ma_n) or the barycentric ones (ten per rigid body, no symmetry assumed, and
the actuator masses).
"""

from gtau_runtime._extras import require

require("identify", "gtau_runtime.identification")

from gtau_runtime.identification import excitation
from gtau_runtime.identification.base import BaseParameters, base_parameters
from gtau_runtime.identification.data import CUTOFF_HZ, Experiment, load_experiment, settling_samples
from gtau_runtime.identification.estimate import (
    IdentificationResult,
    RunFit,
    fit,
    identify,
    parameter_unit,
    physical_margin,
    pseudo_inertias,
    structural_base,
)
from gtau_runtime.identification.regression import COULOMB_VELOCITY, Regression, parallel_filter, regression
from gtau_runtime.identification.synthetic import actuator_motion, simulate

__all__ = [
    "COULOMB_VELOCITY",
    "CUTOFF_HZ",
    "BaseParameters",
    "Experiment",
    "IdentificationResult",
    "Regression",
    "RunFit",
    "actuator_motion",
    "base_parameters",
    "excitation",
    "fit",
    "identify",
    "load_experiment",
    "parallel_filter",
    "parameter_unit",
    "physical_margin",
    "pseudo_inertias",
    "regression",
    "settling_samples",
    "simulate",
    "structural_base",
]
