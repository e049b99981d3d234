"""The Numba support module (gtau_runtime/support/solvers.py) on its own, against numpy.

The solvers are bound into a namespace as a generated module binds them, here with a small
synthetic machine: two circles' intersection as the "constraints" (the answer known in closed
form), so that Newton, the seeds, the verification and the warm-start rule are checked without
a derived machine.
"""

from __future__ import annotations

import math
import re

import numba
import numpy as np
import pytest
from helpers import descartes_coefficients

from gtau_runtime.support import solvers

RNG = np.random.default_rng(20261215)


@pytest.fixture(scope="module", params=["numba", "python"])
def bound(request) -> dict:
    """The solvers bound to a namespace without a machine (roots and linear algebra only)."""
    return solvers.bind({}, compile=request.param == "numba")


def _largest_root(c: np.ndarray, lo: float, hi: float) -> float:
    roots = np.roots(c[::-1])
    real = roots[np.abs(roots.imag) < 1e-9].real
    inside = real[(real >= lo - 1e-12) & (real <= hi + 1e-12)]
    return float(inside.max()) if inside.size else math.nan


@pytest.mark.parametrize("degree", [2, 4, 6])
def test_root_in_interval_is_the_largest_real_root_numpy_finds(bound, degree):
    root = bound["root_in_interval"]
    for _ in range(40):
        real_roots = RNG.uniform(-1.3, 0.3, size=degree - 2)
        pair = RNG.uniform(-1.0, 1.0, size=2)  # and a complex pair
        c = np.polynomial.polynomial.polyfromroots(real_roots)
        c = np.polynomial.polynomial.polymul(c, [pair[0] ** 2 + pair[1] ** 2 + 0.1, -2 * pair[0], 1.0])
        q = descartes_coefficients(c, -1.0, 0.0)
        expected = _largest_root(c, -1.0, 0.0)
        got = root(tuple(c), tuple(q), -1.0, 0.0, math.nan, math.nan, math.nan)
        if math.isnan(expected):
            assert math.isnan(got)
        else:
            assert got == pytest.approx(expected, abs=1e-9)


def test_root_in_interval_double_root_none_and_candidate(bound):
    root = bound["root_in_interval"]
    c = np.polynomial.polynomial.polyfromroots([-0.5, -0.5, 2.0])  # a double root inside
    assert root(
        tuple(c), tuple(descartes_coefficients(c, -1.0, 0.0)), -1.0, 0.0, 0.0, math.nan, math.nan
    ) == pytest.approx(-0.5, abs=1e-6)
    c = np.polynomial.polynomial.polyfromroots([0.5, 3.0])  # none inside
    assert math.isnan(root(tuple(c), tuple(descartes_coefficients(c, -1.0, 0.0)), -1.0, 0.0, -0.5, math.nan, math.nan))
    c = np.polynomial.polynomial.polyfromroots([-0.25, 3.0])  # one: a converged candidate is taken as it is
    q = tuple(descartes_coefficients(c, -1.0, 0.0))
    assert root(tuple(c), q, -1.0, 0.0, math.nan, -0.2500000001, 1e-12) == -0.2500000001
    assert root(tuple(c), q, -1.0, 0.0, math.nan, -0.3, 0.1) == pytest.approx(-0.25, abs=1e-12)


@pytest.mark.parametrize("m", [1, 3, 6])
def test_solve_in_place_against_numpy(bound, m):
    solve = bound["solve_in_place"]
    for _ in range(20):
        a = RNG.standard_normal((m, m))
        b = RNG.standard_normal(m)
        x = b.copy()
        sign = solve(a.copy(), x)
        np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-9, atol=1e-12)
        assert sign == np.sign(np.linalg.det(a))


def test_solve_in_place_singular_and_nan(bound):
    solve = bound["solve_in_place"]
    a = np.array([[1.0, 2.0], [2.0, 4.0]])
    assert solve(a, np.ones(2)) == 0
    a = np.array([[math.nan, 0.0], [0.0, 1.0]])
    assert solve(a, np.ones(2)) == 0


# -- a synthetic machine: the pose (X, Z, rY) of a point hung from two circles ---------------
#
# Constraint rows 0 and 1: |p - c_k|^2 - q_k^2 with p = (X, Z); row 2: rY - 0.1·X (a third
# coordinate to solve); rows 3..5: zero. Its "inverse kinematics" gives q_k = |p - c_k|
# and rY, and refuses points below the circles' centres (the other assembly).

CENTRES = np.array([[0.0, 0.0], [1.0, 0.0]])


