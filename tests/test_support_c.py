"""gtau_solvers.h, the solvers every generated C library includes, on its own and in the machines.

A small harness (written here, compiled with the runtime's C flags, loaded with ctypes) includes
the header and exposes its pieces: the polynomial root isolation and Gaussian elimination,
checked against numpy (np.roots, np.linalg.solve, the sign of np.linalg.det) and known roots;
the forward-kinematics solver on two synthetic problems with closed-form solutions (two circles
meeting; a parabola pair with two poses of one q, across a singularity), checked against the
closed forms, scipy and numpy, and its batch rule (chunks, cold chunk starts, the rejoin pass)
against a re-implementation in Python of the Numba batch's rule over single-sample solves. The
harness also runs under AddressSanitizer and UndefinedBehaviorSanitizer. Last, the machines' C
and Numba forward kinematics (and a joint-space composite) over several chunks, through the
public API, sample for sample.
"""

from __future__ import annotations

import ctypes
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
import scipy.optimize
from helpers import descartes_coefficients
from numpy.polynomial import polynomial as P

import gtau_runtime as gt
from gtau_runtime import _generated
from gtau_runtime._generated import SOLVERS_HEADER, SUPPORT_DIR

A, B = 1.0, 1.5
"""The circle problem: a link of length A from the carriage at (q, 0) and one of length B from
the origin meet at the pose (x, y); the machine's assembly mode is y > 0 with the carriage ahead
of the joint (q > x)."""
NOT_CONVERGED, OTHER_ASSEMBLY, CALLBACK_STATUS = 101, 102, 7

HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include "gtau_solvers.h"

/* Problem 0, two circles: r0 = |z - (q, 0)|^2 - A^2, r1 = |z|^2 - B^2 (solved), r2 = r0 - r1
 * (checked); the inverse kinematics takes y > 0 and the carriage ahead (q = x + sqrt(A^2 - y^2)). */
static int circle_residuals(const double *q, const double *z, double *r, double *jac)
{
    const double dx = z[0] - q[0];
    r[0] = dx * dx + z[1] * z[1] - A * A;
    r[1] = z[0] * z[0] + z[1] * z[1] - B * B;
    r[2] = r[0] - r[1];
    jac[0] = 2.0 * dx, jac[1] = 2.0 * z[1];
    jac[2] = 2.0 * z[0], jac[3] = 2.0 * z[1];
    jac[4] = jac[0] - jac[2], jac[5] = jac[1] - jac[3];
    return 0;
}
static int circle_inverse(const double *x, double *q, double *ry, double *extents)
{
    if (!(B * B - x[0] * x[0] > 0.0)) return 1;
    const double y = sqrt(B * B - x[0] * x[0]);
    if (!(A * A - y * y >= 0.0)) return 2;
    q[0] = x[0] + sqrt(A * A - y * y);
    ry[0] = y;
    extents[0] = x[0] - q[0], extents[1] = x[0], extents[2] = 0.0;
    return 0;
}
/* Problem 1, a parabola pair: r0 = q - x^2 - y, r1 = y - x^2; the inverse kinematics y = x^2,
 * q = 2 x^2 holds for both x = +-sqrt(q/2): two poses of one q, det(dr/dz) = -4x between them. */
static int parabola_residuals(const double *q, const double *z, double *r, double *jac)
{
    r[0] = q[0] - z[0] * z[0] - z[1];
    r[1] = z[1] - z[0] * z[0];
    jac[0] = -2.0 * z[0], jac[1] = -1.0, jac[2] = -2.0 * z[0], jac[3] = 1.0;
    return 0;
}
static int parabola_inverse(const double *x, double *q, double *ry, double *extents)
{
    ry[0] = x[0] * x[0];
    q[0] = 2.0 * x[0] * x[0];
    extents[0] = x[0], extents[1] = 0.0;
    return 0;
}

static const int rows[] = {0, 1};
static const double circle_lower[] = {-2.0, -2.0}, circle_upper[] = {3.0, 2.0};
static const double parabola_lower[] = {-1.0, -1.0}, parabola_upper[] = {1.0, 1.0};
/* the circle's seeds: the first has no pose (|x| < sqrt(B^2 - A^2)), the rest do */
static const double circle_seeds[] = {0.5, 1.3, -1.3, 1.45}, parabola_seeds[] = {0.5, -0.5};
static const double steps[] = {0.1, -0.1, 0.3, -0.3, 0.6, -0.6};
static const gtau_fk_problem problems[2] = {
    {.m = 2, .n = 1, .links = 3, .rows = rows, .lower = circle_lower, .upper = circle_upper, .n_seeds = 4,
     .seeds = circle_seeds, .n_branch_steps = 6, .branch_steps = steps, .converged = 1e-14,
     .residual_tolerance = 1e-12, .round_trip_tolerance = 1e-8, .distinct = 1e-6, .max_iterations = 40,
     .max_halvings = 30, .branch_iterations = 15, .inverse_iterations = 8, .continuation_steps = 8, .tracked = 1,
     .chunk = 1024, .not_converged = NOT_CONVERGED, .other_assembly = OTHER_ASSEMBLY,
     .residuals = circle_residuals, .actuator_positions = circle_inverse},
    {.m = 2, .n = 1, .links = 2, .rows = rows, .lower = parabola_lower, .upper = parabola_upper, .n_seeds = 2,
     .seeds = parabola_seeds, .n_branch_steps = 6, .branch_steps = steps, .converged = 1e-14,
     .residual_tolerance = 1e-12, .round_trip_tolerance = 1e-8, .distinct = 1e-6, .max_iterations = 40,
     .max_halvings = 30, .branch_iterations = 15, .inverse_iterations = 8, .continuation_steps = 8, .tracked = 1,
     .chunk = 1024, .not_converged = NOT_CONVERGED, .other_assembly = OTHER_ASSEMBLY,
     .residuals = parabola_residuals, .actuator_positions = parabola_inverse},
};

