/* gtau_solvers.h: the hand-written numerics of the generated gtau C kernels (header-only C99).
 *
 * A generated <machine>.c includes this file after its kernels' declarations; the kernels hold
 * the generated math, this file the numerics around it, the same for every machine:
 *   - real roots of a polynomial in an interval (Descartes' rule of signs, safeguarded Newton):
 *     the rY solve of the inverse kinematics (gtau_root_in_interval);
 *   - Gaussian elimination with partial pivoting (gtau_solve_in_place);
 *   - the forward kinematics: damped Newton on loop-closure constraints, cold from seeds with a
 *     search for a second assembly, warm from a guess with continuation in q, batches in chunks
 *     with a rejoin pass, and joint-space composites (gtau_fk_solve, gtau_fk_batch), over the
 *     machine's kernels and constants held in a gtau_fk_problem.
 * Every function is static (one copy per translation unit: the compiler sees the one problem a
 * machine passes, calls its kernels directly and specializes the loops to its sizes) and marked
 * unused, as a translation unit uses only some. The linear algebra is inlined into its callers
 * (always_inline with GCC and Clang), where the pose size is then a constant: measured as the
 * instructions of a warm forward kinematics, the same as loops written for that size (a
 * function of the pose size took 16% more on the 3-DOF machine); gtau_clamp is not inlined
 * (see there).
 * No allocation, no global state, no errno: a failure is a status code or NaN.
 *
 * NaN rule: NaN fails every test. Each tolerance test is written so that a NaN makes it fail
 * (!(|r| <= tol)), the largest residual magnitude propagates NaN, a NaN pivot is a singular
 * matrix, clamping keeps a NaN (and a NaN trial is then rejected), and a NaN guess or q gives a
 * cold start or a failed status, never a pose that looks solved.
 *
 * The reference semantics are those of the Numba twin (gtau_runtime/support/solvers.py): the
 * same steps in the same order and the same tests (Python's min and max for the bounds), so both
 * backends return the same statuses, ambiguity flags and poses (to rounding: each fuses
 * multiply-adds where its compiler chooses) and, but where that rounding decides a convergence
 * test, the same iteration counts.
 *
 * Units: poses in m and rad (the task coordinates, then rY), actuator positions q in m,
 * loop-closure residuals in m^2; the root solver works in the units of its interval.
 */
#ifndef GTAU_SOLVERS_H
#define GTAU_SOLVERS_H

#include <math.h>
#include <stddef.h>

#if defined(__GNUC__) || defined(__clang__)
#define GTAU_SOLVER static __attribute__((unused))
#define GTAU_SOLVER_INLINE static inline __attribute__((always_inline, unused))
#define GTAU_SOLVER_NOINLINE static __attribute__((noinline, unused))
#else
#define GTAU_SOLVER static
#define GTAU_SOLVER_INLINE static inline
#define GTAU_SOLVER_NOINLINE static
#endif
#define GTAU_NAN ((double)NAN) /* <math.h>'s NAN and INFINITY are floats */
#define GTAU_INFINITY ((double)INFINITY)

/* -- real roots in an interval (rY solve): Descartes' rule of signs, safeguarded Newton ------
 * A polynomial of degree n (1 <= n <= GTAU_MAX_DEGREE) is c[0..n], P(x) = sum_k c[k] x^k. */

#define GTAU_MAX_DEGREE 15

/* P(x) by Horner's rule; its slope P'(x) in *slope. */
GTAU_SOLVER double gtau_polynomial(int n, const double *c, double x, double *slope)
{
    double value = c[n], d = 0.0;
    for (int k = n - 1; k >= 0; --k) {
        d = d * x + value;
        value = value * x + c[k];
    }
    *slope = d;
    return value;
}

/* Sign changes of q[0..n], zeros skipped (a NaN counts as positive): bounds the roots counted
 * by Descartes' rule. */
GTAU_SOLVER int gtau_sign_changes(int n, const double *q)
{
    int count = 0;
    double last = 0.0;
    for (int k = 0; k <= n; ++k) {
        if (q[k] != 0.0) {
            if (last != 0.0 && ((q[k] < 0.0) != (last < 0.0))) ++count;
            last = q[k];
        }
    }
    return count;
}

/* The root in (a, b) of a P that changes sign once there (P(a) = fa, P(b) = fb), to about 1e-12
 * (the caller polishes it): Newton from guess (else the secant point, else the midpoint), kept
 * inside the shrinking bracket, bisection when a step leaves it; at most 200 steps. */
