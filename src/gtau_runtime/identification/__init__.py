"""Parameter identification of the Gantry-Tau.

    result = gt.identify(model, data, method="ols" | "wls" | "physical", friction=None | "viscous" | ...,
                         parameterization="named" | "barycentric")
    result.params, result.std, result.fit, result.base (expressions), result.report()

``data``: an ``Experiment`` (q, qd, qdd, tau), measurements (t, q, tau) filtered and
differentiated (``Experiment.from_measurements``, ``load_experiment`` for CSV/NPZ), or a
``Regression`` built once with ``regression(model, experiment, friction)``. Base parameters come
from ``structural_base`` (column-pivoted QR, ``base_parameters``). The inertial parameters are the
19 named ones of ``[inertial]`` or the barycentric ones (ten per rigid body, no symmetry assumed).
"""

from gtau_runtime.identification import excitation
from gtau_runtime.identification.base import BaseParameters, base_parameters
from gtau_runtime.identification.data import CUTOFF_HZ, Experiment, load_experiment
from gtau_runtime.identification.estimate import (
    IdentificationResult,
    fit,
    identify,
    physical_margin,
    pseudo_inertias,
    structural_base,
)
from gtau_runtime.identification.regression import COULOMB_VELOCITY, Regression, regression
from gtau_runtime.identification.synthetic import actuator_motion, simulate

__all__ = [
    "COULOMB_VELOCITY",
    "CUTOFF_HZ",
    "BaseParameters",
    "Experiment",
    "IdentificationResult",
    "Regression",
    "actuator_motion",
    "base_parameters",
    "excitation",
    "fit",
    "identify",
    "load_experiment",
    "physical_margin",
    "pseudo_inertias",
    "regression",
    "simulate",
    "structural_base",
]