double h_root_in_interval(int n, const double *c, const double *q, double lo, double hi, double guess,
                          double candidate, double step)
{
    return gtau_root_in_interval(n, c, q, lo, hi, guess, candidate, step);
}
int h_descartes_count(int n, const double *c, double a, double b) { return gtau_descartes_count(n, c, a, b); }
int h_solve_in_place(int m, double *a, double *b) { return gtau_solve_in_place(m, a, b); }
double h_clamp(double x, double lo, double hi) { return gtau_clamp(x, lo, hi); }
int h_newton(int k, const double *q, double *pose, double *residual, int max_iterations, int *iterations, int *aspect)
{
    double jacobian[GTAU_FK_MAX * GTAU_FK_MAX];
    return gtau_fk_newton(&problems[k], q, pose, residual, jacobian, max_iterations, iterations, aspect);
}
int h_aspect(int k, const double *q, const double *pose) { return gtau_fk_aspect(&problems[k], q, pose); }
int h_least_singular_direction(int k, const double *q, const double *pose, double *v)
{
    double residual[GTAU_FK_MAX], jacobian[GTAU_FK_MAX * GTAU_FK_MAX];
    problems[k].residuals(q, pose, residual, jacobian);
    return gtau_fk_least_singular_direction(&problems[k], jacobian, v);
}
int h_solve(int k, const double *q, double *pose, double *residual, int *iterations, int *ambiguous)
{
    return gtau_fk_solve(&problems[k], q, pose, residual, iterations, ambiguous);
}
/* The callback of a composite: out[i] = 10 x, status CALLBACK_STATUS where x < -0.25. */
static int then(void *context, size_t i, const double *pose)
{
    ((double *)context)[i] = 10.0 * pose[0];
    return pose[0] < -0.25 ? CALLBACK_STATUS : 0;
}
size_t h_batch(int k, size_t chunk, size_t n, const double *q, double *pose, double *residual, double *iterations,
               double *ambiguous, int warm, int *status, double *out)
{
    gtau_fk_problem problem = problems[k];
    problem.chunk = chunk;
    return gtau_fk_batch(&problem, n, q, pose, residual, iterations, ambiguous, warm, status, out ? then : NULL, out);
}