GTAU_SOLVER double gtau_bracketed_root(int n, const double *c, double a, double b, double fa, double fb,
                                       double guess)
{
    double slope;
    double x = guess;
    if (!(a < x && x < b)) x = a - fa * (b - a) / (fb - fa);
    if (!(a < x && x < b)) x = 0.5 * (a + b);
    for (int i = 0; i < 200; ++i) {
        const double f = gtau_polynomial(n, c, x, &slope);
        if (f == 0.0) return x;
        if ((f < 0.0) == (fa < 0.0)) {
            a = x;
            fa = f;
        } else {
            b = x;
        }
        double step = slope != 0.0 ? x - f / slope : a;
        if (!(a < step && step < b))
            step = 0.5 * (a + b); /* bisection: never the last step */
        else if (fabs(step - x) <= 1e-6 * (1.0 + fabs(x)))
            return step; /* a small Newton step: the error is now of its square */
        x = step;
    }
    return x;
}

/* Sign changes of (1 + t)^n P(a + (b - a)/(1 + t)): an upper bound of the number of roots in
 * (a, b), exact when 0 or 1. */
GTAU_SOLVER int gtau_descartes_count(int n, const double *c, double a, double b)
{
    double p[GTAU_MAX_DEGREE + 1], r[GTAU_MAX_DEGREE + 1], scale = 1.0;
    for (int k = 0; k <= n; ++k) p[k] = c[k];
    for (int i = 0; i < n; ++i) /* P(a + y) */
        for (int j = n - 1; j >= i; --j) p[j] += a * p[j + 1];
    for (int k = 0; k <= n; ++k) { /* P(a + (b - a) y) */
        p[k] *= scale;
        scale *= b - a;
    }
    for (int k = 0; k <= n; ++k) r[k] = p[n - k]; /* reversed, shifted by 1 */
    for (int i = 0; i < n; ++i)
        for (int j = n - 1; j >= i; --j) r[j] += r[j + 1];
    return gtau_sign_changes(n, r);
}

/* The largest root in (lo, hi], by halving the interval until each piece holds one root (a
 * piece of width 1e-12, or a stack 126 pieces deep, that still counts several: its midpoint, a
 * multiple root); NaN when none (a root exactly at lo is not one: see gtau_root_in_interval). */
GTAU_SOLVER double gtau_subdivided_root(int n, const double *c, double lo, double hi, double guess)
{
    double stack[256], slope;
    int top = 1;
    stack[0] = lo;
    stack[1] = hi;
    while (top > 0) {
        --top;
        const double a = stack[2 * top], b = stack[2 * top + 1];
        if (gtau_polynomial(n, c, b, &slope) == 0.0) return b;
        const int changes = gtau_descartes_count(n, c, a, b);
        const double fa = gtau_polynomial(n, c, a, &slope);
        if (changes == 0) {
            if (fa == 0.0 && a > lo) return a;
            continue;
        }
        if (changes == 1 && fa != 0.0)
            return gtau_bracketed_root(n, c, a, b, fa, gtau_polynomial(n, c, b, &slope), guess);
        const double m = 0.5 * (a + b);
        if (b - a <= 1e-12 || top >= 126) return m; /* a multiple root */
        stack[2 * top] = a;
        stack[2 * top + 1] = m;
        stack[2 * top + 2] = m;
        stack[2 * top + 3] = b;
        top += 2;
    }
    return GTAU_NAN;
}

/* The largest real root in (lo, hi] of P = c[0..n], NaN when there is none (units: those of
 * lo, hi; the rY solve passes W = tan(rY/2)). q[0..n] holds the coefficients of
 * (1 + t)^n P((lo + hi t)/(1 + t)), so q[0] = P(lo), q[n] = P(hi), and one sign change means
 * exactly one root inside. candidate (Newton's root, whose last step was last_step) is returned
 * when q changes sign once, it lies inside and the step was below 1e-6 (1 + |candidate|); guess
 * (any value, NaN included) only speeds the search up. A root of odd multiplicity is found to
 * rounding; one of even multiplicity (P touches 0 without changing sign) only where rounding
 * makes P change sign or a piece of the subdivision ends on it, else the search goes on below
 * it. NaN coefficients give NaN or a point of the interval, never a crash. A root at lo, or
 * within GTAU_LOWER_END of the interval's width from it, is none: whether P(lo) rounds to zero,
 * or to a small value of either sign, decides there between a root and none, and that depends on
 * where a compiler fused multiply-adds (solvers.LOWER_END says why this margin). */
