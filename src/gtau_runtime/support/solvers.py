"""The solvers of the generated Numba kernels: real roots in an interval, Gaussian elimination,
and the damped-Newton forward kinematics with its warm-start rule.

A generated module (``<machine>_numba.py``) holds the machine's math and calls
``bind(globals())``, which copies the functions here into it, their globals its own, so that
they call its single-sample kernels and read its constants:

- ``constraint_residuals(q, pose, residual, jacobian) -> status``: the six loop-closure
  residuals (m^2) of links A..F and their jacobian with respect to the pose;
- ``actuator_positions(x, q, ry, extents) -> status``: the inverse kinematics;
- ``FK``: an ``FkProblem``, the solver's constants.

(Numba cannot cache a function that receives another compiled function as an argument; bound
as globals, the kernels compile into the generated module's cached entry points, which hold the
solvers too. A generated module records the sha256 of this file and refuses to load against
another one, so that no cached entry point holds a stale copy.) ``bind(..., compile=False)``
gives the same source as plain Python, for the numpy backend. ``gtau_solvers.h`` is the same
in C, function for function.

Conventions of both languages:

- NaN fails every test (``not (x <= tol)``), and a NaN residual makes the merit and the largest
  residual NaN, so a NaN never passes for converged;
- the status codes are the problem's (0 ok, ``not_converged``, ``other_assembly``); a failed
  solve leaves the pose NaN;
- warm start (``run_chunk``, ``rejoin_pass``): a batch is cut in chunks of ``chunk`` samples;
  each chunk starts cold (the first from what ``pose[0]`` holds on entry when warm-starting),
  later samples start from their predecessor; a rejoin pass then solves each chunk's first
  sample warm from its predecessor and runs the chunk again, in order, when that finds another
  pose. Any split into whole chunks, in threads or not, gives the same bits.
"""

from __future__ import annotations

import hashlib
import math
import platform
import types
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

try:
    import numba
except ImportError:  # the numpy backend runs without Numba
    numba = None  # type: ignore[assignment]

SOURCE_SHA256 = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()
"""The sha256 of this file: generated modules compare it with the one they were generated with."""


def _exact(function):
    """Compiled with IEEE arithmetic as written."""
    function._gtau_flags = {"nogil": True, "error_model": "numpy"}
    return function


def _contract_inline(function):
    """As ``_contract``, and inlined into its caller by Numba (not only by LLVM): for the few
    functions between a batch loop and the Newton iteration (10 % of the warm solve's time)."""
    function._gtau_flags = {"nogil": True, "error_model": "numpy", "fastmath": {"contract"}, "inline": "always"}
    return function


def _contract(function):
    """Compiled so that a multiply and an add may fuse (FMA), as in the generated kernels."""
    function._gtau_flags = {"nogil": True, "error_model": "numpy", "fastmath": {"contract"}}
    return function


class FkProblem(NamedTuple):
    """The constants of a machine's forward kinematics (from ``codegen.forward_kinematics``).

    The pose has m coordinates (the task coordinates, then rY), the machine n actuators."""

    rows: np.ndarray
    """(m,) int64: the constraint rows Newton solves."""
    lower: np.ndarray
    """(m,) search bounds of the pose; m, rad."""
    upper: np.ndarray
    seeds: np.ndarray
    """(k, n) cold-start task poses, the workspace centre first; m, rad."""
    branch_steps: np.ndarray
    """Steps along the least singular direction that look for a second pose."""
    converged: float
    """Largest solved residual (m^2) at which Newton stops."""
    residual_tolerance: float
    """Largest residual (m^2) of all six constraints for an accepted pose."""
    round_trip_tolerance: float
    """Largest difference (m, rad) of q and rY from the inverse kinematics of an accepted pose."""
    distinct: float
    """Two poses differ when a coordinate differs by more (m, rad)."""
    max_iterations: int
    max_halvings: int
    branch_iterations: int
    inverse_iterations: int
    continuation_steps: int
    tracked: int
    """Actuators q1..q_tracked whose mean offset shifts a seed along X."""
    chunk: int
    """Samples per warm-started chunk."""
    not_converged: int
    other_assembly: int


# The machine, bound by ``bind`` (and the batch callbacks by ``batch_functions``):
FK: FkProblem = None  # type: ignore[assignment]  # a placeholder: bind() gives the machine's
FK_M = FK_N = 0
"""Placeholders of FK's fields, which ``bind`` gives as globals ``FK_<FIELD>`` (and FK_M, FK_N:
pose coordinates and actuators; FK_ROWS as a tuple), so that Numba compiles them as constants
and the loops over them for fixed sizes, as if written out for the machine (reading them from
the FkProblem global made the warm forward kinematics about 20 % slower)."""
FK_ROWS: tuple[int, ...] = ()
FK_LOWER = FK_UPPER = FK_SEEDS = FK_BRANCH_STEPS = np.empty(0)
FK_CONVERGED = FK_RESIDUAL_TOLERANCE = FK_ROUND_TRIP_TOLERANCE = FK_DISTINCT = 0.0
FK_MAX_ITERATIONS = FK_MAX_HALVINGS = FK_BRANCH_ITERATIONS = FK_INVERSE_ITERATIONS = 0
FK_CONTINUATION_STEPS = FK_TRACKED = FK_CHUNK = FK_NOT_CONVERGED = FK_OTHER_ASSEMBLY = 0