def _synthetic_namespace(compile: bool) -> dict:
    jit = numba.njit if compile else (lambda f: f)

    @jit
    def constraint_residuals(q, pose, residual, jacobian):
        for k in range(6):
            residual[k] = 0.0
            for j in range(3):
                jacobian[k, j] = 0.0
        for k in range(2):
            dx = pose[0] - CENTRES[k, 0]
            dz = pose[1] - CENTRES[k, 1]
            residual[k] = dx * dx + dz * dz - q[k] * q[k]
            jacobian[k, 0] = 2.0 * dx
            jacobian[k, 1] = 2.0 * dz
        residual[2] = pose[2] - 0.1 * pose[0]
        jacobian[2, 0] = -0.1
        jacobian[2, 2] = 1.0
        return 0

    @jit
    def actuator_positions(x, q, ry, extents):
        if not x[1] > 0.0:
            return 7
        for k in range(2):
            q[k] = math.sqrt((x[0] - CENTRES[k, 0]) ** 2 + (x[1] - CENTRES[k, 1]) ** 2)
        ry[0] = 0.1 * x[0]
        return 0

    problem = solvers.FkProblem(
        rows=np.array([0, 1, 2]),
        lower=np.array([-5.0, -5.0, -1.0]),
        upper=np.array([5.0, 5.0, 1.0]),
        seeds=np.array([[0.5, 1.0], [0.5, 3.0]]),
        branch_steps=np.array([0.5, -0.5, 2.0, -2.0]),
        converged=1e-14,
        residual_tolerance=1e-10,
        round_trip_tolerance=1e-8,
        distinct=1e-6,
        max_iterations=50,
        max_halvings=30,
        branch_iterations=30,
        inverse_iterations=3,
        continuation_steps=4,
        tracked=2,
        chunk=8,
        not_converged=1001,
        other_assembly=1002,
    )
    namespace = {"FK": problem, "constraint_residuals": constraint_residuals, "actuator_positions": actuator_positions}
    return solvers.bind(namespace, compile=compile)


@pytest.fixture(scope="module", params=["numba", "python"])
def machine(request) -> dict:
    return _synthetic_namespace(request.param == "numba")


def _exact_pose(q: np.ndarray) -> np.ndarray:
    """The intersection above the centres, in closed form."""
    x = (q[0] ** 2 - q[1] ** 2 + 1.0) / 2.0
    return np.array([x, math.sqrt(q[0] ** 2 - x**2), 0.1 * x])


def _actuators(x: float, z: float) -> np.ndarray:
    return np.array([math.hypot(x, z), math.hypot(x - 1.0, z)])


def test_cold_solve_finds_the_pose_above_and_flags_the_mirror(machine):
    q = _actuators(0.3, 0.8)
    pose = np.full(3, math.nan)
    status, iterations, ambiguous = machine["solve"](q, pose, machine["workspace"](), machine["branch_workspace"]())
    assert status == 0 and iterations > 0
    np.testing.assert_allclose(pose, _exact_pose(q), atol=1e-12)
    assert not ambiguous  # the mirror image below the centres is another assembly, refused


def test_unreachable_q_fails_with_nan_and_the_status(machine):
    q = np.array([0.2, 0.2])  # the circles do not meet
    pose = np.full(3, math.nan)
    status, _, _ = machine["solve"](q, pose, machine["workspace"](), machine["branch_workspace"]())
    assert status in (1001, 1002) and np.isnan(pose).all()
    pose = np.full(3, math.nan)
    q = np.array([math.nan, 1.0])
    status, _, _ = machine["solve"](q, pose, machine["workspace"](), machine["branch_workspace"]())
    assert status != 0 and np.isnan(pose).all()


def _batch(machine: dict, compile: bool):
    solve = machine["solve"]

    def sample(i, args, pose, work, extra):
        q, iterations = args
        status, total, _ = solve(q[i], pose, work, extra)
        iterations[i] = total
        return status

    def stands(i, args, warm_iterations):
        args[1][i] = warm_iterations

    if compile:
        sample, stands = numba.njit(sample), numba.njit(stands)
    return solvers.batch_functions(machine, sample, stands, compile=compile)


@pytest.mark.parametrize("warm", [True, False])
def test_chunks_in_any_order_give_the_bits_of_one_pass(machine, warm):
    compile = isinstance(machine["solve"], numba.core.registry.CPUDispatcher)
    run_chunk, rejoin_pass, run_batch = _batch(machine, compile)
    n = 30  # four chunks of 8, the last short
    t = np.linspace(0.0, 1.0, n)
    q = np.array([_actuators(0.2 + 0.5 * s, 0.6 + 0.3 * s) for s in t])
    one_pass = np.full((n, 3), math.nan)
    status_one, iterations_one = np.empty(n, np.int32), np.empty(n, np.int64)
    run_batch(q, (q, iterations_one), one_pass, status_one, warm)
    reversed_chunks = np.full((n, 3), math.nan)
    status_rev, iterations_rev = np.empty(n, np.int32), np.empty(n, np.int64)
    for c in reversed(range(4)):  # as threads might finish them
        run_chunk((q, iterations_rev), reversed_chunks, status_rev, warm, c)
    rejoin_pass(q, (q, iterations_rev), reversed_chunks, status_rev, warm)
    assert (status_one == 0).all()
    np.testing.assert_array_equal(one_pass, reversed_chunks)
    np.testing.assert_array_equal(iterations_one, iterations_rev)
    np.testing.assert_allclose(one_pass, np.array([_exact_pose(qi) for qi in q]), atol=1e-12)
    if warm:  # every sample after the first started from its predecessor: few iterations
        assert iterations_one[1:].max() < iterations_one[0]


