/* gtau_python.h: the CPython glue of a machine's native module (the runtime's default backend).
 *
 * A generated <machine>_native.c includes its machine's <machine>.c and this file, describes its
 * kernels in tables of gtau_kernel (name, entries per sample of each argument, which are shared
 * by all samples, adapters to the kernels' single-sample and batch functions) and gtau_solver (the
 * same of the forward kinematics and the joint-space composites), and makes the functions below,
 * given those tables, the methods of a CPython extension module named GTAU_MODULE (defined by the
 * build, with its key: one module name per build, so that a rebuilt module loads beside an old
 * one). They take their arguments as objects with the buffer protocol (C-contiguous float64
 * arrays, int32 statuses) and check each one's format, size and writability, naming the kernel and
 * the argument:
 *
 *   kernels() -> tuple of kernel names; solvers() -> tuple of solver names (their indices)
 *   call(k, *arrays) -> status          one sample: NOT_FINITE_INPUT where an input entry is not
 *                                       finite (the kernel is not run), else the kernel's status,
 *                                       else NOT_FINITE_RESULT where an output is not finite
 *   batch(k, n, *arrays, status) -> failed    the kernel's _batch over n samples, without the GIL
 *   solve(s, n, *arrays, warm, status) -> failed    a solver's _batch over n samples, without the GIL
 *   solve_one(s, *arrays) -> status     one sample of a solver, warm from the pose it is given
 *   condition_bound(matrix) -> float   an upper bound of a symmetric matrix's condition number
 *   rk4_step(x, xd, tau, k, theta, h, lower, upper) -> status   one step of simulate's RK4
 *   identity() -> "<geometry sha256> <manifest sha256>" (the generated module's own)
 *
 * No global state but the tables: every function may run in several threads at once.
 */
#ifndef GTAU_PYTHON_H
#define GTAU_PYTHON_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define GTAU_MAX_ARGUMENTS 16
#define GTAU_MAX_DOF 8

typedef int (*gtau_single_fn)(double *const *arrays);
typedef size_t (*gtau_batch_fn)(size_t n, double *const *arrays, int *status);
typedef size_t (*gtau_solver_fn)(size_t n, double *const *arrays, int warm, int *status);

typedef struct {
    const char *name;
    int inputs, outputs;      /* inputs first, then outputs */
    const Py_ssize_t *sizes;  /* entries of one sample of each argument */
    const char *shared;       /* 1 where an argument is shared by all samples (theta) */
    gtau_single_fn single;
    gtau_batch_fn batch;
} gtau_kernel;

typedef struct {
    const char *name;
    int inputs, arguments;    /* the inputs (q, ..., shared extra) come first, then the pose and outputs */
    const Py_ssize_t *sizes;
    const char *shared;
    gtau_single_fn single;    /* one sample: pose in/out, warm from it when finite */
    gtau_solver_fn batch;
} gtau_solver;

/* a buffer's format without a byte-order prefix that names this machine's order ('@', '=', and
   '<' or '>'): numpy gives "=d" for arrays whose dtype spells the order out (distributed's
   deserialized blocks), "d" otherwise */
static const char *gtau_native_format(const char *format)
{
    const unsigned one = 1;
    const char own = *(const unsigned char *)&one ? '<' : '>';
    if (format != NULL && (format[0] == '@' || format[0] == '=' || format[0] == own)) return format + 1;
    return format;
}