W_RESIDUAL, W_TRIAL, W_TRIAL_RESIDUAL, W_STEP, W_Q, W_RY, W_EXTENTS, W_RATE, W_ACCELERATION = range(9)
"""Rows of ``workspace()``'s vectors (``bind`` adds them, and those below, to the namespace)."""
W_JACOBIAN, W_TRIAL_JACOBIAN, W_MATRIX = range(3)
"""Rows of ``workspace()``'s matrices."""
B_FIRST, B_GUESS, B_DIRECTION, B_Q_GUESS, B_Q_PATH = range(5)
"""Rows of ``branch_workspace()``'s vectors."""
_ROWS = {name: value for name, value in globals().items() if name[:2] in ("W_", "B_")}


def constraint_residuals(q, pose, residual, jacobian):
    raise NotImplementedError("bind() the solvers into a generated module's namespace")


def actuator_positions(x, q, ry, extents):
    raise NotImplementedError("bind() the solvers into a generated module's namespace")


def sample(i, args, pose, work, extra):
    raise NotImplementedError("batch_functions() binds the sample function")


def stands(i, args, iterations):
    raise NotImplementedError("batch_functions() binds the stands function")


# -- the blocks' output stores ----------------------------------------------------------------

X86 = platform.machine().lower() in ("x86_64", "amd64")
"""Whether this is an x86-64 machine: ``store_fence`` is an ``sfence`` there (and the blocks'
non-temporal stores are ``movnt*`` instructions)."""

STREAM_BYTES = 16 * 2**20
"""A batch whose outputs take at least this many bytes (16 MiB: more than a core's L2 and about
half a server's L3) has its blocks write them with non-temporal stores (``stream_store``): they
would leave the caches before being read anyway. Measured (a block's copy-out of the 3-DOF
regressor, 528 B per sample, on a 32-MiB-L3 host): written then summed, 32 MiB of outputs took
0.67x the time of cached stores, 2 MiB 1.2x."""

if numba is not None:
    from llvmlite import ir
    from numba.core import cgutils
    from numba.core import types as numba_types
    from numba.extending import intrinsic

    @intrinsic
    def stream_store(typingctx, array, index, value):
        """``array[index] = value`` (an index tuple, in range, non-negative: no checks) with a
        non-temporal store: the line goes to memory without being read into the cache first
        (``store_fence`` orders it before the batch returns). Not in a branch whose other arm
        stores to the same place: LLVM merges the two stores into one that is not non-temporal."""
        if not (isinstance(array, numba_types.Array) and isinstance(index, numba_types.UniTuple)):
            return None
        if len(index) != array.ndim or not isinstance(index.dtype, numba_types.Integer):
            return None

        def codegen(context, builder, signature, args):
            array_type, index_type, value_type = signature.args
            data, position, item = args
            indices = [
                context.cast(builder, i, index_type.dtype, numba_types.intp)
                for i in cgutils.unpack_tuple(builder, position, len(index_type))
            ]
            structure = context.make_array(array_type)(context, builder, data)
            pointer = cgutils.get_item_pointer(context, builder, array_type, structure, indices, wraparound=False)
            store = builder.store(context.cast(builder, item, value_type, array_type.dtype), pointer)
            store.set_metadata("nontemporal", builder.module.add_metadata([ir.Constant(ir.IntType(32), 1)]))
            return context.get_dummy_value()

        return numba_types.void(array, index, value), codegen

    @intrinsic
    def store_fence(typingctx):
        """A store fence: the non-temporal stores before it are visible to every thread before
        any store after it (``sfence`` on x86, whose locked instructions do not order them;
        elsewhere a sequentially consistent fence)."""

        def codegen(context, builder, signature, args):
            if X86:
                sfence = cgutils.get_or_insert_function(
                    builder.module, ir.FunctionType(ir.VoidType(), []), "llvm.x86.sse.sfence"
                )
                builder.call(sfence, [])
            else:
                builder.fence("seq_cst")
            return context.get_dummy_value()

        return numba_types.void(), codegen


def require_float64(array, name):
    """Refuse ``array`` unless it is a float64 ndarray (``name`` says which argument of which
    kernel): a generated kernel's guard on every argument, since Numba would compile the kernel
    anew for another dtype and write an int64 output converted (truncated), with status 0.
    Compiled, the refusal is a ``TypingError`` when the call is compiled, and the guard costs
    nothing at run time; as plain Python (the numpy backend), a ``TypeError``."""
    if not (isinstance(array, np.ndarray) and array.dtype == np.float64):
        dtype = getattr(array, "dtype", type(array).__name__)
        raise TypeError(f"{name}: expected a float64 array, got {dtype}")


if numba is not None:
    from numba.core.errors import TypingError
    from numba.extending import overload

    @overload(require_float64)
    def _require_float64_compiled(array, name):
        """``require_float64`` at compile time: a TypingError for an argument of another type."""
        if not (isinstance(array, numba_types.Array) and array.dtype == numba_types.float64):
            what = getattr(name, "literal_value", "an argument")
            raise TypingError(f"{what}: expected a float64 array, got {array}")
        return lambda array, name: None


# -- cos and sin that a block loop vectorizes ---------------------------------------------------