#define GTAU_LOWER_END 1e-4
GTAU_SOLVER double gtau_root_in_interval(int n, const double *c, const double *q, double lo, double hi, double guess,
                                         double candidate, double last_step)
{
    const double f_lo = q[0], f_hi = q[n];
    const int changes = gtau_sign_changes(n, q);
    const double lowest = lo + GTAU_LOWER_END * (hi - lo);
    if (changes == 1 && lowest < candidate && candidate < hi && fabs(last_step) <= 1e-6 * (1.0 + fabs(candidate)))
        return candidate;
    if (f_hi == 0.0) return hi;
    if (changes == 0) return GTAU_NAN;
    const double root = changes == 1 && f_lo != 0.0 ? gtau_bracketed_root(n, c, lo, hi, f_lo, f_hi, guess)
                                                    : gtau_subdivided_root(n, c, lo, hi, guess);
    return root > lowest ? root : GTAU_NAN;
}

/* -- linear systems ------------------------------------------------------------------------ */

/* Solve a x = b (a: m x m, row-major) by Gaussian elimination with partial pivoting; x replaces
 * b, a is destroyed. Returns the sign of det(a), +1 or -1, or 0 when a pivot is zero or NaN (a
 * singular matrix; b is then partly eliminated). A NaN elsewhere ends up in x. */
GTAU_SOLVER_INLINE int gtau_solve_in_place(int m, double *a, double *b)
{
    int sign = 1;
    for (int k = 0; k < m; ++k) {
        int p = k;
        for (int i = k + 1; i < m; ++i)
            if (fabs(a[i * m + k]) > fabs(a[p * m + k])) p = i;
        if (!(fabs(a[p * m + k]) > 0.0)) return 0;
        if (p != k) {
            sign = -sign;
            for (int j = 0; j < m; ++j) {
                const double t = a[k * m + j];
                a[k * m + j] = a[p * m + j];
                a[p * m + j] = t;
            }
            const double t = b[k];
            b[k] = b[p];
            b[p] = t;
        }
        if (a[k * m + k] < 0.0) sign = -sign;
        for (int i = k + 1; i < m; ++i) {
            const double f = a[i * m + k] / a[k * m + k];
            for (int j = k + 1; j < m; ++j) a[i * m + j] -= f * a[k * m + j];
            b[i] -= f * b[k];
        }
    }
    for (int k = m - 1; k >= 0; --k) {
        double s = b[k];
        for (int j = k + 1; j < m; ++j) s -= a[k * m + j] * b[j];
        b[k] = s / a[k * m + k];
    }
    return sign;
}

/* -- forward kinematics: damped Newton on loop-closure constraints ----------------------------
 *
 * The unknown is the pose z = (x, rY): the machine's n task coordinates x, then the platform
 * angle rY (m = n + 1 entries; m, rad). q (n entries, m) are the actuator positions. Newton
 * solves the constraints rows[0..m-1] of the machine's `links` residuals r(q, z) (m^2), each step
 * halved until the squared residual decreases (Armijo, 1e-4) and clamped to [lower, upper]. A
 * pose is accepted when all `links` residuals are within residual_tolerance and the inverse
 * kinematics of its x succeeds (the machine's assembly mode) and gives back q and rY within
 * round_trip_tolerance.
 *
 * Cold start: the seeds in order (each shifted along X by the mean offset of q[0..tracked-1],
 * rY from its inverse kinematics) until one converges; then Newton from that solution stepped
 * by each branch step along the least singular direction of the Newton matrix looks for a second
 * pose. Found: the sample is ambiguous, and the pose in the nominal aspect (the sign of
 * det(dr/dz) at seeds[0], the workspace centre) is returned. Warm start: Newton from the guess,
 * else continuation in q from the guess's own actuator positions; accepted only in the guess's
 * aspect, else the sample starts cold.
 *
 * Status codes: 0, not_converged (no pose within the bounds reproduces q) or other_assembly (q
 * is only reached in another assembly mode); a composite's callback adds its own. A failed solve
 * leaves the pose NaN. */

#define GTAU_FK_MAX 8 /* the largest m, n and links a problem may have (stack scratch) */