static int gtau_view(PyObject *object, Py_buffer *view, int writable, const char *format, Py_ssize_t items,
                     const char *function, int argument)
{
    if (PyObject_GetBuffer(object, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0) {
        PyErr_Format(PyExc_TypeError, "%s: argument %d must be a C-contiguous%s array", function, argument,
                     writable ? " writable" : "");
        return -1;
    }
    const Py_ssize_t itemsize = format[0] == 'd' ? 8 : 4;
    if (view->itemsize != itemsize || view->format == NULL || strcmp(gtau_native_format(view->format), format) != 0) {
        PyErr_Format(PyExc_TypeError, "%s: argument %d must hold %s (C format '%s'), not items of C format '%s' "
                     "and %zd bytes", function, argument, format[0] == 'd' ? "float64" : "int32", format,
                     view->format == NULL ? "" : view->format, view->itemsize);
        PyBuffer_Release(view);
        return -1;
    }
    if (items >= 0 && view->len != items * itemsize) {
        PyErr_Format(PyExc_ValueError, "%s: argument %d must hold %zd entries, not %zd", function, argument, items,
                     view->len / itemsize);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static void gtau_release(Py_buffer *views, int count)
{
    for (int k = 0; k < count; ++k) PyBuffer_Release(&views[k]);
}

/* index, and for batches the sample count, of a call's leading integer arguments */
static int gtau_index(PyObject *object, Py_ssize_t count, const char *what)
{
    const long index = PyLong_AsLong(object);
    if (index == -1 && PyErr_Occurred()) return -1;
    if (index < 0 || index >= count) {
        PyErr_Format(PyExc_ValueError, "no %s %ld", what, index);
        return -1;
    }
    return (int)index;
}

/* views of the arrays args[first..] of one call: n samples (-1: one sample, no leading axis) */
static int gtau_views(PyObject *const *args, int first, int count, int inputs, const Py_ssize_t *sizes,
                      const char *shared, Py_ssize_t n, const char *name, Py_buffer *views, double **pointers)
{
    for (int k = 0; k < count; ++k) {
        const Py_ssize_t items = n < 0 || shared[k] ? sizes[k] : n * sizes[k];
        if (gtau_view(args[first + k], &views[k], k >= inputs, "d", items, name, k) < 0) {
            gtau_release(views, k);
            return -1;
        }
        pointers[k] = (double *)views[k].buf;
    }
    return 0;
}

static int gtau_finite(const double *values, Py_ssize_t count)
{
    double probe = 0.0;
    for (Py_ssize_t k = 0; k < count; ++k) probe += values[k] * 0.0; /* NaN for NaN and infinities */
    return probe == 0.0;
}

static PyObject *gtau_names(const char *const *names, Py_ssize_t count)
{
    PyObject *tuple = PyTuple_New(count);
    for (Py_ssize_t k = 0; tuple != NULL && k < count; ++k) {
        PyObject *name = PyUnicode_FromString(names[k]);
        if (name == NULL) {
            Py_DECREF(tuple);
            return NULL;
        }
        PyTuple_SET_ITEM(tuple, k, name);
    }
    return tuple;
}

static PyObject *gtau_kernel_names(const gtau_kernel *kernels, Py_ssize_t count)
{
    const char *names[64];
    for (Py_ssize_t k = 0; k < count && k < 64; ++k) names[k] = kernels[k].name;
    return gtau_names(names, count < 64 ? count : 64);
}

static PyObject *gtau_solver_names(const gtau_solver *solvers, Py_ssize_t count)
{
    const char *names[64];
    for (Py_ssize_t k = 0; k < count && k < 64; ++k) names[k] = solvers[k].name;
    return gtau_names(names, count < 64 ? count : 64);
}

static PyObject *gtau_call(const gtau_kernel *kernels, Py_ssize_t kernel_count, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs < 1) return PyErr_Format(PyExc_TypeError, "call(kernel, *arrays)");
    const int k = gtau_index(args[0], kernel_count, "kernel");
    if (k < 0) return NULL;
    const gtau_kernel *kernel = &kernels[k];
    const int count = kernel->inputs + kernel->outputs;
    if (nargs != 1 + count) return PyErr_Format(PyExc_TypeError, "%s: expected %d arrays", kernel->name, count);
    Py_buffer views[GTAU_MAX_ARGUMENTS];
    double *pointers[GTAU_MAX_ARGUMENTS];
    if (gtau_views(args, 1, count, kernel->inputs, kernel->sizes, kernel->shared, -1, kernel->name, views, pointers) < 0)
        return NULL;
    int status = 0;
    for (int a = 0; a < kernel->inputs && status == 0; ++a)
        if (!gtau_finite(pointers[a], kernel->sizes[a])) status = GTAU_NOT_FINITE_INPUT;
    if (status == 0) status = kernel->single(pointers);
    for (int a = kernel->inputs; a < count && status == 0; ++a)
        if (!gtau_finite(pointers[a], kernel->sizes[a])) status = GTAU_NOT_FINITE_RESULT;
    gtau_release(views, count);
    return PyLong_FromLong(status);
}

static int gtau_status_view(PyObject *object, Py_buffer *view, Py_ssize_t n, const char *name, int argument)
{
    return gtau_view(object, view, 1, "i", n, name, argument);
}

static PyObject *gtau_batch(const gtau_kernel *kernels, Py_ssize_t kernel_count, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs < 2) return PyErr_Format(PyExc_TypeError, "batch(kernel, n, *arrays, status)");
    const int k = gtau_index(args[0], kernel_count, "kernel");
    if (k < 0) return NULL;
    const gtau_kernel *kernel = &kernels[k];
    const Py_ssize_t n = PyLong_AsSsize_t(args[1]);
    if (n < 0) return PyErr_Occurred() ? NULL : PyErr_Format(PyExc_ValueError, "%s: n must be >= 0", kernel->name);
    const int count = kernel->inputs + kernel->outputs;
    if (nargs != 3 + count) return PyErr_Format(PyExc_TypeError, "%s: expected %d arrays and status", kernel->name, count);
    Py_buffer views[GTAU_MAX_ARGUMENTS + 1];
    double *pointers[GTAU_MAX_ARGUMENTS];
    if (gtau_views(args, 2, count, kernel->inputs, kernel->sizes, kernel->shared, n, kernel->name, views, pointers) < 0)
        return NULL;
    if (gtau_status_view(args[2 + count], &views[count], n, kernel->name, count) < 0) {
        gtau_release(views, count);
        return NULL;
    }
    size_t failed;
    Py_BEGIN_ALLOW_THREADS
    failed = kernel->batch((size_t)n, pointers, (int *)views[count].buf);
    Py_END_ALLOW_THREADS
    gtau_release(views, count + 1);
    return PyLong_FromSize_t(failed);
}

static PyObject *gtau_solve(const gtau_solver *solvers, Py_ssize_t solver_count, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs < 2) return PyErr_Format(PyExc_TypeError, "solve(solver, n, *arrays, warm, status)");
    const int s = gtau_index(args[0], solver_count, "solver");
    if (s < 0) return NULL;
    const gtau_solver *solver = &solvers[s];
    const Py_ssize_t n = PyLong_AsSsize_t(args[1]);
    if (n < 0) return PyErr_Occurred() ? NULL : PyErr_Format(PyExc_ValueError, "%s: n must be >= 0", solver->name);
    const int count = solver->arguments;
    if (nargs != 4 + count)
        return PyErr_Format(PyExc_TypeError, "%s: expected %d arrays, warm and status", solver->name, count);
    const int warm = PyObject_IsTrue(args[2 + count]);
    if (warm < 0) return NULL;
    Py_buffer views[GTAU_MAX_ARGUMENTS + 1];
    double *pointers[GTAU_MAX_ARGUMENTS];
    if (gtau_views(args, 2, count, solver->inputs, solver->sizes, solver->shared, n, solver->name, views, pointers) < 0)
        return NULL;
    if (gtau_status_view(args[3 + count], &views[count], n, solver->name, count + 1) < 0) {
        gtau_release(views, count);
        return NULL;
    }
    size_t failed;
    Py_BEGIN_ALLOW_THREADS
    failed = solver->batch((size_t)n, pointers, warm, (int *)views[count].buf);
    Py_END_ALLOW_THREADS
    gtau_release(views, count + 1);
    return PyLong_FromSize_t(failed);
}

