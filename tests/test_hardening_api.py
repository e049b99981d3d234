"""Hardening of the public API's input handling (issue 13): one test per finding, each a
``ValueError`` naming the argument where there was another exception, numpy's own message, a
silently accepted value or a non-finite result (``tests/test_properties.py`` found most)."""

from __future__ import annotations

import numpy as np
import pytest

import gtau_runtime as gt

POSE = np.array([1.0, 0.3, 1.0])
ZERO = np.zeros(3)


@pytest.fixture(scope="module", params=["numba", "c"])
def gantry3(request) -> gt.Gantry3:
    return gt.Gantry3(backend=request.param)


def test_barycentric_overflow_raises_naming_the_sample(gantry3):
    """Φ_b·θ_b overflowed to ±inf and was returned (the named kernel's path raised)."""
    with pytest.raises(ValueError, match=r"^x: sample 0: non-finite tau"):
        gantry3.inverse_dynamics(POSE, ZERO, ZERO, params={"platform_m": 1e308}, parameterization="barycentric")
    x = np.tile(POSE, (3, 1))
    theta = np.full(len(gantry3.barycentric_params), 1e308)
    with pytest.raises(ValueError, match=r"^x: sample 0: non-finite tau"):
        gantry3.inverse_dynamics(x, x * 0, x * 0, params=theta, parameterization="barycentric")


def test_ragged_list_names_the_argument(gantry3):
    """numpy's "inhomogeneous shape" ValueError, naming nothing."""
    with pytest.raises(ValueError, match=r"^x: expected shape \(3,\) or \(N, 3\) with N >= 1, got a ragged"):
        gantry3.inverse_kinematics([[1.0, 0.3, 1.0], [1.0, 0.3]])
    with pytest.raises(ValueError, match=r"^xd: expected shape .* got a ragged"):
        gantry3.inverse_dynamics(POSE, [0.0, [0.0], 0.0], ZERO)
    with pytest.raises(ValueError, match=r"^params: expected a mapping or 22 real numbers, got a ragged"):
        gantry3.inverse_dynamics(POSE, ZERO, ZERO, params=[1.0, [2.0]] + [1.0] * 20)


def test_none_parameter_value_names_the_parameter(gantry3):
    """``params={"mp": None}``: a TypeError from float()."""
    with pytest.raises(ValueError, match=r"^params: mp must be a real number, got NoneType None"):
        gantry3.inverse_dynamics(POSE, ZERO, ZERO, params={"mp": None})


def test_complex_parameter_value_names_the_parameter(gantry3):
    """``params={"mp": 1+1j}``: a TypeError from float()."""
    with pytest.raises(ValueError, match=r"^params: mp must be a real number, got complex"):
        gantry3.inverse_dynamics(POSE, ZERO, ZERO, params={"mp": 1 + 1j})


def test_string_parameter_value_is_refused(gantry3):
    """A string: "could not convert string to float" naming nothing, or silently parsed ("12.5")."""
    for text in ("abc", "12.5"):
        with pytest.raises(ValueError, match=r"^params: mp must be a real number, got str"):
            gantry3.inverse_dynamics(POSE, ZERO, ZERO, params={"mp": text})


def test_array_parameter_value_is_refused(gantry3):
    """An array for one parameter's value: a TypeError from float(); a 0-d array is a number."""
    for value in (np.ones((1, 1)), np.ones(2)):
        with pytest.raises(ValueError, match=r"^params: mp must be a real number, got ndarray"):
            gantry3.inverse_dynamics(POSE, ZERO, ZERO, params={"mp": value})
    expected = gantry3.inverse_dynamics(POSE, ZERO, ZERO, params={"mp": 12.5})
    assert np.array_equal(gantry3.inverse_dynamics(POSE, ZERO, ZERO, params={"mp": np.array(12.5)}), expected)


def test_other_non_numbers_as_parameter_values(gantry3):
    """An int beyond the float range (OverflowError), a datetime or any object (TypeError), a
    bool (silently 1.0)."""
    with pytest.raises(ValueError, match=r"^params: mp is not finite"):
        gantry3.inverse_dynamics(POSE, ZERO, ZERO, params={"mp": 10**400})
    for value in (np.datetime64(1, "s"), object(), True):
        with pytest.raises(ValueError, match=r"^params: mp must be a real number"):
            gantry3.inverse_dynamics(POSE, ZERO, ZERO, params={"mp": value})


def test_batch_where_one_sample_is_expected_says_so(gantry3):
    """x one sample, xd a batch of one (or the other way round): the message quoted the converted
    shapes, "xd: shape (1, 3) must match x's (1, 3)"."""
    with pytest.raises(ValueError, match=r"^xd: shape \(1, 3\) must match x's \(3,\)$"):
        gantry3.coriolis_matrix(POSE, POSE[None] * 0)
    with pytest.raises(ValueError, match=r"^xd: shape \(3,\) must match x's \(1, 3\)$"):
        gantry3.dynamics_terms(POSE[None], ZERO)