VECTOR_TRIG_BOUND = 65536.0
"""``vector_cos`` and ``vector_sin`` hold to 1 ulp of ``math.cos`` and ``math.sin`` for arguments
of magnitude at most this (rad; ``quarter_turns`` is exact there). A block loop computes larger
arguments, and non-finite ones, with ``math.cos`` and ``math.sin`` (the same bits as the
single-sample kernels)."""


PI_2_PARTS = (1.5707963267341256, 6.077100506303966e-11, 2.0222662487959506e-21)
"""pi/2 as the sum of three doubles, the first two of 33 significant bits (Cody and Waite), to
about 2^-120."""
ROUNDING_SHIFT = 6755399441055744.0
"""1.5·2^52: ``(y + ROUNDING_SHIFT) - ROUNDING_SHIFT`` is y rounded to an integer, for |y| < 2^51."""


def _vector(function):
    """As ``_contract``, and always inlined by LLVM, so that a block loop that calls it vectorizes
    (it has no branches: its selects become blends)."""
    function._gtau_flags = {"nogil": True, "error_model": "numpy", "fastmath": {"contract"}, "forceinline": True}
    return function


@_vector
def quarter_turns(x):
    """``(k, high, low)`` with x = k·pi/2 + high + low to about 2^-100 relative, k an integer (a
    double) and |high + low| <= pi/4 (a rounding more), for |x| <= VECTOR_TRIG_BOUND: Cody and
    Waite's reduction with pi/2 in three parts, the first two of 33 bits, so that their products
    with k (|k| < 2^17) are exact and so is x minus the first."""
    k = (x * 0.6366197723675814 + ROUNDING_SHIFT) - ROUNDING_SHIFT  # rint(x·2/pi)
    first = x - k * PI_2_PARTS[0]
    second = k * PI_2_PARTS[1]
    high = first - second
    low = ((first - high) - second) - k * PI_2_PARTS[2]
    return k, high, low


@_vector
def reduced_sin_cos(high, low):
    """``(sin, cos)`` of r = high + low, |r| <= pi/4 (1 + 2^-40): Taylor polynomials in z = high²
    through r^17 and r^16 (the next terms are below 2^-60 of the result), with sin(high + low) =
    sin(high) + low·cos(high) and cos(high + low) = cos(high) - low·sin(high) to first order in
    low, and cos's leading 1 - z/2 rounded once (its error added back)."""
    z = high * high
    sin_tail = -1.0 / 6.0 + z * (
        1.0 / 120.0
        + z
        * (
            -1.0 / 5040.0
            + z
            * (
                1.0 / 362880.0
                + z
                * (
                    -1.0 / 39916800.0
                    + z * (1.0 / 6227020800.0 + z * (-1.0 / 1307674368000.0 + z * (1.0 / 355687428096000.0)))
                )
            )
        )
    )
    sin = high + (high * (z * sin_tail) + low * (1.0 - 0.5 * z))
    cos_tail = 1.0 / 24.0 + z * (
        -1.0 / 720.0
        + z
        * (
            1.0 / 40320.0
            + z
            * (-1.0 / 3628800.0 + z * (1.0 / 479001600.0 + z * (-1.0 / 87178291200.0 + z * (1.0 / 20922789888000.0))))
        )
    )
    half = 0.5 * z
    lead = 1.0 - half
    cos = lead + (((1.0 - lead) - half) + (z * (z * cos_tail) - high * low))
    return sin, cos


@_vector
def quadrant_sin_cos(x):
    """``(quadrant, sin, cos)``: x's quarter turns modulo 4 (0.0 to 3.0) and sin and cos of the
    rest of x (``quarter_turns``, ``reduced_sin_cos``)."""
    k, high, low = quarter_turns(x)
    sin, cos = reduced_sin_cos(high, low)
    return k - 4.0 * np.floor(0.25 * k), sin, cos


@_vector
def vector_sin(x):
    """sin(x) without a branch or a call, to 1 ulp of ``math.sin`` for |x| <= VECTOR_TRIG_BOUND
    (NaN for a non-finite x); sin(-0.0) = -0.0."""
    quadrant, sin, cos = quadrant_sin_cos(x)
    value = cos if (quadrant == 1.0) | (quadrant == 3.0) else sin
    value = -value if quadrant >= 2.0 else value
    return x if x == 0.0 else value


@_vector
def vector_cos(x):
    """cos(x) without a branch or a call, to 1 ulp of ``math.cos`` for |x| <= VECTOR_TRIG_BOUND
    (NaN for a non-finite x). With ``vector_sin`` of the same x in the same loop, LLVM computes
    the reduction and both polynomials once."""
    quadrant, sin, cos = quadrant_sin_cos(x)
    value = sin if (quadrant == 1.0) | (quadrant == 3.0) else cos
    return -value if (quadrant == 1.0) | (quadrant == 2.0) else value


# -- real roots in an interval (rY solve): Descartes' rule of signs, safeguarded Newton --------


@_exact
def polynomial(c, x):
    """Value and slope at x of sum_k c[k]·x^k (Horner)."""
    value = c[len(c) - 1]
    slope = 0.0
    for k in range(len(c) - 2, -1, -1):
        slope = slope * x + value
        value = value * x + c[k]
    return value, slope