static PyObject *gtau_solve_one(const gtau_solver *solvers, Py_ssize_t solver_count, PyObject *const *args,
                                Py_ssize_t nargs)
{
    if (nargs < 1) return PyErr_Format(PyExc_TypeError, "solve_one(solver, *arrays)");
    const int s = gtau_index(args[0], solver_count, "solver");
    if (s < 0) return NULL;
    const gtau_solver *solver = &solvers[s];
    const int count = solver->arguments;
    if (nargs != 1 + count) return PyErr_Format(PyExc_TypeError, "%s: expected %d arrays", solver->name, count);
    Py_buffer views[GTAU_MAX_ARGUMENTS];
    double *pointers[GTAU_MAX_ARGUMENTS];
    if (gtau_views(args, 1, count, solver->inputs, solver->sizes, solver->shared, -1, solver->name, views, pointers) < 0)
        return NULL;
    int status = 0;
    for (int a = 0; a < solver->inputs && status == 0; ++a)
        if (!gtau_finite(pointers[a], solver->sizes[a])) status = GTAU_NOT_FINITE_INPUT;
    if (status == 0) status = solver->single(pointers);
    gtau_release(views, count);
    return PyLong_FromLong(status);
}

/* An upper bound of the 2-norm condition number of the symmetric n x n matrix m (its lower
 * triangle, as numpy's eigvalsh reads it), at most n^1.5 times too large: |M|_F |L^-1|_F^2 with
 * M = L L^T. Inf when M is not positive definite (Cholesky fails), NaN for non-finite entries.
 * The same as _serial.condition_bound, step for step. */
