"""Base parameters by column-pivoted QR, checked by SVD and by rebuilding the regressor."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import random_motion

from gtau_runtime.identification import base_parameters


def test_known_dependencies_are_found():
    rng = np.random.default_rng(0)
    a = rng.standard_normal((200, 4))
    phi = np.column_stack([a[:, 0], a[:, 1], 2 * a[:, 0] - 0.5 * a[:, 1], a[:, 2], np.zeros(200), 1e3 * a[:, 3]])
    names = ["a", "b", "c", "d", "e", "f"]
    base = base_parameters(phi, names)
    assert base.rank == 4 == np.linalg.matrix_rank(phi)
    assert base.no_effect == ("e",)
    assert set(base.identifiable_alone) == {"d", "f"}
    assert set(base.in_combinations) == {"a", "b", "c"}
    theta = rng.standard_normal(6)
    assert np.allclose(base.reduce(phi) @ base.values(theta), phi @ theta, rtol=1e-12, atol=1e-10)
    assert len(base.expressions()) == 4


def test_regressor_is_rebuilt_from_its_base(machine):
    x, xd, xdd = random_motion(machine, 400, seed=12)
    phi = machine.regressor(x, xd, xdd).reshape(-1, len(machine.params))
    base = base_parameters(phi, list(machine.params))
    assert base.rank == np.linalg.matrix_rank(phi)  # the SVD's count agrees with the QR's
    if base.dependent:
        rebuilt = phi[:, list(base.base)] @ base.combination
        assert np.abs(rebuilt - phi[:, list(base.dependent)]).max() < 1e-9 * np.abs(phi).max()
    assert np.abs(phi[:, list(base.zero)]).max(initial=0.0) == 0.0
    theta = machine.parameter_vector()
    assert np.allclose(base.reduce(phi) @ base.values(theta), phi @ theta, rtol=1e-12, atol=1e-9)


def test_barycentric_regressor_is_rebuilt_from_its_base(machine_c):
    """The same for the ten-per-body parameterization (C backend)."""
    x, xd, xdd = random_motion(machine_c, 400, seed=13)
    names = list(machine_c.barycentric_params)
    phi = machine_c.regressor(x, xd, xdd, parameterization="barycentric").reshape(-1, len(names))
    base = base_parameters(phi, names)
    assert base.rank == np.linalg.matrix_rank(phi) == (39 if machine_c.dof == 3 else 71)
    rebuilt = phi[:, list(base.base)] @ base.combination
    assert np.abs(rebuilt - phi[:, list(base.dependent)]).max() < 1e-9 * np.abs(phi).max()
    if machine_c.dof == 3:  # the platform turns about Y only: what needs another rotation is unseen
        expected = ("platform_my", "platform_Ixx", "platform_Ixy", "platform_Ixz", "platform_Iyz", "platform_Izz")
        assert base.no_effect == expected
    else:
        assert base.no_effect == ()


def test_the_3dof_machine_cannot_see_three_platform_parameters(gantry3):
    x, xd, xdd = random_motion(gantry3, 400, seed=2)
    base = base_parameters(gantry3.regressor(x, xd, xdd), list(gantry3.params))
    assert base.no_effect == ("mpcy", "Ipxx", "Ipzz")  # the platform turns about Y only
    assert base.rank == 16


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="names: 2 names for 3 regressor columns"):
        base_parameters(np.ones((4, 3)), ["a", "b"])
    with pytest.raises(ValueError, match="phi: every regressor column is zero"):
        base_parameters(np.zeros((4, 3)), ["a", "b", "c"])
    with pytest.raises(ValueError, match="phi: the regressor has non-finite entries"):
        base_parameters(np.full((4, 3), np.nan), ["a", "b", "c"])