@_exact
def sign_changes(q):
    """Sign changes of the sequence q, zeros skipped: bounds the roots counted by Descartes."""
    count = 0
    last = 0.0
    for value in q:
        if value != 0.0:
            if last != 0.0 and (value < 0.0) != (last < 0.0):
                count += 1
            last = value
    return count


@_exact
def bracketed_root(c, a, b, fa, fb, guess):
    """The root in (a, b) of a polynomial that changes sign once there (P(a) = fa, P(b) = fb),
    to about 1e-12 (the caller polishes it): Newton from ``guess`` (else the secant point), kept
    inside the shrinking bracket, bisection when a step leaves it."""
    x = guess
    if not (a < x < b):
        x = a - fa * (b - a) / (fb - fa)
    if not (a < x < b):
        x = 0.5 * (a + b)
    for _ in range(200):
        f, slope = polynomial(c, x)
        if f == 0.0:
            return x
        if (f < 0.0) == (fa < 0.0):
            a, fa = x, f
        else:
            b = x
        step = x - f / slope if slope != 0.0 else a
        if not (a < step < b):
            step = 0.5 * (a + b)  # bisection: never the last step
        elif abs(step - x) <= 1e-6 * (1.0 + abs(x)):
            return step  # a small Newton step: the error is now of its square
        x = step
    return x


@_exact
def descartes_count(c, a, b):
    """Sign changes of (1 + t)^n·P(a + (b - a)/(1 + t)): an upper bound of the roots in (a, b),
    exact when 0 or 1."""
    n = len(c) - 1
    p = np.empty(n + 1)
    for k in range(n + 1):
        p[k] = c[k]
    for i in range(n):  # P(a + y)
        for j in range(n - 1, i - 1, -1):
            p[j] += a * p[j + 1]
    scale = 1.0
    for k in range(n + 1):  # P(a + (b - a)·y)
        p[k] *= scale
        scale *= b - a
    r = p[::-1].copy()
    for i in range(n):  # reversed, shifted by 1
        for j in range(n - 1, i - 1, -1):
            r[j] += r[j + 1]
    return sign_changes(r)


@_exact
def subdivided_root(c, lo, hi, guess):
    """Largest root in (lo, hi] by bisection of the interval until each piece holds one root (a
    root exactly at lo is none, as in ``root_in_interval``)."""
    stack = np.empty(256)
    stack[0] = lo
    stack[1] = hi
    top = 1
    while top > 0:
        top -= 1
        a = stack[2 * top]
        b = stack[2 * top + 1]
        if polynomial(c, b)[0] == 0.0:
            return b
        changes = descartes_count(c, a, b)
        fa = polynomial(c, a)[0]
        if changes == 0:
            if fa == 0.0 and a > lo:
                return a
            continue
        if changes == 1 and fa != 0.0:
            return bracketed_root(c, a, b, fa, polynomial(c, b)[0], guess)
        m = 0.5 * (a + b)
        if b - a <= 1e-12 or top >= 126:
            return m  # a multiple root
        stack[2 * top] = a
        stack[2 * top + 1] = m
        stack[2 * top + 2] = m
        stack[2 * top + 3] = b
        top += 2
    return math.nan


@_exact
def root_in_interval(c, q, lo, hi, guess, candidate, last_step):
    """Largest real root in (lo, hi] of sum_k c[k]·W^k, NaN if none. q holds the coefficients
    of (1 + t)^n·P((lo + hi·t)/(1 + t)), so q[0] = P(lo) and q[n] = P(hi): one sign change
    means exactly one root inside. ``candidate`` (Newton's, whose last step was ``last_step``)
    is that root when it lies inside and the step was tiny; ``guess`` (any value, NaN included)
    only speeds the search up. A root at lo, or within ``LOWER_END`` of it, is none (see there)."""
    f_lo = q[0]
    f_hi = q[len(q) - 1]
    changes = sign_changes(q)
    lowest = lo + LOWER_END * (hi - lo)
    if changes == 1 and lowest < candidate < hi and abs(last_step) <= 1e-6 * (1.0 + abs(candidate)):
        return candidate
    if f_hi == 0.0:
        return hi
    if changes == 0:
        return math.nan
    if changes == 1 and f_lo != 0.0:
        root = bracketed_root(c, lo, hi, f_lo, f_hi, guess)
    else:
        root = subdivided_root(c, lo, hi, guess)
    return root if root > lowest else math.nan


LOWER_END = 1e-4
"""``root_in_interval`` takes no root within this fraction of the interval's width from its lower
end: there, whether the polynomial's value at lo rounds to zero, or to a small value of either
sign, decides between a root and none, and that depends on where a backend fuses multiply-adds.
A double root at lo (the rY solve has one at some poses on the search box's edge) moves by the
square root of the rounding, and the search, which stops at Newton steps of 1e-6, finds it within
about 2e-6: this margin holds both. For the rY solve it refuses rY within 2e-4 rad of -pi/2, a
degenerate pose (links C and E) far outside any workspace (whose rY lie above -1.1 rad)."""


# -- linear algebra -------------------------------------------------------------------------