static double gtau_condition_bound_of(const double *m, int n)
{
    double lower[GTAU_MAX_DOF * GTAU_MAX_DOF] = {0.0}, inverse[GTAU_MAX_DOF * GTAU_MAX_DOF] = {0.0};
    double norm2 = 0.0, total = 0.0;
    for (int i = 0; i < n; ++i) {
        for (int j = 0; j <= i; ++j) {
            double value = m[i * n + j];
            norm2 += i == j ? value * value : 2.0 * value * value;
            for (int k = 0; k < j; ++k) value -= lower[i * n + k] * lower[j * n + k];
            if (i == j) {
                if (!(value > 0.0)) return isfinite(value) ? INFINITY : NAN;
                lower[i * n + i] = sqrt(value);
            } else {
                lower[i * n + j] = value / lower[j * n + j];
            }
        }
    }
    for (int j = 0; j < n; ++j) {
        inverse[j * n + j] = 1.0 / lower[j * n + j];
        total += inverse[j * n + j] * inverse[j * n + j];
        for (int i = j + 1; i < n; ++i) {
            double value = 0.0;
            for (int k = j; k < i; ++k) value -= lower[i * n + k] * inverse[k * n + j];
            inverse[i * n + j] = value / lower[i * n + i];
            total += inverse[i * n + j] * inverse[i * n + j];
        }
    }
    return sqrt(norm2) * total;
}