def test_flags_must_be_true_or_false(gantry3):
    """``warm_start=np.array([True, False])`` raised a SystemError from Numba, an int compiled the
    kernels anew; ``full="no"`` counted as True; ``full=array`` raised numpy's "truth value"."""
    q = gantry3.inverse_kinematics(POSE)
    for value in (np.array([True, False]), 1, "yes", None):
        with pytest.raises(ValueError, match=r"^warm_start: expected True or False"):
            gantry3.forward_kinematics(q, warm_start=value)
        with pytest.raises(ValueError, match=r"^full: expected True or False"):
            gantry3.inverse_kinematics(POSE, full=value)
    with pytest.raises(ValueError, match=r"^warm_start: expected True or False"):
        gantry3.inverse_dynamics_joint(q, ZERO, ZERO, warm_start=0)
    assert gantry3.forward_kinematics(q, warm_start=np.bool_(False)) == pytest.approx(POSE, abs=1e-12)


def test_options_must_be_strings(gantry3):
    """``errors=np.array(["raise"])`` was accepted, two of them raised numpy's "truth value";
    a list as backend raised a TypeError (unhashable)."""
    with pytest.raises(ValueError, match=r"^errors: expected 'raise' or 'mask', got array"):
        gantry3.inverse_kinematics(POSE, errors=np.array(["raise"]))
    with pytest.raises(ValueError, match=r"^errors: expected 'raise' or 'mask'"):
        gantry3.forward_kinematics(POSE, errors=np.array(["raise", "mask"]))
    with pytest.raises(ValueError, match=r"^parameterization: expected 'named' or 'barycentric'"):
        gantry3.inverse_dynamics(POSE, ZERO, ZERO, parameterization=np.array(["named"]))
    with pytest.raises(ValueError, match=r"^space: expected 'task' or 'actuator'"):
        gantry3.mass_matrix(POSE, space=np.array(["task"]))
    with pytest.raises(ValueError, match=r"^backend: expected one of numba, c"):
        gt.Gantry3(backend=["c"])


def test_long_double_parameters_beyond_float64(gantry3):
    """Finite as long double, inf as float64: the vector passed the check, the kernel's result was
    refused as "x: ... non-finite tau"."""
    theta = gantry3.parameter_vector().astype(np.longdouble)
    if np.finfo(np.longdouble).max <= np.finfo(np.float64).max:
        pytest.skip("long double is float64 here")
    theta[0] = np.longdouble("1e400")
    with pytest.raises(ValueError, match=r"^params: entry 0 is not finite"):
        gantry3.inverse_dynamics(POSE, ZERO, ZERO, params=theta)


def test_masked_entries_are_refused(gantry3):
    """A masked array's hidden values were used as if given."""
    x = np.ma.masked_array(np.tile(POSE, (2, 1)), mask=[[False] * 3, [False, True, False]])
    with pytest.raises(ValueError, match=r"^x: entry \(1, 1\) is masked"):
        gantry3.inverse_kinematics(x)
    assert gantry3.inverse_kinematics(np.ma.masked_array(POSE)).shape == (3,)


def test_forward_dynamics_refuses_a_numerically_singular_mass_matrix():
    """Inconsistent parameters (a carriage of 1e20 kg beside a platform of a few kg): the C kernel
    found an exactly zero pivot and refused, the Numba one (fused multiply-adds) returned rounding
    noise. Both refuse now, and agree where M is well conditioned."""
    numba_machine, c_machine = gt.Gantry3(), gt.Gantry3(backend="c")
    for machine in (numba_machine, c_machine):
        with pytest.raises(ValueError, match=r"^x: sample 0 cannot be handled: mass matrix numerically singular"):
            machine.forward_dynamics(POSE, ZERO, ZERO, params={"ma1": 1e20})
    a = numba_machine.forward_dynamics(POSE, ZERO, ZERO, params={"ma1": 5.0})
    b = c_machine.forward_dynamics(POSE, ZERO, ZERO, params={"ma1": 5.0})
    assert np.abs(a - b).max() <= 1e-12 * np.abs(a).max()


def test_read_only_arrays_do_not_compile_the_kernels_again(gantry3):
    """A read-only input (np.load(..., mmap_mode="r"), a broadcast view) was handed to Numba as
    it was: a new compilation of every kernel it reached, for its read-only array type."""
    x = np.tile(POSE, (4, 1))
    expected = gantry3.inverse_dynamics(x, x * 0.1, x * 0.2)
    frozen = [a.copy() for a in (x, x * 0.1, x * 0.2)]
    for a in frozen:
        a.setflags(write=False)
    assert np.array_equal(gantry3.inverse_dynamics(*frozen), expected)
    signatures = gantry3.numba_kernels.inverse_dynamics_batch.signatures
    assert all(getattr(t, "mutable", True) for signature in signatures for t in signature)