@_exact
def solve_in_place(a, b):
    """Solve a·x = b by Gaussian elimination with partial pivoting; x replaces b, a is destroyed.
    Returns the sign of det(a) (+1, -1), or 0 when a pivot vanishes or is NaN (singular)."""
    m = b.shape[0]
    sign = 1
    for k in range(m):
        p = k
        for i in range(k + 1, m):
            if abs(a[i, k]) > abs(a[p, k]):
                p = i
        if not abs(a[p, k]) > 0.0:
            return 0
        if p != k:
            sign = -sign
            for j in range(m):
                a[k, j], a[p, j] = a[p, j], a[k, j]
            b[k], b[p] = b[p], b[k]
        if a[k, k] < 0.0:
            sign = -sign
        for i in range(k + 1, m):
            f = a[i, k] / a[k, k]
            for j in range(k + 1, m):
                a[i, j] -= f * a[k, j]
            b[i] -= f * b[k]
    for k in range(m - 1, -1, -1):
        s = b[k]
        for j in range(k + 1, m):
            s -= a[k, j] * b[j]
        b[k] = s / a[k, k]
    return sign


# -- forward kinematics: damped Newton on the loop-closure constraints (eq. 4.1) -------------
#
# Newton solves the constraint rows ``FK_ROWS``, each step halved until the squared residual
# decreases and clamped to the search bounds (eq. 4.2-4.3). A solution is accepted when all six
# residuals are below ``FK_RESIDUAL_TOLERANCE`` and the inverse kinematics of its task
# coordinates holds (every carriage ahead of its platform joints) and gives back q and rY: the
# machine's assembly mode.
#
# Cold start: the seeds in order (each shifted along X by the mean offset of the tracked
# actuators, rY from its inverse kinematics) until one converges; then Newton from the solution
# stepped along the least singular direction of the Newton matrix looks for a second pose.
# Found: the sample is ambiguous and the pose in the nominal aspect (the sign of det(dr/dz) at
# the workspace centre) is returned. Warm start: Newton from the guess, else continuation in q
# from the guess's own actuator positions; accepted only in the guess's aspect, else the sample
# starts cold.


@_exact
def workspace():
    """Scratch of one solve, two arrays (``vectors``, ``matrices``) whose rows are the scratch
    arrays, so that a call passes two arrays however many it uses (Numba counts the references to
    each array a function holds, an atomic increment and decrement per array and call: with the
    workspace a tuple of twelve arrays, over half of the warm solve's time). ``vectors``
    (rows ``W_*``, max(6, m) wide): residual, trial pose, trial residual, step; q, rY and link X
    extents of the inverse kinematics; two of n the caller may use between solves (the
    composites' task rates). ``matrices`` (``W_*`` too, (6, m) each): jacobian, trial jacobian,
    Newton matrix (its first m rows)."""
    return np.empty((9, max(6, FK_M))), np.empty((3, 6, FK_M))


@_exact
def branch_workspace():
    """Scratch of the branch search and the warm start (kept apart so that the Newton loop
    passes only its own), as ``workspace``: ``vectors`` (rows ``B_*``): the first solution, the
    guess, the branch direction, q of the guess and along the continuation path; ``matrices``:
    one (m, m) matrix."""
    return np.empty((5, max(6, FK_M))), np.empty((1, FK_M, FK_M))


@_exact
def task_rates(work):
    """The two arrays of n of ``work`` the caller may use between solves (task rate, acceleration)."""
    vectors = work[0]
    return vectors[W_RATE, :FK_N], vectors[W_ACCELERATION, :FK_N]


@_exact
def newton_matrix(jacobian, matrix):
    """The rows ``FK_ROWS`` of dr/dz into ``matrix``."""
    for a in range(FK_M):
        for j in range(FK_M):
            matrix[a, j] = jacobian[FK_ROWS[a], j]


@_contract
def aspect(q, pose, work, matrix):
    """Sign of det(dr/dz) at (q, pose): which side of the type-2 singularities the pose is on
    (0 when singular). Uses the trial and step scratch of ``work``."""
    vectors, matrices = work
    trial_residual, trial_jacobian, step = vectors[W_TRIAL_RESIDUAL], matrices[W_TRIAL_JACOBIAN], vectors[W_STEP, :FK_M]
    constraint_residuals(q, pose, trial_residual, trial_jacobian)
    newton_matrix(trial_jacobian, matrix)
    return solve_in_place(matrix, step)


@_exact
def least_singular_direction(jacobian, work, scratch, v):
    """Unit vector v along the least singular direction of the Newton matrix A: inverse
    iteration v <- A^-1·A^-T·v from (1, ..., 1)/sqrt(m). False when A is singular."""
    matrix = work[1][W_MATRIX, :FK_M]
    m = FK_M
    for j in range(m):
        v[j] = 1.0 / math.sqrt(m)
    for _ in range(FK_INVERSE_ITERATIONS):
        newton_matrix(jacobian, matrix)
        for a in range(m):
            for j in range(m):
                scratch[a, j] = matrix[j, a]
        if not solve_in_place(scratch, v):
            return False
        newton_matrix(jacobian, matrix)
        if not solve_in_place(matrix, v):
            return False
        norm = 0.0
        for j in range(m):
            norm += v[j] * v[j]
        norm = math.sqrt(norm)
        if not (norm > 0.0 and norm < math.inf):
            return False
        for j in range(m):
            v[j] /= norm
    return True


@_exact
def solved_merit(residual):
    """Sum of squares and largest magnitude of the residuals Newton solves (NaN propagates)."""
    merit = 0.0
    worst = 0.0
    for i in FK_ROWS:
        merit += residual[i] * residual[i]
        if abs(residual[i]) > worst or residual[i] != residual[i]:
            worst = abs(residual[i])
    return merit, worst