static PyObject *gtau_condition_bound(PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 1) return PyErr_Format(PyExc_TypeError, "condition_bound(matrix)");
    Py_buffer view;
    if (PyObject_GetBuffer(args[0], &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    const Py_ssize_t entries = view.len / 8;
    int n = 0;
    while ((Py_ssize_t)(n + 1) * (n + 1) <= entries && n < GTAU_MAX_DOF) ++n;
    if (view.itemsize != 8 || strcmp(gtau_native_format(view.format), "d") != 0 || (Py_ssize_t)n * n != entries) {
        PyBuffer_Release(&view);
        return PyErr_Format(PyExc_TypeError, "condition_bound: expected a square float64 matrix of at most %d rows",
                            GTAU_MAX_DOF);
    }
    const double bound = gtau_condition_bound_of((const double *)view.buf, n);
    PyBuffer_Release(&view);
    return PyFloat_FromDouble(bound);
}

/* Statuses of an RK4 step besides a kernel's (simulate.OUTSIDE, simulate.BAD_FORCES) */
#define GTAU_RK4_OUTSIDE (1L << 20)
#define GTAU_RK4_BAD_FORCES (GTAU_RK4_OUTSIDE + 1)

/* One classical RK4 step of the machine from sample k to k + 1 of the (N, n) state arrays x, xd
 * under the forces tau[k] held over the step, with the forward dynamics kernel fd (x, xd, tau,
 * theta -> xdd) and the new pose checked by reach (the actuator positions kernel: the inverse
 * kinematics and its guards) and against the bounds [lower, upper]: simulate's RK4 stepper,
 * step for step. Returns 0, a stage's status, -status where only the new pose fails,
 * GTAU_RK4_OUTSIDE (a new state outside the bounds or not finite) or GTAU_RK4_BAD_FORCES. */
static long gtau_rk4_step_of(const gtau_kernel *fd, const gtau_kernel *reach, int n, double *x, double *xd,
                             const double *tau, Py_ssize_t k, const double *theta, double h, const double *lower,
                             const double *upper)
{
    static const double weights[4] = {1.0 / 6.0, 2.0 / 6.0, 2.0 / 6.0, 1.0 / 6.0};
    static const double ahead[3] = {0.5, 0.5, 1.0};
    const double *force = tau + k * n;
    for (int i = 0; i < n; ++i)
        if (!isfinite(force[i])) return GTAU_RK4_BAD_FORCES;
    double xs[GTAU_MAX_DOF], vs[GTAU_MAX_DOF], acceleration[GTAU_MAX_DOF];
    double *x_new = x + (k + 1) * n, *xd_new = xd + (k + 1) * n;
    const double *x_k = x + k * n, *xd_k = xd + k * n;
    for (int i = 0; i < n; ++i) {
        xs[i] = x_k[i];
        vs[i] = xd_k[i];
        x_new[i] = x_k[i];
        xd_new[i] = xd_k[i];
    }
    for (int stage = 0; stage < 4; ++stage) {
        double *arguments[5] = {xs, vs, (double *)force, (double *)theta, acceleration};
        const int status = fd->single(arguments);
        if (status != 0) return status;
        for (int i = 0; i < n; ++i) {
            x_new[i] += h * weights[stage] * vs[i];
            xd_new[i] += h * weights[stage] * acceleration[i];
            if (stage < 3) {
                xs[i] = x_k[i] + h * ahead[stage] * vs[i];
                vs[i] = xd_k[i] + h * ahead[stage] * acceleration[i];
            }
        }
    }
    for (int i = 0; i < n; ++i)
        if (!(isfinite(x_new[i]) && isfinite(xd_new[i]) && lower[i] <= x_new[i] && x_new[i] <= upper[i]))
            return GTAU_RK4_OUTSIDE;
    double q[GTAU_MAX_DOF], ry[1], link_x[6];
    double *arguments[4] = {x_new, q, ry, link_x};
    return -(long)reach->single(arguments);
}

static const gtau_kernel *gtau_find(const gtau_kernel *kernels, Py_ssize_t count, const char *name)
{
    for (Py_ssize_t k = 0; k < count; ++k)
        if (strcmp(kernels[k].name, name) == 0) return &kernels[k];
    return NULL;
}

/* rk4_step(x, xd, tau, k, theta, h, lower, upper) -> status (see gtau_rk4_step_of) */
static PyObject *gtau_rk4_step(const gtau_kernel *kernels, Py_ssize_t kernel_count, PyObject *const *args,
                               Py_ssize_t nargs)
{
    const gtau_kernel *fd = gtau_find(kernels, kernel_count, "forward_dynamics");
    const gtau_kernel *reach = gtau_find(kernels, kernel_count, "actuator_positions");
    if (fd == NULL || reach == NULL) return PyErr_Format(PyExc_TypeError, "rk4_step: no forward dynamics");
    if (nargs != 8) return PyErr_Format(PyExc_TypeError, "rk4_step(x, xd, tau, k, theta, h, lower, upper)");
    const int n = (int)fd->sizes[0];
    const Py_ssize_t k = PyLong_AsSsize_t(args[3]);
    const double h = PyFloat_AsDouble(args[5]);
    if (PyErr_Occurred()) return NULL;
    Py_buffer views[6];
    PyObject *objects[6] = {args[0], args[1], args[2], args[4], args[6], args[7]};
    for (int a = 0; a < 6; ++a) {
        if (gtau_view(objects[a], &views[a], a < 2, "d", -1, "rk4_step", a) < 0) {
            gtau_release(views, a);
            return NULL;
        }
    }
    const Py_ssize_t rows = views[0].len / 8 / n;
    if (views[0].len != rows * n * 8 || views[1].len != views[0].len || views[2].len != views[0].len || k < 0 ||
        k + 1 >= rows || views[3].len != fd->sizes[3] * 8 || views[4].len != n * 8 || views[5].len != n * 8) {
        gtau_release(views, 6);
        return PyErr_Format(PyExc_ValueError, "rk4_step: arrays of mismatched sizes, or k out of range");
    }
    long status;
    Py_BEGIN_ALLOW_THREADS
    status = gtau_rk4_step_of(fd, reach, n, views[0].buf, views[1].buf, views[2].buf, k, views[3].buf, h,
                              views[4].buf, views[5].buf);
    Py_END_ALLOW_THREADS
    gtau_release(views, 6);
    return PyLong_FromLong(status);
}

#define GTAU_STRINGIFY_(x) #x
#define GTAU_STRINGIFY(x) GTAU_STRINGIFY_(x)
#define GTAU_CONCAT_(a, b) a##b
#define GTAU_CONCAT(a, b) GTAU_CONCAT_(a, b)

#endif /* GTAU_PYTHON_H */