/* The machine's constraints: residual (links) and jacobian (links x m, row-major, d r / d z) at
 * (q, pose); returns a status (ignored: a NaN residual fails the tests instead). */
typedef int (*gtau_residuals_fn)(const double *q, const double *pose, double *residual, double *jacobian);
/* The machine's inverse kinematics of task coordinates x (n): q (n), rY (1) and the links'
 * X extents (links); returns 0, or a status when x is out of the machine's assembly mode. */
typedef int (*gtau_inverse_fn)(const double *x, double *q, double *ry, double *extents);
/* Called after sample i solved (status 0) with its pose; returns the sample's status. */
typedef int (*gtau_fk_then_fn)(void *context, size_t i, const double *pose);

/* One machine's forward kinematics: its kernels and constants. m, n, links <= GTAU_FK_MAX. */
typedef struct gtau_fk_problem {
    int m, n, links;              /* pose size (n + 1), actuators, residuals (one per link) */
    const int *rows;              /* [m] the residuals Newton solves */
    const double *lower, *upper;  /* [m] search bounds of the pose; m, rad */
    int n_seeds;                  /* cold-start seeds, */
    const double *seeds;          /* [n_seeds * n] task coordinates, row-major; seeds[0] the centre */
    int n_branch_steps;           /* branch-search steps, */
    const double *branch_steps;   /* [n_branch_steps] along a unit vector; m, rad */
    double converged;             /* Newton stops when every solved |r| <= this; m^2 */
    double residual_tolerance;    /* a pose is verified with every |r| <= this; m^2 */
    double round_trip_tolerance;  /* |q(x) - q|, |rY(x) - rY| <= this; m, rad */
    double distinct;              /* two poses differ by more than this in some coordinate; m, rad */
    int max_iterations;           /* Newton steps from a seed, a guess, a continuation step */
    int max_halvings;             /* step halvings per Newton step */
    int branch_iterations;        /* Newton steps from a branch-search start */
    int inverse_iterations;       /* inverse iterations of the least singular direction */
    int continuation_steps;       /* equal steps in q of the continuation */
    int tracked;                  /* q[0..tracked-1] move by d when the pose moves by d along X */
    size_t chunk;                 /* batches restart cold every chunk samples, then rejoin */
    int not_converged, other_assembly; /* status codes */
    gtau_residuals_fn residuals;
    gtau_inverse_fn actuator_positions;
} gtau_fk_problem;

/* min(max(x, lo), hi) as Python's max and min evaluate it: a NaN x stays NaN (C's fmax would
 * drop it), and so does the sign of a zero. Not inlined, so that the loops clamping a step stay
 * scalar: vectorized (GCC, -mfma, 4 coordinates) they load the Newton step right after its
 * scalar stores, which stalls store forwarding: measured 18% slower warm 3-DOF forward
 * kinematics (408 against 342 ns per call). */
GTAU_SOLVER_NOINLINE double gtau_clamp(double x, double lo, double hi)
{
    x = lo > x ? lo : x;
    return hi < x ? hi : x;
}

/* The rows fk->rows of the jacobian (links x m): the m x m Newton matrix. */
GTAU_SOLVER_INLINE void gtau_fk_newton_matrix(const gtau_fk_problem *fk, const double *jacobian, double *matrix)
{
    for (int a = 0; a < fk->m; ++a)
        for (int j = 0; j < fk->m; ++j) matrix[a * fk->m + j] = jacobian[fk->rows[a] * fk->m + j];
}

/* Sign of det of the Newton matrix of a jacobian (0: singular or NaN). */
GTAU_SOLVER int gtau_fk_jacobian_aspect(const gtau_fk_problem *fk, const double *jacobian)
{
    double matrix[GTAU_FK_MAX * GTAU_FK_MAX], scratch[GTAU_FK_MAX] = {0.0};
    gtau_fk_newton_matrix(fk, jacobian, matrix);
    return gtau_solve_in_place(fk->m, matrix, scratch);
}

/* Sign of det(dr/dz) at (q, pose): which side of the type-2 singularities the pose is on. */
GTAU_SOLVER int gtau_fk_aspect(const gtau_fk_problem *fk, const double *q, const double *pose)
{
    double residual[GTAU_FK_MAX], jacobian[GTAU_FK_MAX * GTAU_FK_MAX];
    fk->residuals(q, pose, residual, jacobian);
    return gtau_fk_jacobian_aspect(fk, jacobian);
}