def test_bind_refuses_a_name_the_namespace_defines():
    with pytest.raises(ValueError, match="'solve'"):
        solvers.bind({"solve": None}, compile=False)


def _ulps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The distance of finite doubles in units in the last place (their ranks as ordered integers)."""

    def rank(v: np.ndarray) -> np.ndarray:
        bits = np.asarray(v, dtype=np.float64).view(np.int64)
        return np.where(bits < 0, -(bits & 0x7FFFFFFFFFFFFFFF), bits)

    return np.abs(rank(a) - rank(b))


def test_pi_2_parts_sum_to_pi_2_and_their_products_with_a_quarter_turn_count_are_exact():
    mpmath = pytest.importorskip("mpmath")
    mpmath.mp.prec = 200
    high, mid, low = (mpmath.mpf(p) for p in solvers.PI_2_PARTS)
    assert abs(high + mid + low - mpmath.pi / 2) < mpmath.mpf(2) ** -118
    turns = solvers.VECTOR_TRIG_BOUND * 2 / math.pi + 1
    for part in solvers.PI_2_PARTS[:2]:
        mantissa, _ = math.frexp(part)
        assert (mantissa * 2**33).is_integer() and turns * 2**33 < 2**53  # k·part exact


def test_vector_cos_and_sin_are_within_one_ulp_of_math(bound):
    """On arguments up to the bound (uniform, tiny, and next to multiples of pi/4 and pi/2, where
    the reduction cancels most), to 1 ulp of libm's; the sign of zero kept by sin; NaN for
    non-finite arguments."""
    vector_cos, vector_sin = bound["vector_cos"], bound["vector_sin"]
    bound_ = solvers.VECTOR_TRIG_BOUND
    turns = int(bound_ * 4 / math.pi)
    quarters = np.concatenate([np.arange(-turns, turns, 997), np.arange(-100, 101)]) * (math.pi / 4)
    x = np.concatenate(
        [
            RNG.uniform(-bound_, bound_, 4000),
            RNG.uniform(-4.0, 4.0, 4000),
            10.0 ** RNG.uniform(-300, 0, 500) * RNG.choice([-1.0, 1.0], 500),
            np.nextafter(quarters, np.inf),
            np.nextafter(quarters, -np.inf),
            [bound_, -bound_, math.pi / 2, -math.pi, 5e-324],
        ]
    )
    x = x[np.abs(x) <= bound_]
    for name, vector, exact in (("cos", vector_cos, math.cos), ("sin", vector_sin, math.sin)):
        got = np.array([vector(v) for v in x])
        expected = np.array([exact(v) for v in x])
        worst = int(np.argmax(_ulps(got, expected)))
        assert _ulps(got, expected).max() <= 1, f"{name}({x[worst]!r}) = {got[worst]!r}, math: {expected[worst]!r}"
    assert math.copysign(1.0, vector_sin(-0.0)) == -1.0 and vector_cos(-0.0) == 1.0
    with np.errstate(invalid="ignore"):  # inf - inf in the reduction (Python floats of numpy's)
        for v in (math.nan, math.inf, -math.inf):
            assert math.isnan(vector_cos(v)) and math.isnan(vector_sin(v))


@pytest.mark.skipif(not solvers.X86, reason="reads x86-64 assembly")
def test_a_loop_over_vector_cos_and_sin_is_vectorized():
    """Their only purpose: a loop that calls them compiles to packed FMAs (AVX2 or wider), with no
    call of libm's cos or sin."""
    namespace = solvers.bind({})
    vector_cos, vector_sin = namespace["vector_cos"], namespace["vector_sin"]

    @numba.njit(nogil=True, error_model="numpy", fastmath={"contract"})
    def table(x, out):
        for j in range(x.shape[0]):
            out[0, j] = vector_cos(x[j])
            out[1, j] = vector_sin(x[j])

    table(np.zeros(8), np.empty((2, 8)))
    assembly = table.inspect_asm(table.signatures[0])
    if not re.search(r"%ymm", assembly):
        pytest.skip("this CPU has no AVX")
    assert len(re.findall(r"vfmadd\w*pd\s[^\n]*%[yz]mm", assembly)) >= 20
    assert not re.search(r"call\w*\s+[^\n]*\b(cos|sin)\b", assembly)