@_contract
def newton(q, pose, work, max_iterations):
    """Damped Newton from ``pose`` (updated in place). Returns (converged, iterations, aspect):
    ``aspect`` the sign of det(dr/dz) at the start (0 when no step was taken); the residual and
    jacobian of ``work`` hold their values at the final pose."""
    m = FK_M
    vectors, matrices = work
    residual, trial_residual = vectors[W_RESIDUAL], vectors[W_TRIAL_RESIDUAL]
    trial, step = vectors[W_TRIAL, :m], vectors[W_STEP, :m]
    jacobian, trial_jacobian, matrix = matrices[W_JACOBIAN], matrices[W_TRIAL_JACOBIAN], matrices[W_MATRIX, :m]
    constraint_residuals(q, pose, residual, jacobian)
    merit, worst = solved_merit(residual)
    sign_at_start = 0
    for iteration in range(max_iterations):
        if worst <= FK_CONVERGED:
            return True, iteration, sign_at_start
        newton_matrix(jacobian, matrix)
        for a in range(m):
            step[a] = -residual[FK_ROWS[a]]
        sign = solve_in_place(matrix, step)
        if sign == 0:
            return False, iteration, sign_at_start
        if iteration == 0:
            sign_at_start = sign
        alpha = 1.0
        accepted = False
        for _ in range(FK_MAX_HALVINGS):
            for j in range(m):
                trial[j] = min(max(pose[j] + alpha * step[j], FK_LOWER[j]), FK_UPPER[j])
            constraint_residuals(q, trial, trial_residual, trial_jacobian)
            trial_merit, trial_worst = solved_merit(trial_residual)
            if trial_merit <= (1.0 - 1e-4 * alpha) * merit:
                accepted = True
                break
            alpha *= 0.5
        if not accepted:  # no decrease left: converged to rounding, or stuck
            return worst <= FK_RESIDUAL_TOLERANCE, iteration, sign_at_start
        for j in range(m):
            pose[j] = trial[j]
        for k in range(6):
            residual[k] = trial_residual[k]
            for j in range(m):
                jacobian[k, j] = trial_jacobian[k, j]
        merit, worst = trial_merit, trial_worst
    return worst <= FK_CONVERGED, max_iterations, sign_at_start


@_exact
def final_aspect(work, matrix):
    """Sign of det(dr/dz) at the pose Newton ended on (its jacobian in ``work``)."""
    jacobian, step = work[1][W_JACOBIAN], work[0][W_STEP, :FK_M]
    newton_matrix(jacobian, matrix)
    return solve_in_place(matrix, step)


@_contract
def verify(q, pose, work):
    """0 when all six residuals are small and the inverse kinematics of ``pose`` gives back q
    and rY; else the status."""
    n = FK_N
    vectors = work[0]
    residual, q_check, ry_check, extents = vectors[W_RESIDUAL], vectors[W_Q, :n], vectors[W_RY, :1], vectors[W_EXTENTS]
    for k in range(6):
        if not abs(residual[k]) <= FK_RESIDUAL_TOLERANCE:
            return FK_NOT_CONVERGED
    if actuator_positions(pose[:n], q_check, ry_check, extents) != 0:
        return FK_OTHER_ASSEMBLY
    for i in range(n):
        if not abs(q_check[i] - q[i]) <= FK_ROUND_TRIP_TOLERANCE:
            return FK_OTHER_ASSEMBLY
    if not abs(ry_check[0] - pose[n]) <= FK_ROUND_TRIP_TOLERANCE:
        return FK_OTHER_ASSEMBLY
    return 0


@_exact
def distinct(a, b):
    """Whether two poses differ by more than ``FK_DISTINCT`` in some coordinate."""
    for j in range(FK_M):
        if not abs(a[j] - b[j]) <= FK_DISTINCT:
            return True
    return False


@_contract
def seed(q, s, pose, work):
    """Cold-start seed ``s`` for q into ``pose``; False when the seed itself is unreachable."""
    n = FK_N
    vectors = work[0]
    q_seed, ry_seed, extents = vectors[W_Q, :n], vectors[W_RY, :1], vectors[W_EXTENTS]
    for j in range(n):
        pose[j] = FK_SEEDS[s, j]
    if actuator_positions(pose[:n], q_seed, ry_seed, extents) != 0:
        return False
    shift = 0.0
    for k in range(FK_TRACKED):
        shift += q[k] - q_seed[k]
    pose[0] += shift / FK_TRACKED
    pose[n] = ry_seed[0]
    return True