/* Unit vector v (m) along the least singular direction of the Newton matrix A of a jacobian:
 * inverse_iterations of v <- A^-1 A^-T v from (1, ..., 1)/sqrt(m). 0 when A is singular (or v
 * is not finite), else 1. */
GTAU_SOLVER int gtau_fk_least_singular_direction(const gtau_fk_problem *fk, const double *jacobian, double *v)
{
    const int m = fk->m;
    double matrix[GTAU_FK_MAX * GTAU_FK_MAX], transposed[GTAU_FK_MAX * GTAU_FK_MAX];
    for (int j = 0; j < m; ++j) v[j] = 1.0 / sqrt((double)m);
    for (int iteration = 0; iteration < fk->inverse_iterations; ++iteration) {
        gtau_fk_newton_matrix(fk, jacobian, matrix);
        for (int a = 0; a < m; ++a)
            for (int j = 0; j < m; ++j) transposed[a * m + j] = matrix[j * m + a];
        if (!gtau_solve_in_place(m, transposed, v)) return 0;
        if (!gtau_solve_in_place(m, matrix, v)) return 0;
        double norm = 0.0;
        for (int j = 0; j < m; ++j) norm += v[j] * v[j];
        norm = sqrt(norm);
        if (!(norm > 0.0 && norm < GTAU_INFINITY)) return 0;
        for (int j = 0; j < m; ++j) v[j] /= norm;
    }
    return 1;
}

/* Sum of squares of the residuals Newton solves (m^4); their largest magnitude in *worst (m^2),
 * NaN when one is NaN. */
GTAU_SOLVER double gtau_fk_solved_merit(const gtau_fk_problem *fk, const double *residual, double *worst)
{
    double merit = 0.0, w = 0.0;
    for (int a = 0; a < fk->m; ++a) {
        const double r = residual[fk->rows[a]];
        merit += r * r;
        if (fabs(r) > w || r != r) w = fabs(r);
    }
    *worst = w;
    return merit;
}

/* Damped Newton at q from pose (updated in place), at most max_iterations steps. Returns 1 when
 * converged (every solved |r| <= converged; or no step decreases the merit any more and every
 * solved |r| <= residual_tolerance), else 0 (a singular Newton matrix, or not converged).
 * residual and jacobian hold their values at the final pose; *iterations counts the steps taken;
 * *aspect is the sign of det(dr/dz) at the start (0 when no step was computed). */
GTAU_SOLVER int gtau_fk_newton(const gtau_fk_problem *fk, const double *q, double *pose, double *residual,
                               double *jacobian, int max_iterations, int *iterations, int *aspect)
{
    const int m = fk->m;
    double trial[GTAU_FK_MAX], trial_residual[GTAU_FK_MAX], trial_jacobian[GTAU_FK_MAX * GTAU_FK_MAX];
    double matrix[GTAU_FK_MAX * GTAU_FK_MAX], step[GTAU_FK_MAX], worst;
    fk->residuals(q, pose, residual, jacobian);
    double merit = gtau_fk_solved_merit(fk, residual, &worst);
    *aspect = 0;
    for (int iteration = 0; iteration < max_iterations; ++iteration) {
        *iterations = iteration;
        if (worst <= fk->converged) return 1;
        gtau_fk_newton_matrix(fk, jacobian, matrix);
        for (int a = 0; a < m; ++a) step[a] = -residual[fk->rows[a]];
        const int sign = gtau_solve_in_place(m, matrix, step);
        if (sign == 0) return 0;
        if (iteration == 0) *aspect = sign;
        double alpha = 1.0, trial_merit = 0.0, trial_worst = 0.0;
        int accepted = 0;
        for (int h = 0; h < fk->max_halvings; ++h) {
            for (int j = 0; j < m; ++j) trial[j] = gtau_clamp(pose[j] + alpha * step[j], fk->lower[j], fk->upper[j]);
            fk->residuals(q, trial, trial_residual, trial_jacobian);
            trial_merit = gtau_fk_solved_merit(fk, trial_residual, &trial_worst);
            if (trial_merit <= (1.0 - 1e-4 * alpha) * merit) {
                accepted = 1;
                break;
            }
            alpha *= 0.5;
        }
        if (!accepted) return worst <= fk->residual_tolerance; /* no decrease left: rounding, or stuck */
        for (int j = 0; j < m; ++j) pose[j] = trial[j];
        for (int k = 0; k < fk->links; ++k) residual[k] = trial_residual[k];
        for (int k = 0; k < fk->links * m; ++k) jacobian[k] = trial_jacobian[k];
        merit = trial_merit;
        worst = trial_worst;
    }
    *iterations = max_iterations;
    return worst <= fk->converged;
}

