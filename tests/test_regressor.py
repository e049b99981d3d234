"""The regressor: Γ = Φ·θ for any θ, and Φ is the derivative of Γ with respect to θ."""

from __future__ import annotations

import numpy as np
from helpers import random_motion, random_parameters


def test_regressor_times_theta_is_inverse_dynamics(machine):
    x, xd, xdd = random_motion(machine, 500, seed=21)
    phi = machine.regressor(x, xd, xdd)
    assert phi.shape == (500, machine.dof, len(machine.params))
    for seed in range(5):
        theta = random_parameters(machine, seed)
        tau = machine.inverse_dynamics(x, xd, xdd, params=theta)
        error = np.abs(phi @ theta - tau).max() / np.abs(tau).max()
        assert error < 1e-12, f"seed {seed}: relative error {error:.2e}"


def test_regressor_columns_are_unit_parameter_responses(machine):
    """Column p of Φ is Γ for θ = e_p (the model is linear in θ, with no constant part)."""
    x, xd, xdd = random_motion(machine, 50, seed=22)
    phi = machine.regressor(x, xd, xdd)
    names = list(machine.params)
    for p in (0, 5, 11, 18):
        theta = np.zeros(len(names))
        theta[p] = 1.0
        np.testing.assert_allclose(
            machine.inverse_dynamics(x, xd, xdd, params=theta), phi[:, :, p], atol=1e-12, err_msg=names[p]
        )


def test_params_mapping_overrides_nominal(gantry3):
    x, xd, xdd = random_motion(gantry3, 20, seed=23)
    theta = gantry3.parameter_vector()
    theta[list(gantry3.params).index("mp")] = 20.0
    by_name = gantry3.inverse_dynamics(x, xd, xdd, params={"mp": 20.0})
    np.testing.assert_array_equal(by_name, gantry3.inverse_dynamics(x, xd, xdd, params=theta))
    assert not np.allclose(by_name, gantry3.inverse_dynamics(x, xd, xdd))
    assert list(gantry3.params)[:3] == ["mp", "mpcx", "mpcy"] and gantry3.params["mp"] == 11.79