@_contract
def cold(q, pose, work, extra):
    """Cold start into ``pose``. Returns (status, iterations, ambiguous)."""
    n = FK_N
    m = FK_M
    total = 0
    status = FK_NOT_CONVERGED
    found = False
    for s in range(FK_SEEDS.shape[0]):
        if not seed(q, s, pose, work):
            continue
        converged, iterations, _ = newton(q, pose, work, FK_MAX_ITERATIONS)
        total += iterations
        if converged:
            verdict = verify(q, pose, work)
            if verdict == 0:
                found = True
                break
            if verdict == FK_OTHER_ASSEMBLY:
                status = verdict
    if not found:
        pose[:] = math.nan
        return status, total, False
    first, direction, matrix = extra[0][B_FIRST, :m], extra[0][B_DIRECTION, :m], extra[1][0]
    first[:] = pose
    ambiguous = False
    if least_singular_direction(work[1][W_JACOBIAN], work, matrix, direction):
        for step in FK_BRANCH_STEPS:
            for j in range(m):
                pose[j] = min(max(first[j] + step * direction[j], FK_LOWER[j]), FK_UPPER[j])
            converged, iterations, _ = newton(q, pose, work, FK_BRANCH_ITERATIONS)
            total += iterations
            if converged and verify(q, pose, work) == 0 and distinct(pose, first):
                ambiguous = True
                break
    if ambiguous:  # prefer the pose in the workspace centre's aspect
        centre, q_centre = extra[0][B_GUESS, :m], extra[0][B_Q_PATH, :n]
        ry_centre, extents = work[0][W_RY, :1], work[0][W_EXTENTS]
        for j in range(n):
            centre[j] = FK_SEEDS[0, j]
        actuator_positions(centre[:n], q_centre, ry_centre, extents)
        centre[n] = ry_centre[0]
        nominal = aspect(q_centre, centre, work, matrix)
        if aspect(q, pose, work, matrix) != nominal or aspect(q, first, work, matrix) == nominal:
            pose[:] = first
    else:
        pose[:] = first
    constraint_residuals(q, pose, work[0][W_RESIDUAL], work[1][W_JACOBIAN])
    return 0, total, ambiguous


@_contract_inline
def warm(q, pose, work, extra):
    """Warm start from the guess in ``pose``: (found, iterations). Only a pose in the guess's
    aspect is accepted: Newton from the guess, else continuation in q from the guess's own
    actuator positions."""
    n = FK_N
    guess, matrix = extra[0][B_GUESS, :FK_M], extra[1][0]
    guess[:] = pose
    converged, total, start_aspect = newton(q, pose, work, FK_MAX_ITERATIONS)
    if converged and verify(q, pose, work) == 0:
        if total == 0:
            return True, total
        if final_aspect(work, matrix) == start_aspect:
            return True, total
    if start_aspect == 0:
        start_aspect = aspect(q, guess, work, matrix)
    q_guess, q_path = extra[0][B_Q_GUESS, :n], extra[0][B_Q_PATH, :n]
    ry_guess = work[0][W_RY, :1]
    if actuator_positions(guess[:n], q_guess, ry_guess, work[0][W_EXTENTS]) != 0:
        return False, total
    pose[:] = guess
    pose[n] = ry_guess[0]
    for k in range(1, FK_CONTINUATION_STEPS + 1):
        t = k / FK_CONTINUATION_STEPS
        for i in range(n):
            q_path[i] = q_guess[i] + t * (q[i] - q_guess[i])
        converged, iterations, _ = newton(q_path, pose, work, FK_MAX_ITERATIONS)
        total += iterations
        if not converged:
            return False, total
    # at q itself, not the path's last rounding of it:
    constraint_residuals(q, pose, work[0][W_RESIDUAL], work[1][W_JACOBIAN])
    return verify(q, pose, work) == 0 and aspect(q, pose, work, matrix) == start_aspect, total


@_contract_inline
def solve(q, pose, work, extra):
    """Forward kinematics of q into ``pose``, warm from it when its first entry is not NaN.
    Returns (status, iterations, ambiguous); a failed solve leaves ``pose`` NaN and the residual
    of ``work`` at its last trial."""
    total = 0
    if pose[0] == pose[0]:
        found, total = warm(q, pose, work, extra)
        if found:
            return 0, total, False
    status, iterations, ambiguous = cold(q, pose, work, extra)
    return status, total + iterations, ambiguous


# -- batches: the warm-start rule -----------------------------------------------------------
#
# ``sample(i, args, pose_i, work, extra) -> status`` solves sample i (its inputs and outputs
# in the tuple ``args``) from the guess in ``pose_i``; ``stands(i, args, iterations)`` records
# that sample i, a chunk's first, keeps its cold-start pose though ``iterations`` warm ones
# found it too.


@_exact
def ignore_stands(i, args, iterations):
    """A ``stands`` that records nothing (a batch with no iteration count to correct)."""


@_exact
def chunk_count(n):
    """The chunks of a batch of n samples."""
    return (n + FK_CHUNK - 1) // FK_CHUNK


@_contract
def run_chunk(args, pose, status, warm_start, c):
    """Chunk c of the batch, its samples in order, in its own workspace: its first sample cold
    (chunk 0 warm-starting: from what ``pose[0]`` holds on entry), each later one from its
    predecessor's pose when ``warm_start``, else cold."""
    n = status.shape[0]
    start, stop = c * FK_CHUNK, min(n, (c + 1) * FK_CHUNK)
    work = workspace()
    extra = branch_workspace()
    if c > 0 or not warm_start:
        pose[start, :] = math.nan
    _run(args, pose, status, warm_start, start, stop, work, extra)


@_contract_inline
def _run(args, pose, status, warm_start, start, stop, work, extra):
    for i in range(start, stop):
        if i > start:
            for j in range(FK_M):
                pose[i, j] = pose[i - 1, j] if warm_start else math.nan
        status[i] = sample(i, args, pose[i], work, extra)