/* 0 when every residual (at pose, in residual) is within residual_tolerance and the inverse
 * kinematics of pose gives back q and rY within round_trip_tolerance; else not_converged (a
 * residual too large) or other_assembly. */
GTAU_SOLVER int gtau_fk_verify(const gtau_fk_problem *fk, const double *q, const double *pose, const double *residual)
{
    double q_check[GTAU_FK_MAX], ry_check[1], extents[GTAU_FK_MAX];
    for (int k = 0; k < fk->links; ++k)
        if (!(fabs(residual[k]) <= fk->residual_tolerance)) return fk->not_converged;
    if (fk->actuator_positions(pose, q_check, ry_check, extents) != 0) return fk->other_assembly;
    for (int i = 0; i < fk->n; ++i)
        if (!(fabs(q_check[i] - q[i]) <= fk->round_trip_tolerance)) return fk->other_assembly;
    if (!(fabs(ry_check[0] - pose[fk->m - 1]) <= fk->round_trip_tolerance)) return fk->other_assembly;
    return 0;
}

/* 1 when poses a and b differ by more than distinct in some coordinate (or one is NaN), else 0. */
GTAU_SOLVER int gtau_fk_distinct(const gtau_fk_problem *fk, const double *a, const double *b)
{
    for (int j = 0; j < fk->m; ++j)
        if (!(fabs(a[j] - b[j]) <= fk->distinct)) return 1;
    return 0;
}

/* Cold-start seed s for q into pose: the seed shifted along X by the mean offset of the tracked
 * actuators, rY from its inverse kinematics. 0 when the seed itself is unreachable, else 1. */
GTAU_SOLVER int gtau_fk_seed(const gtau_fk_problem *fk, const double *q, int s, double *pose)
{
    double q_seed[GTAU_FK_MAX], ry_seed[1], extents[GTAU_FK_MAX];
    for (int j = 0; j < fk->n; ++j) pose[j] = fk->seeds[s * fk->n + j];
    if (fk->actuator_positions(pose, q_seed, ry_seed, extents) != 0) return 0;
    double shift = 0.0;
    for (int k = 0; k < fk->tracked; ++k) shift += q[k] - q_seed[k];
    pose[0] += shift / fk->tracked;
    pose[fk->m - 1] = ry_seed[0];
    return 1;
}

/* Cold start into pose: returns the status (pose NaN unless 0); adds the Newton iterations to
 * *total; *ambiguous = 1 when a second verified pose was found. residual and jacobian are those
 * at the pose returned (on failure: at the last pose tried). */
GTAU_SOLVER int gtau_fk_cold(const gtau_fk_problem *fk, const double *q, double *pose, double *residual,
                             double *jacobian, int *total, int *ambiguous)
{
    const int m = fk->m;
    double first[GTAU_FK_MAX], direction[GTAU_FK_MAX];
    int iterations = 0, aspect = 0, status = fk->not_converged, found = 0;
    *ambiguous = 0;
    for (int s = 0; s < fk->n_seeds && !found; ++s) {
        if (!gtau_fk_seed(fk, q, s, pose)) continue;
        const int converged = gtau_fk_newton(fk, q, pose, residual, jacobian, fk->max_iterations, &iterations, &aspect);
        *total += iterations;
        if (converged) {
            const int verdict = gtau_fk_verify(fk, q, pose, residual);
            if (verdict == 0)
                found = 1;
            else if (verdict == fk->other_assembly)
                status = verdict;
        }
    }
    if (!found) {
        for (int j = 0; j < m; ++j) pose[j] = GTAU_NAN;
        return status;
    }
    for (int j = 0; j < m; ++j) first[j] = pose[j];
    if (gtau_fk_least_singular_direction(fk, jacobian, direction)) {
        for (int b = 0; b < fk->n_branch_steps && !*ambiguous; ++b) {
            for (int j = 0; j < m; ++j)
                pose[j] = gtau_clamp(first[j] + fk->branch_steps[b] * direction[j], fk->lower[j], fk->upper[j]);
            const int converged =
                gtau_fk_newton(fk, q, pose, residual, jacobian, fk->branch_iterations, &iterations, &aspect);
            *total += iterations;
            if (converged && gtau_fk_verify(fk, q, pose, residual) == 0 && gtau_fk_distinct(fk, pose, first))
                *ambiguous = 1;
        }
    }
    int keep_first = 1;
    if (*ambiguous) { /* prefer the pose in the workspace centre's aspect */
        double centre[GTAU_FK_MAX], q_centre[GTAU_FK_MAX], ry_centre[1], extents[GTAU_FK_MAX];
        for (int j = 0; j < fk->n; ++j) centre[j] = fk->seeds[j];
        fk->actuator_positions(centre, q_centre, ry_centre, extents);
        centre[m - 1] = ry_centre[0];
        const int nominal = gtau_fk_aspect(fk, q_centre, centre);
        keep_first = gtau_fk_aspect(fk, q, pose) != nominal || gtau_fk_aspect(fk, q, first) == nominal;
    }
    if (keep_first)
        for (int j = 0; j < m; ++j) pose[j] = first[j];
    fk->residuals(q, pose, residual, jacobian);
    return 0;
}