#ifdef HARNESS_MAIN
/* Every piece on ordinary and hostile values, batches over several chunks. */
int main(void)
{
    static const double hostile[] = {0.3, -0.2, 0.08, NAN, INFINITY, -INFINITY, 1e308, 4.9e-324, -0.0, 2.0, 0.5};
    enum { H = sizeof hostile / sizeof hostile[0], N = 37 };
    double q[N], pose[2 * N], residual[3 * N], iterations[N], ambiguous[N], out[N], a[16], b[4], c[6], d[6];
    int status[N];
    long sum = 0;
    for (int round = 0; round < 64; ++round) {
        for (int i = 0; i < N; ++i) q[i] = round % 2 ? hostile[(i * 7 + round) % H] : 0.02 + 0.002 * i;
        for (int k = 0; k < 2; ++k)
            for (size_t chunk = 1; chunk <= 8; chunk += 3) {
                pose[0] = round % 3 ? hostile[round % H] : NAN;
                pose[1] = 0.1;
                sum += (long)h_batch(k, chunk, N, q, pose, round % 4 ? residual : NULL, iterations,
                                     round % 5 ? ambiguous : NULL, round % 2, status, round % 3 ? out : NULL);
            }
        for (int i = 0; i < 16; ++i) a[i] = hostile[(i + round) % H];
        for (int i = 0; i < 4; ++i) b[i] = hostile[(3 * i + round) % H];
        sum += h_solve_in_place(1 + round % 4, a, b);
        for (int i = 0; i < 6; ++i) c[i] = hostile[(i * 5 + round) % H], d[i] = hostile[(i + 2 * round) % H];
        const double r = h_root_in_interval(1 + round % 5, c, d, -1.0, 1.0, hostile[round % H], 0.5, 1e-9);
        sum += r == r;
    }
    printf("%ld\n", sum);
    return 0;
}
#endif
"""


def _compiler() -> str:
    try:
        return _generated.compiler()
    except RuntimeError:
        pytest.fail("no C compiler on this machine: the C solvers cannot be checked")


def _source(folder: Path) -> Path:
    source = folder / "harness.c"
    defines = f"#define A {A!r}\n#define B {B!r}\n#define NOT_CONVERGED {NOT_CONVERGED}\n"
    defines += f"#define OTHER_ASSEMBLY {OTHER_ASSEMBLY}\n#define CALLBACK_STATUS {CALLBACK_STATUS}\n"
    source.write_text(defines + HARNESS)
    return source


D = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
I32 = np.ctypeslib.ndpointer(dtype=np.int32, flags="C_CONTIGUOUS")
IP = ctypes.POINTER(ctypes.c_int)


@pytest.fixture(scope="module")
def h(tmp_path_factory):
    """The harness as a shared library, compiled as the runtime compiles a machine's kernels
    (``c_flags``, the support folder on the include path), strict warnings on."""
    folder = tmp_path_factory.mktemp("support_c")
    cc = _compiler()
    library = folder / "libharness.so"
    flags = [*_generated.c_flags(cc), "-Wall", "-Wextra", "-pedantic", "-Werror"]
    command = [cc, *flags, "-I", str(SUPPORT_DIR), str(_source(folder)), "-o", str(library), "-lm"]
    built = subprocess.run(command, capture_output=True, text=True)
    assert built.returncode == 0, built.stderr
    lib = ctypes.CDLL(str(library))
    c_double, c_int, c_size, c_void = ctypes.c_double, ctypes.c_int, ctypes.c_size_t, ctypes.c_void_p
    signatures = {
        "h_root_in_interval": (c_double, [c_int, D, D, c_double, c_double, c_double, c_double, c_double]),
        "h_descartes_count": (c_int, [c_int, D, c_double, c_double]),
        "h_solve_in_place": (c_int, [c_int, D, D]),
        "h_clamp": (c_double, [c_double, c_double, c_double]),
        "h_newton": (c_int, [c_int, D, D, D, c_int, IP, IP]),
        "h_aspect": (c_int, [c_int, D, D]),
        "h_least_singular_direction": (c_int, [c_int, D, D, D]),
        "h_solve": (c_int, [c_int, D, D, D, IP, IP]),
        "h_batch": (c_size, [c_int, c_size, c_size, D, D, c_void, D, c_void, c_int, I32, c_void]),
    }
    for name, (restype, argtypes) in signatures.items():
        function = getattr(lib, name)
        function.restype, function.argtypes = restype, argtypes
    return lib


# -- polynomial roots -----------------------------------------------------------------------------
def _root(h, c, lo, hi, guess=math.nan, candidate=math.nan, step=math.nan) -> float:
    c = np.ascontiguousarray(c, dtype=np.float64)
    q = np.ascontiguousarray(descartes_coefficients(c, lo, hi))
    return h.h_root_in_interval(len(c) - 1, c, q, lo, hi, guess, candidate, step)


def _from_roots(roots) -> np.ndarray:
    """Ascending real coefficients of prod (x - r) (complex roots in conjugate pairs)."""
    return np.real(P.polyfromroots(roots))


def test_largest_root_in_the_interval(h):
    """Known roots (real and complex pairs, degree 1-8): the largest real root inside, to 1e-10,
    as numpy's np.roots finds it; NaN when none is inside; a guess (NaN included) changes
    nothing but speed."""
    rng = np.random.default_rng(3)
    for trial in range(300):
        real = rng.uniform(-2.0, 2.0, rng.integers(0, 5))
        n_pairs = rng.integers(0, 3)
        pairs = rng.uniform(-2.0, 2.0, n_pairs) + 1j * rng.uniform(0.2, 1.0, n_pairs)
        roots = np.concatenate([real, pairs, pairs.conj()])
        if len(roots) == 0 or (len(real) > 1 and np.diff(np.sort(real)).min() < 0.1):
            continue  # clustered roots: see test_root_special_cases
        c = _from_roots(roots) * rng.uniform(0.5, 3.0) * rng.choice([-1.0, 1.0])
        lo, hi = np.sort(rng.uniform(-2.5, 2.5, 2))
        if len(real) and np.abs(real[:, None] - [lo, hi]).min() < 1e-3:
            continue  # not a root within rounding of an end
        inside = real[(real >= lo) & (real <= hi)]
        found = _root(h, c, lo, hi)
        numpy_roots = np.roots(c[::-1])
        real_roots = numpy_roots.real[abs(numpy_roots.imag) < 1e-7]
        numpy_inside = real_roots[(real_roots >= lo) & (real_roots <= hi)]
        if len(inside) == 0:
            assert math.isnan(found), (trial, roots, lo, hi, found)
            assert len(numpy_inside) == 0
        else:
            assert abs(found - inside.max()) < 1e-10, (trial, roots, lo, hi, found)
            assert abs(found - numpy_inside.max()) < 1e-8
            for guess in (math.nan, inside.max() + 1e-3, lo, 0.5 * (lo + hi)):
                assert abs(_root(h, c, lo, hi, guess) - inside.max()) < 1e-10


def test_root_special_cases(h):
    """Clustered and multiple roots, a root at either end, no root, Newton's candidate, NaN
    coefficients, and the Descartes count of a piece."""
    cluster = _from_roots([0.98, 1.0, -1.3, 0.27])  # Newton's last step <= 2e-6: an error of 50 (2e-6)^2
    assert abs(_root(h, cluster, -1.6, 1.7) - 1.0) < 1e-9
    # multiple roots: of odd multiplicity found to rounding (a triple root: to ~cbrt(eps)); of
    # even multiplicity (P touches 0, no sign change) only where rounding makes P change sign or
    # a piece ends on it: else the search goes on below it
    assert abs(_root(h, _from_roots([0.4, 0.4, 0.4]), 0.0, 1.0) - 0.4) < 1e-5
    assert math.isnan(_root(h, _from_roots([0.4, 0.4, -0.3]), 0.0, 1.0))
    assert _root(h, _from_roots([0.25, 0.25, -0.3]), 0.0, 1.0) == 0.25  # the end of a piece: exact
    assert abs(_root(h, _from_roots([0.4, 0.4, 0.7]), 0.0, 1.0) - 0.7) < 1e-10  # the largest, not the double one
    found = _root(h, _from_roots([0.8, 0.8, 0.3]), 0.0, 1.0)
    assert abs(found - 0.8) < 1e-6 or abs(found - 0.3) < 1e-10, found
    assert _root(h, _from_roots([0.5, -0.25]), -1.0, 0.5) == 0.5  # at hi: exactly hi
    assert math.isnan(_root(h, _from_roots([-1.0, 3.0]), -1.0, 2.0))  # only at lo: none, (lo, hi] is half-open
    assert math.isnan(_root(h, _from_roots([3.0, -3.0]), -1.0, 2.0))  # both outside
    assert math.isnan(_root(h, [1.0, 0.0, 1.0], -5.0, 5.0))  # x^2 + 1: no real root
    one = _from_roots([0.3, 5.0])
    assert _root(h, one, 0.0, 1.0, candidate=0.3 + 1e-9, step=1e-9) == 0.3 + 1e-9  # a tiny step: taken as it is
    assert abs(_root(h, one, 0.0, 1.0, candidate=0.31, step=0.01) - 0.3) < 1e-12  # a large one: solved again
    assert abs(_root(h, one, 0.0, 1.0, candidate=1.5, step=0.0) - 0.3) < 1e-12  # outside: solved again
    for c in ([math.nan, 1.0, 1.0], [1.0, math.nan, -1.0], [math.nan] * 4):
        found = _root(h, c, -1.0, 1.0)
        assert math.isnan(found) or -1.0 <= found <= 1.0
    c = _from_roots([0.3, -0.6, 0.9])  # the Descartes count of a piece: exact for 0 and 1 roots
    assert h.h_descartes_count(3, c, 0.0, 0.5) == 1 and h.h_descartes_count(3, c, 0.4, 0.8) == 0
    assert h.h_descartes_count(3, c, -1.0, 1.0) == 3


# -- linear systems -------------------------------------------------------------------------------
def _solve(h, a, b):
    a, b = np.array(a, dtype=np.float64), np.array(b, dtype=np.float64)
    sign = h.h_solve_in_place(len(b), a, b)
    return sign, b


def test_gaussian_elimination_against_numpy(h):
    """x as np.linalg.solve gives it, and the sign of det as np.linalg.det's, m = 1..8,
    including matrices that need pivoting (a zero on the diagonal)."""
    rng = np.random.default_rng(5)
    for trial in range(400):
        m = 1 + trial % 8
        a = rng.standard_normal((m, m))
        if trial % 3 == 0:
            a[0, 0] = 0.0
        b = rng.standard_normal(m)
        if np.linalg.cond(a) > 1e8:
            continue
        sign, x = _solve(h, a, b)
        assert sign == np.sign(np.linalg.det(a)), trial
        np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-9, atol=1e-12 * np.linalg.cond(a))


def test_gaussian_elimination_singular_and_nan(h):
    """0 for an exactly singular matrix and for a NaN pivot; NaN in b only ends up in x."""
    assert _solve(h, [[1.0, 2.0], [2.0, 4.0]], [1.0, 1.0])[0] == 0
    assert _solve(h, np.zeros((3, 3)), [1.0, 2.0, 3.0])[0] == 0
    assert _solve(h, [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 2.0]], [1.0, 1.0, 1.0])[0] == 0
    assert _solve(h, [[math.nan, 1.0], [1.0, 1.0]], [1.0, 1.0])[0] == 0
    assert _solve(h, [[math.nan, 1.0], [math.nan, 1.0]], [1.0, 1.0])[0] == 0
    sign, x = _solve(h, [[2.0, 0.0], [0.0, -3.0]], [math.nan, 3.0])
    assert sign == -1 and np.isnan(x).any()
    sign, x = _solve(h, [[0.0, 1.0], [1.0, 0.0]], [3.0, 4.0])
    assert sign == -1 and x.tolist() == [4.0, 3.0]


# -- the forward-kinematics solver on synthetic problems ------------------------------------------
def test_clamp_is_pythons_min_of_max(h):
    """The bounds as Python's (and so Numba's) min(max(x, lo), hi) apply them: a NaN stays NaN
    (C's fmin and fmax would drop it), and the same zero's sign."""
    values = [math.nan, -math.inf, math.inf, -0.0, 0.0, -1.0, 0.5, 2.0]
    for x in values:
        for lo, hi in ((-1.0, 1.0), (0.0, 1.0), (-0.0, 1.0), (-1.0, 0.0), (-1.0, -0.0), (0.0, 0.0)):
            expected, got = min(max(x, lo), hi), h.h_clamp(x, lo, hi)
            assert (math.isnan(got) and math.isnan(expected)) or (
                got == expected and math.copysign(1.0, got) == math.copysign(1.0, expected)
            ), (x, lo, hi, got, expected)


def _circle_pose(q: float) -> np.ndarray:
    """The closed form: the circles of radius A about (q, 0) and B about 0 meet at x, y > 0."""
    x = (B * B - A * A + q * q) / (2 * q)
    return np.array([x, math.sqrt(B * B - x * x)])


def _fk(h, k: int, q: float, guess=(math.nan, math.nan)):
    pose = np.array(guess, dtype=np.float64)
    residual = np.empty(3)
    iterations, ambiguous = ctypes.c_int(-1), ctypes.c_int(-1)
    status = h.h_solve(k, np.array([q]), pose, residual, ctypes.byref(iterations), ctypes.byref(ambiguous))
    return status, pose, residual, iterations.value, ambiguous.value


def test_cold_start_finds_the_closed_form(h):
    """The circle problem from the seeds: the closed-form pose, verified (all three residuals,
    the third one not solved by Newton, below 1e-12), one pose only (not ambiguous)."""
    for q in (1.8, 2.0, 2.3, 1.2, 1.5):  # meeting with the carriage ahead: sqrt(B^2 - A^2) < q < A + B
        status, pose, residual, iterations, ambiguous = _fk(h, 0, q)
        assert status == 0 and ambiguous == 0 and iterations > 0
        np.testing.assert_allclose(pose, _circle_pose(q), rtol=0, atol=1e-12)
        assert np.abs(residual).max() < 1e-12


def test_failures_are_statuses_and_nan(h):
    """No intersection: not converged; the carriage behind its joint (the only intersection):
    another assembly; NaN q: not converged. The pose is NaN each time."""
    for q, expected in ((3.0, NOT_CONVERGED), (0.6, OTHER_ASSEMBLY), (math.nan, NOT_CONVERGED)):
        x = (B * B - A * A + q * q) / (2 * q)
        if expected == OTHER_ASSEMBLY:
            assert x > q  # the carriage is behind: the inverse kinematics maps x elsewhere
        status, pose, *_ = _fk(h, 0, q)
        assert status == expected and np.isnan(pose).all(), (q, status)
    status, pose, *_ = _fk(h, 0, math.nan, guess=(1.3, 0.7))  # a guess does not make NaN solvable
    assert status == NOT_CONVERGED and np.isnan(pose).all()


def test_newton_against_scipy(h):
    """Damped Newton on the solved rows from a start near the solution: the root scipy's
    least_squares finds, in a few (quadratically converging) steps, aspect the sign of det."""
    q = np.array([2.0])
    start = np.array([1.1, 0.9])
    pose, residual = start.copy(), np.empty(3)
    iterations, aspect = ctypes.c_int(), ctypes.c_int()
    converged = h.h_newton(0, q, pose, residual, 40, ctypes.byref(iterations), ctypes.byref(aspect))

    def rows(z):
        return [(z[0] - q[0]) ** 2 + z[1] ** 2 - A * A, z[0] ** 2 + z[1] ** 2 - B * B]

    reference = scipy.optimize.least_squares(rows, start, xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    assert converged == 1 and 2 <= iterations.value <= 8
    np.testing.assert_allclose(pose, reference, rtol=0, atol=1e-12)
    jacobian = np.array([[2 * (start[0] - q[0]), 2 * start[1]], [2 * start[0], 2 * start[1]]])
    assert aspect.value == np.sign(np.linalg.det(jacobian))
    assert h.h_aspect(0, q, pose) == np.sign(-4 * pose[1] * q[0])  # det = -4 y q
    pose = np.array([1.1, 0.9])
    assert h.h_newton(0, q, pose, residual, 1, ctypes.byref(iterations), ctypes.byref(aspect)) == 0
    assert iterations.value == 1  # out of steps
    pose = np.array([1.0, 0.0])  # y = 0 with x = q/2: det = 0, a singular Newton matrix
    assert h.h_newton(0, np.array([2.0]), pose, residual, 40, ctypes.byref(iterations), ctypes.byref(aspect)) == 0
    pose = np.array([math.nan, 0.5])
    assert h.h_newton(0, q, pose, residual, 40, ctypes.byref(iterations), ctypes.byref(aspect)) == 0


def test_least_singular_direction_against_numpy(h):
    """Inverse iteration: the right singular vector of the smallest singular value (numpy's SVD),
    up to its sign, a unit vector."""
    for k, q, pose in ((0, 2.0, [1.2, 0.4]), (0, 1.5, [0.2, 1.3]), (1, 0.08, [0.15, 0.05]), (1, 0.5, [0.1, 0.3])):
        q, pose = np.array([q]), np.array(pose)
        v = np.empty(2)
        assert h.h_least_singular_direction(k, q, pose, v) == 1
        x, y = pose
        if k == 0:
            jacobian = np.array([[2 * (x - q[0]), 2 * y], [2 * x, 2 * y]])
        else:
            jacobian = np.array([[-2 * x, -1.0], [-2 * x, 1.0]])
        expected = np.linalg.svd(jacobian)[2][-1]
        assert abs(np.linalg.norm(v) - 1.0) < 1e-14
        assert abs(abs(v @ expected) - 1.0) < 1e-9, (k, v, expected)
    assert h.h_least_singular_direction(1, np.array([0.0]), np.array([0.0, 0.0]), np.empty(2)) == 0  # singular


def test_two_poses_of_one_q(h):
    """The parabola pair: from the seeds both x = +-sqrt(q/2) are found, the sample is ambiguous
    and the one returned is in the aspect of the first seed (x > 0: det = -4x < 0 as at 0.5);
    from a guess on the other side the warm start stays there, not ambiguous."""
    for q in (0.08, 0.02, 0.3):
        root = math.sqrt(q / 2)
        status, pose, residual, iterations, ambiguous = _fk(h, 1, q)
        assert status == 0 and ambiguous == 1
        np.testing.assert_allclose(pose, [root, q / 2], rtol=0, atol=1e-12)
        assert h.h_aspect(1, np.array([q]), pose) == h.h_aspect(1, np.array([0.5]), np.array([0.5, 0.25])) == -1
        status, pose, residual, warm_iterations, ambiguous = _fk(h, 1, q, guess=(-root - 0.01, q / 2))
        assert status == 0 and ambiguous == 0 and warm_iterations < iterations
        np.testing.assert_allclose(pose, [-root, q / 2], rtol=0, atol=1e-12)


def _reference_batch(h, k, chunk, q, first, warm, then=False):
    """The Numba batch's rule, written here over single-sample solves (h_solve): chunks of
    ``chunk`` samples, each started cold but sample 0 when warm (from ``first``); then each later
    chunk's first sample solved again warm from its predecessor, and the chunk solved again in
    order when that gives another pose or another success, else that sample's iterations the
    warm ones and its ambiguity 0. With ``then``: the composite's callback after a solve."""
    n = len(q)
    pose, residual = np.full((n, 2), np.nan), np.full((n, 3), np.nan)
    iterations, ambiguous, status, out = np.zeros(n), np.zeros(n), np.zeros(n, np.int32), np.full(n, np.nan)

    def run(start, stop):
        for i in range(start, stop):
            if i > start:
                pose[i] = pose[i - 1] if warm else np.nan
            s, pose[i], r, iterations[i], ambiguous[i] = _fk(h, k, q[i], pose[i])
            residual[i] = r[: 3 if k == 0 else 2].tolist() + ([] if k == 0 else [np.nan])
            if s == 0 and then:
                out[i] = 10 * pose[i, 0]
                s = CALLBACK_STATUS if pose[i, 0] < -0.25 else 0
            status[i] = s

    for start in range(0, n, chunk):
        pose[start] = first if start == 0 and warm else np.nan
        run(start, min(n, start + chunk))
    for start in range(chunk, n, chunk) if warm else ():
        if np.isnan(pose[start - 1, 0]):
            continue
        _, trial, _, warm_iterations, _ = _fk(h, k, q[start], pose[start - 1])
        solved, before = not np.isnan(trial[0]), not np.isnan(pose[start, 0])
        if solved != before or (solved and not (np.abs(trial - pose[start]) <= 1e-6).all()):
            pose[start] = pose[start - 1]
            run(start, min(n, start + chunk))
        else:
            iterations[start], ambiguous[start] = warm_iterations, 0
    return pose, residual, iterations, ambiguous, status, out


def _c_batch(h, k, chunk, q, first, warm, then=False):
    n = len(q)
    links = 3 if k == 0 else 2
    pose, residual = np.full((n, 2), 0.125), np.full((n, links), np.nan)  # poses: not read but pose[0]
    iterations, ambiguous, status, out = np.zeros(n), np.zeros(n), np.zeros(n, np.int32), np.full(n, np.nan)
    if n:
        pose[0] = first
    failed = h.h_batch(
        k, chunk, n, np.ascontiguousarray(q), pose, residual.ctypes.data, iterations, ambiguous.ctypes.data,
        int(warm), status, out.ctypes.data if then else None,
    )  # fmt: skip
    assert failed == (status != 0).sum()
    if links == 2:
        residual = np.column_stack([residual, np.full(n, np.nan)])
    return pose, residual, iterations, ambiguous, status, out


def _paths():
    """(problem, q, first pose, what it checks): paths on both sides of the parabola's
    singularity, with failures inside, and the circle problem with unreachable samples."""
    t = np.linspace(0.0, 1.0, 23)
    below = 2 * (0.15 + 0.12 * t) ** 2  # x = -(0.15 .. 0.27): the cold starts pick the other side
    holes = below.copy()
    holes[[4, 8, 9, 17]] = [np.nan, -1.0, np.nan, -0.5]  # failed samples, one at a chunk's start
    circle = 1.5 + 0.6 * np.sin(3 * t)
    circle[[6, 12]] = [3.2, 0.6]  # no intersection; another assembly
    return [
        (1, below, [-0.14, 0.02], "followed below the singularity: every chunk solved again"),
        (1, below, [np.nan, np.nan], "cold first: the centre's side, chunks stand"),
        (1, holes, [-0.14, 0.02], "failures: chunks after them start cold"),
        (0, circle, [np.nan, np.nan], "the circle problem with failures"),
    ]


@pytest.mark.parametrize("chunk", [1, 2, 4, 5, 1024])
@pytest.mark.parametrize("path", range(4))
def test_batch_follows_the_chunked_rule(h, path, chunk):
    """gtau_fk_batch equals the Numba rule re-implemented here, bit for bit (the same single-
    sample solves in the same order), for chunk sizes from 1 to more than the path, warm and
    cold, with and without the composite's callback."""
    k, q, first, _ = _paths()[path]
    for warm in (True, False):
        for then in (False, True):
            expected = _reference_batch(h, k, chunk, q, first, warm, then)
            got = _c_batch(h, k, chunk, q, first, warm, then)
            for name, a, b in zip(("pose", "residual", "iterations", "ambiguous", "status", "out"), got, expected):
                np.testing.assert_array_equal(a, b, err_msg=f"{name}, warm={warm}, then={then}")


def test_batch_outcomes(h):
    """What the rule means on the parabola: a path below the singularity, followed from a guess
    there, stays below in every chunk (x = -sqrt(q/2), never ambiguous), although each chunk's
    cold start alone lands above; from a cold first sample the path stays above; a sample whose
    callback fails keeps its pose and the next one starts warm from it."""
    k, q, first, _ = _paths()[0]
    pose, residual, iterations, ambiguous, status, out = _c_batch(h, k, 4, q, first, True)
    assert (status == 0).all() and not ambiguous.any()
    np.testing.assert_allclose(pose[:, 0], -np.sqrt(q / 2), rtol=0, atol=1e-12)
    assert _fk(h, k, q[4])[1][0] > 0  # the cold start of chunk 1 alone: the other side
    pose, _, _, ambiguous, status, _ = _c_batch(h, k, 4, q, [np.nan, np.nan], True)
    np.testing.assert_allclose(pose[:, 0], np.sqrt(q / 2), rtol=0, atol=1e-12)
    assert ambiguous[0] == 1 and not ambiguous[1:].any()  # chunks stand: warm, not ambiguous
    pose, _, _, _, status, out = _c_batch(h, k, 4, q, first, True, then=True)
    failing = pose[:, 0] < -0.25
    assert failing.any() and (status[failing] == CALLBACK_STATUS).all() and (status[~failing] == 0).all()
    np.testing.assert_allclose(pose[:, 0], -np.sqrt(q / 2), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(out, 10 * pose[:, 0])


def test_harness_is_clean_under_the_sanitizers(tmp_path):
    """Every piece on hostile values (NaN, inf, 1e308, subnormals, -0) and batches over several
    chunks, with and without the optional outputs: no out-of-bounds access, no undefined
    behaviour."""
    cc = _compiler()
    exe = tmp_path / "harness"
    flags = ["-std=c99", "-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined"]
    flags += ["-fno-sanitize-recover=all", "-Wall", "-Werror", "-DHARNESS_MAIN"]
    source = _source(tmp_path)
    built = subprocess.run(
        [cc, *flags, "-I", str(SUPPORT_DIR), str(source), "-o", str(exe), "-lm"], capture_output=True, text=True
    )
    assert built.returncode == 0, built.stderr
    done = subprocess.run([str(exe)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and done.stderr == "", done.stderr[-3000:]
    assert int(done.stdout) > 0


def test_the_header_stands_alone():
    """The header compiles on its own as C99 (its own includes, nothing of a machine's) and is
    what the package ships."""
    cc = _compiler()
    done = subprocess.run(
        [cc, "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-fsyntax-only", "-x", "c", str(SOLVERS_HEADER)],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert SOLVERS_HEADER.parent == SUPPORT_DIR and SUPPORT_DIR.parent == Path(gt.__file__).parent


# -- the machines: C against Numba ------------------------------------------------------------------
@pytest.fixture(scope="module")
def gantry5_backends():
    return gt.Gantry5(), gt.Gantry5(backend="c")


def _other_branch_path(machine, n: int):
    """q of a path of n samples around a pose across the singularities from the workspace centre,
    whose q the cold start maps to the centre's side: each chunk's cold start lands elsewhere."""
    rng = np.random.default_rng(7)
    bounds = np.array(machine.model["forward_kinematics"]["search_bounds"])[: machine.dof]
    x = rng.uniform(bounds[:, 0], bounds[:, 1], (4000, machine.dof))
    q, ok = machine.inverse_kinematics(x, errors="mask")
    x, q = x[ok], q[ok]
    fk = machine.forward_kinematics(q, full=True, warm_start=False)
    t = np.linspace(0.0, 2 * np.pi, n)[:, None]
    circle = np.column_stack([0.004 * np.sin(t), 0.003 * np.cos(t), 0.003 * np.sin(2 * t), 0 * t, 0 * t])
    for i in np.flatnonzero(fk.ambiguous & (np.abs(fk.x - x).max(axis=1) > 1e-3)):
        path = x[i] + circle
        q_path, ok = machine.inverse_kinematics(path, errors="mask")
        if ok.all() and (machine.forward_kinematics(q_path, guess=path[0], errors="mask")[1]).all():
            return path, q_path
    pytest.fail("no path across the singularities found")


def test_c_and_numba_agree_over_chunks(gantry5_backends):
    """Over 2600 samples (three chunks of 1024) on a branch the chunks' cold starts leave: C's
    sequential chunks-and-rejoin equals Numba's parallel one, sample for sample (poses to 1e-12;
    statuses, iterations, ambiguity flags exactly), warm from a guess, warm from a cold first
    sample and cold (there the iterations may differ by one in a few samples: with C's own
    rounding instead of Numba's FMA contractions, 15 of 2600 do); and so does the joint-space
    inverse dynamics (the same forward kinematics, then joint_motion and the inverse dynamics
    per sample)."""
    numba_machine, c_machine = gantry5_backends
    chunk = numba_machine.model["forward_kinematics"]["chunk"]
    path, q = _other_branch_path(numba_machine, 2600)
    assert len(q) > 2 * chunk
    for options in ({"guess": path[0]}, {}, {"warm_start": False}):
        a = numba_machine.forward_kinematics(q, full=True, errors="mask", **options)
        b = c_machine.forward_kinematics(q, full=True, errors="mask", **options)
        assert np.array_equal(a.ok, b.ok) and a.ok.all(), options
        assert np.abs(a.x - b.x).max() < 1e-12 and np.abs(a.rY - b.rY).max() < 1e-12, options
        assert np.array_equal(a.ambiguous, b.ambiguous), options
        steps = np.abs(a.iterations - b.iterations)
        if options.get("warm_start", True):
            assert not steps.any(), options
        else:  # a branch search near the singularity may take a step more or less with other rounding
            assert steps.max() <= 1 and steps.mean() < 0.01, (options, np.flatnonzero(steps))
    followed = c_machine.forward_kinematics(q, full=True, guess=path[0])
    assert np.abs(followed.x - path).max() < 1e-9  # on the guess's branch in every chunk
    cold = c_machine.forward_kinematics(q[chunk], warm_start=False)
    assert np.abs(cold - path[chunk]).max() > 1e-3  # alone, the chunk's first sample lands elsewhere
    rng = np.random.default_rng(11)
    qd, qdd = 0.05 * rng.standard_normal(q.shape), 0.5 * rng.standard_normal(q.shape)
    tau_numba = numba_machine.inverse_dynamics_joint(q, qd, qdd)
    tau_c = c_machine.inverse_dynamics_joint(q, qd, qdd)
    np.testing.assert_allclose(tau_c, tau_numba, rtol=1e-12, atol=1e-12 * np.abs(tau_numba).max())


def test_c_and_numba_composites_agree_from_a_guess(gantry5_backends):
    """The composites with a first guess on the far branch (the backends' own call: the machines
    start composites cold): each chunk is solved again from its predecessor in both backends,
    so that the forces agree sample for sample with those of the followed branch."""
    numba_machine, c_machine = gantry5_backends
    path, q = _other_branch_path(numba_machine, 2600)
    n = len(q)
    rng = np.random.default_rng(12)
    qd, qdd = 0.05 * rng.standard_normal(q.shape), 0.5 * rng.standard_normal(q.shape)
    theta = numba_machine.parameter_vector()
    results = []
    for machine in (numba_machine, c_machine):
        pose, tau = np.empty((n, machine.dof + 1)), np.empty((n, machine.dof))
        pose[0] = np.append(path[0], machine.inverse_kinematics(path[0], full=True).rY)
        status = np.zeros(n, dtype=np.int32)
        machine._backend.run_solver("inverse_dynamics_joint", [q, qd, qdd, theta, pose, tau], status, True)
        results.append((pose, tau, status))
    (pose_a, tau_a, status_a), (pose_b, tau_b, status_b) = results
    assert (status_a == 0).all() and (status_b == 0).all()
    assert np.abs(pose_a - pose_b).max() < 1e-12 and np.abs(pose_b[:, : c_machine.dof] - path).max() < 1e-9
    np.testing.assert_allclose(tau_b, tau_a, rtol=1e-12, atol=1e-12 * np.abs(tau_a).max())