@_contract
def rejoin_pass(q, args, pose, status, warm_start):
    """After every chunk ran (``run_chunk``), join them as one sequential pass would: each
    chunk's first sample solved again warm from its predecessor; when that finds another pose
    (or none where the cold start found one, or the reverse) the chunk runs again in order from
    there; the same pose to ``FK_DISTINCT``: the chunk stands (any split at whole chunks then
    gives the same bits) and its first sample counts as warm-started. Nothing to do cold."""
    if not warm_start:
        return
    n = status.shape[0]
    work = workspace()
    extra = branch_workspace()
    trial = np.empty(FK_M)
    for c in range(1, chunk_count(n)):
        start, stop = c * FK_CHUNK, min(n, (c + 1) * FK_CHUNK)
        if not pose[start - 1, 0] == pose[start - 1, 0]:
            continue  # the previous sample failed: this one starts cold in one pass too
        trial[:] = pose[start - 1]
        iterations = solve(q[start], trial, work, extra)[1]
        if (trial[0] == trial[0]) != (pose[start, 0] == pose[start, 0]):
            rejoin = True
        else:
            rejoin = trial[0] == trial[0] and distinct(trial, pose[start])
        if rejoin:
            pose[start] = pose[start - 1]
            _run(args, pose, status, warm_start, start, stop, work, extra)
        else:
            stands(start, args, iterations)


@_contract
def run_batch(q, args, pose, status, warm_start):
    """The whole batch in the calling thread: every chunk, then the rejoin pass (the same bits
    as the chunks run in threads)."""
    for c in range(chunk_count(status.shape[0])):
        run_chunk(args, pose, status, warm_start, c)
    rejoin_pass(q, args, pose, status, warm_start)


_MACHINE_NAMES = ("FK", "constraint_residuals", "actuator_positions")
_BATCH_NAMES = ("sample", "stands")
_BATCH_FUNCTIONS = ("run_chunk", "_run", "rejoin_pass", "run_batch")


def _functions() -> dict:
    """The functions of this module that ``bind`` copies, by name, in source order."""
    return {name: f for name, f in globals().items() if callable(f) and hasattr(f, "_gtau_flags")}


def _copy(function, namespace: dict, compile: bool):
    copy = types.FunctionType(function.__code__, namespace, function.__name__, function.__defaults__)
    copy.__doc__ = function.__doc__
    copy.__qualname__ = function.__qualname__
    if not compile:
        return copy
    if numba is None:
        raise ImportError("the Numba kernels need numba, which is not installed: pip install numba")
    return numba.njit(**function._gtau_flags)(copy)


def bind(namespace: dict, compile: bool = True) -> dict:
    """Copies of the solvers whose globals are ``namespace``, stored into it: the generated module
    passes its ``globals()``, which define ``FK`` (an ``FkProblem``; its fields are added as
    ``FK_<FIELD>``, with ``FK_M``, ``FK_N``), ``constraint_residuals`` and ``actuator_positions``;
    the workspace rows ``W_*``, ``B_*`` and the constants of ``quarter_turns`` are added too.
    Compiled with ``numba.njit`` (no cache of their own: they compile into the cached entry
    points that call them), or plain Python when ``compile`` is false (the numpy backend). A
    name the namespace defines already is refused (``math`` and ``np`` are added when missing).
    Returns ``namespace``."""
    for name, module in (("math", math), ("np", np)):
        if namespace.setdefault(name, module) is not module:
            raise ValueError(f"bind: the namespace's {name!r} is not the {module.__name__} module")
    constants: dict[str, Any] = dict(_ROWS) | {
        "PI_2_PARTS": PI_2_PARTS,
        "ROUNDING_SHIFT": ROUNDING_SHIFT,
        "LOWER_END": LOWER_END,
    }
    problem = namespace.get("FK")
    if problem is not None:
        constants |= {"FK_M": int(problem.lower.shape[0]), "FK_N": int(problem.seeds.shape[1])}
        constants |= {f"FK_{name.upper()}": getattr(problem, name) for name in problem._fields}
        constants["FK_ROWS"] = tuple(int(r) for r in problem.rows)
    for name, value in constants.items():
        if name not in namespace:
            namespace[name] = value
        elif not np.array_equal(namespace[name], value):
            raise ValueError(f"bind: the namespace's {name} is not {'FK' if name[:3] == 'FK_' else 'the solvers'}'s")
    for name, function in _functions().items():
        if name in _BATCH_FUNCTIONS:
            continue
        if name in namespace:
            raise ValueError(f"bind: the namespace defines {name!r} already")
        namespace[name] = _copy(function, namespace, compile)
    return namespace


def batch_functions(namespace: dict, sample, stands, compile: bool = True) -> tuple:
    """``(run_chunk, rejoin_pass, run_batch)`` of one batched function: ``sample(i, args, pose_i,
    work, extra) -> status`` solves sample i, ``stands(i, args, iterations)`` records a chunk's
    first sample that kept its pose (see the batches section); the other names from the
    ``namespace`` that ``bind`` filled."""
    scope = dict(namespace)
    scope["sample"] = sample
    scope["stands"] = stands
    functions = _functions()
    for name in _BATCH_FUNCTIONS:
        scope[name] = _copy(functions[name], scope, compile)
    return scope["run_chunk"], scope["rejoin_pass"], scope["run_batch"]