/* Warm start from the guess in pose: 1 when a verified pose in the guess's aspect was found
 * (into pose), else 0 (pose then holds a failed attempt). Newton from the guess, else
 * continuation in q from the guess's own actuator positions. Adds the iterations to *total. */
GTAU_SOLVER int gtau_fk_warm(const gtau_fk_problem *fk, const double *q, double *pose, double *residual,
                             double *jacobian, int *total)
{
    const int m = fk->m, n = fk->n;
    double guess[GTAU_FK_MAX], q_guess[GTAU_FK_MAX], q_path[GTAU_FK_MAX], ry_guess[1], extents[GTAU_FK_MAX];
    int iterations = 0, aspect = 0, path_aspect = 0;
    for (int j = 0; j < m; ++j) guess[j] = pose[j];
    int converged = gtau_fk_newton(fk, q, pose, residual, jacobian, fk->max_iterations, &iterations, &aspect);
    *total += iterations;
    if (converged && gtau_fk_verify(fk, q, pose, residual) == 0 &&
        (iterations == 0 || gtau_fk_jacobian_aspect(fk, jacobian) == aspect))
        return 1;
    if (aspect == 0) aspect = gtau_fk_aspect(fk, q, guess);
    if (fk->actuator_positions(guess, q_guess, ry_guess, extents) != 0) return 0;
    for (int j = 0; j < m; ++j) pose[j] = guess[j];
    pose[m - 1] = ry_guess[0];
    for (int k = 1; k <= fk->continuation_steps; ++k) {
        const double t = (double)k / fk->continuation_steps;
        for (int i = 0; i < n; ++i) q_path[i] = q_guess[i] + t * (q[i] - q_guess[i]);
        converged = gtau_fk_newton(fk, q_path, pose, residual, jacobian, fk->max_iterations, &iterations, &path_aspect);
        *total += iterations;
        if (!converged) return 0;
    }
    fk->residuals(q, pose, residual, jacobian); /* at q itself, not the path's last rounding of it */
    return gtau_fk_verify(fk, q, pose, residual) == 0 && gtau_fk_aspect(fk, q, pose) == aspect;
}

/* Forward kinematics of q (n; m) into pose (m; m, rad): warm from pose when pose[0] is not NaN,
 * else (or when the warm start fails) cold. Returns the status; a failed solve leaves pose NaN.
 * residual (links; m^2) at the pose, *iterations the Newton iterations spent, *ambiguous 1 when
 * a cold start found a second pose (the one returned is in the workspace centre's aspect). */
GTAU_SOLVER int gtau_fk_solve(const gtau_fk_problem *fk, const double *q, double *pose, double *residual,
                              int *iterations, int *ambiguous)
{
    double jacobian[GTAU_FK_MAX * GTAU_FK_MAX];
    *iterations = 0;
    *ambiguous = 0;
    if (pose[0] == pose[0] && gtau_fk_warm(fk, q, pose, residual, jacobian, iterations)) return 0;
    return gtau_fk_cold(fk, q, pose, residual, jacobian, iterations, ambiguous);
}

/* Sample i of a batch (q: n per sample, pose: m per sample, from its guess): gtau_fk_solve, its
 * residual (links per sample), iterations and ambiguity (1 per sample, as doubles) written
 * where the pointers are not NULL; on success then(context, i, pose) when then is not NULL.
 * Returns the sample's status. */
GTAU_SOLVER int gtau_fk_sample(const gtau_fk_problem *fk, size_t i, const double *q, double *pose, double *residual,
                               double *iterations, double *ambiguous, gtau_fk_then_fn then, void *context)
{
    double scratch[GTAU_FK_MAX];
    int total, two;
    double *r = residual ? residual + (size_t)fk->links * i : scratch;
    int status = gtau_fk_solve(fk, q + (size_t)fk->n * i, pose + (size_t)fk->m * i, r, &total, &two);
    if (iterations) iterations[i] = total;
    if (ambiguous) ambiguous[i] = two ? 1.0 : 0.0;
    if (status == 0 && then) status = then(context, i, pose + (size_t)fk->m * i);
    return status;
}

/* Samples start..stop-1 in order: pose[start] from what it holds, each later one warm from the
 * previous pose when warm, else cold (NaN). */
GTAU_SOLVER void gtau_fk_run(const gtau_fk_problem *fk, size_t start, size_t stop, const double *q, double *pose,
                             double *residual, double *iterations, double *ambiguous, int warm, int *status,
                             gtau_fk_then_fn then, void *context)
{
    const size_t m = (size_t)fk->m;
    for (size_t i = start; i < stop; ++i) {
        if (i > start)
            for (size_t j = 0; j < m; ++j) pose[m * i + j] = warm ? pose[m * (i - 1) + j] : GTAU_NAN;
        status[i] = gtau_fk_sample(fk, i, q, pose, residual, iterations, ambiguous, then, context);
    }
}

/* The forward kinematics of n samples (gtau_fk_sample each; residual, iterations, ambiguous,
 * then may be NULL), status[i] per sample; returns the number of failed samples. With warm,
 * sample 0 starts from what pose[0..m-1] holds on entry (a guess, or NaN: cold) and each later
 * sample from the previous pose, else every sample starts cold. As the Numba batch does (there
 * in parallel, here in order, with the same result): the samples are cut in chunks of
 * fk->chunk, each chunk's first sample cold (sample 0: from its entry guess when warm); then,
 * when warm, each later chunk's first sample is solved again warm from its predecessor's pose
 * (when that is not NaN), and the chunk is solved again in order from there when that gives
 * another pose (beyond distinct) or another success. Otherwise the chunk stands and that
 * sample's iterations become the warm start's, its ambiguity 0. */
GTAU_SOLVER size_t gtau_fk_batch(const gtau_fk_problem *fk, size_t n, const double *q, double *pose, double *residual,
                                 double *iterations, double *ambiguous, int warm, int *status, gtau_fk_then_fn then,
                                 void *context)
{
    const size_t m = (size_t)fk->m, chunk = fk->chunk > 0 ? fk->chunk : 1;
    for (size_t start = 0; start < n; start += chunk) {
        if (start > 0 || !warm)
            for (size_t j = 0; j < m; ++j) pose[m * start + j] = GTAU_NAN;
        gtau_fk_run(fk, start, n - start < chunk ? n : start + chunk, q, pose, residual, iterations, ambiguous, warm,
                    status, then, context);
    }
    for (size_t start = chunk; warm && start < n; start += chunk) {
        const double *before = pose + m * (start - 1);
        double *first = pose + m * start, trial[GTAU_FK_MAX], r[GTAU_FK_MAX];
        int total, two;
        if (!(before[0] == before[0])) continue; /* the previous sample failed: this one starts cold anyway */
        for (size_t j = 0; j < m; ++j) trial[j] = before[j];
        gtau_fk_solve(fk, q + (size_t)fk->n * start, trial, r, &total, &two);
        const int solved = trial[0] == trial[0];
        if (solved != (first[0] == first[0]) || (solved && gtau_fk_distinct(fk, trial, first))) {
            for (size_t j = 0; j < m; ++j) first[j] = before[j];
            gtau_fk_run(fk, start, n - start < chunk ? n : start + chunk, q, pose, residual, iterations, ambiguous,
                        warm, status, then, context);
        } else {
            if (iterations) iterations[start] = total;
            if (ambiguous) ambiguous[start] = 0.0;
        }
    }
    size_t failed = 0;
    for (size_t i = 0; i < n; ++i) failed += status[i] != 0;
    return failed;
}

#endif /* GTAU_SOLVERS_H */
