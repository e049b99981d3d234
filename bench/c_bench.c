/* Single-sample C calls of the generated inverse dynamics and forward kinematics, as a control
 * loop makes them.
 *
 * Build with -DGTAU_MACHINE=gantry3 (or gantry5) -DGTAU_DOF=3 (or 5) and -include <machine>.h.
 * Usage: c_bench SAMPLES CALLS RUNS LO HI ... (one LO HI pair per task coordinate: the box
 * the poses are drawn from). Prints one line per run: "ns_per_call <value>" (inverse dynamics
 * on SAMPLES random poses), then one per run: "fk_ns_per_call <value>" (forward kinematics,
 * each call warm-started from the previous pose along the smooth 1 kHz path of bench.py), then
 * per kernel (inverse_dynamics, regressor, mass_matrix, forward_dynamics) and run one line
 * "batch <kernel> <loop ns> <batch ns>": ns per sample of the single-sample kernel called in a
 * loop over the SAMPLES poses (today's batch kernel, the baseline) and of the blocked
 * <kernel>_batch over the same poses, interleaved.
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define GTAU_CAT_(a, b) a##b
#define GTAU_CAT(a, b) GTAU_CAT_(a, b)
#define KERNEL GTAU_CAT(GTAU_MACHINE, _inverse_dynamics)
#define N_PARAMETERS GTAU_CAT(GTAU_MACHINE_UPPER, _N_PARAMETERS)
#define NOMINAL_PARAMETERS GTAU_CAT(GTAU_MACHINE_UPPER, _NOMINAL_PARAMETERS)
#define INVERSE_KINEMATICS GTAU_CAT(GTAU_MACHINE, _ik)
#define FORWARD_KINEMATICS GTAU_CAT(GTAU_MACHINE, _forward_kinematics)
#define BATCH(kernel) GTAU_CAT(GTAU_CAT(GTAU_MACHINE, _), GTAU_CAT(kernel, _batch))
#define SINGLE(kernel) GTAU_CAT(GTAU_CAT(GTAU_MACHINE, _), kernel)

/* One period of bench.py's smooth_trajectory: 10 s at 1 kHz. */
enum { PATH_SAMPLES = 10000 };

static double uniform(unsigned long long *state, double lo, double hi)
{
    *state = *state * 6364136223846793005ULL + 1442695040888963407ULL;
    return lo + (hi - lo) * (double)(*state >> 11) / 9007199254740992.0;
}

/* Sample i of bench.py's smooth_trajectory: per axis the box centre plus sines of 0.1, 0.2 and
 * 0.3 Hz (weights 0.5, 0.3, 0.2, phases (j + 1)(k + 1)) at 40% of the half-range. */
static void smooth_path(const double *box, size_t i, double *x)
{
    static const double weight[3] = {0.5, 0.3, 0.2}, frequency[3] = {0.1, 0.2, 0.3};
    const double t = (double)i / 1000.0, two_pi = 6.283185307179586;
    for (int k = 0; k < GTAU_DOF; ++k) {
        double wave = 0.0;
        for (int j = 0; j < 3; ++j) wave += weight[j] * sin(two_pi * frequency[j] * t + (j + 1) * (k + 1));
        x[k] = 0.5 * (box[2 * k] + box[2 * k + 1]) + 0.4 * 0.5 * (box[2 * k + 1] - box[2 * k]) * wave;
    }
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int main(int argc, char **argv)
{
    enum { n_dof = GTAU_DOF };
    if (argc != 4 + 2 * n_dof) {
        fprintf(stderr, "usage: c_bench SAMPLES CALLS RUNS (LO HI) x %d\n", n_dof);
        return 2;
    }
    const size_t n = (size_t)strtoul(argv[1], NULL, 10);
    const size_t calls = (size_t)strtoul(argv[2], NULL, 10);
    const int runs = atoi(argv[3]);
    double box[2 * n_dof];
    for (int i = 0; i < 2 * n_dof; ++i) box[i] = strtod(argv[4 + i], NULL);
    const double theta[N_PARAMETERS] = NOMINAL_PARAMETERS;
    double *x = malloc(3 * n_dof * n * sizeof *x);
    if (x == NULL) return 1;
    double *xd = x + n_dof * n, *xdd = x + 2 * n_dof * n;
    unsigned long long state = 12345;
    for (size_t i = 0; i < n; ++i) {
        for (int k = 0; k < n_dof; ++k) {
            x[n_dof * i + k] = uniform(&state, box[2 * k], box[2 * k + 1]);
            xd[n_dof * i + k] = uniform(&state, -0.5, 0.5);
            xdd[n_dof * i + k] = uniform(&state, -5.0, 5.0);
        }
    }
    double tau[n_dof], sink = 0.0;
    int failures = 0;
    for (int r = 0; r < runs; ++r) {
        const double start = now();
        for (size_t c = 0; c < calls; ++c) {
            const size_t i = c % n;
            failures += KERNEL(x + n_dof * i, xd + n_dof * i, xdd + n_dof * i, theta, tau) != 0;
            sink += tau[0];
        }
        printf("ns_per_call %.3f\n", 1e9 * (now() - start) / (double)calls);
    }
    double *q = malloc(n_dof * PATH_SAMPLES * sizeof *q);
    if (q == NULL) return 1;
    double pose[n_dof + 1], residual[6], iterations[1], ry[1], phi[6], angle[6];
    for (size_t i = 0; i < PATH_SAMPLES; ++i) {
        smooth_path(box, i, pose);
        failures += INVERSE_KINEMATICS(pose, q + n_dof * i, ry, phi, angle) != 0;
    }
    pose[0] = NAN; /* the first call starts cold, every later one from the previous pose */
    for (int r = 0; r < runs; ++r) {
        const double start = now();
        for (size_t c = 0; c < calls; ++c) {
            failures += FORWARD_KINEMATICS(q + n_dof * (c % PATH_SAMPLES), pose, residual, iterations, NULL) != 0;
            sink += pose[0];
        }
        printf("fk_ns_per_call %.3f\n", 1e9 * (now() - start) / (double)calls);
    }
    /* batch kernels against the per-sample loop, on the SAMPLES random poses */
    const size_t regressor_size = n_dof * N_PARAMETERS;
    double *out = malloc(regressor_size * n * sizeof *out);
    double *force = malloc(n_dof * n * sizeof *force);
    int *status = malloc(n * sizeof *status);
    if (out == NULL || force == NULL || status == NULL) return 1;
    for (size_t i = 0; i < n_dof * n; ++i) force[i] = uniform(&state, -50.0, 50.0);
    const char *names[4] = {"inverse_dynamics", "regressor", "mass_matrix", "forward_dynamics"};
    for (int r = 0; r < runs; ++r) {
        for (int k = 0; k < 4; ++k) {
            double start = now();
            for (size_t i = 0; i < n; ++i) {
                const double *xi = x + n_dof * i, *xdi = xd + n_dof * i, *xddi = xdd + n_dof * i;
                switch (k) {
                case 0: failures += SINGLE(inverse_dynamics)(xi, xdi, xddi, theta, out + n_dof * i) != 0; break;
                case 1: failures += SINGLE(regressor)(xi, xdi, xddi, out + regressor_size * i) != 0; break;
                case 2: failures += SINGLE(mass_matrix)(xi, theta, out + n_dof * n_dof * i) != 0; break;
                default: failures += SINGLE(forward_dynamics)(xi, xdi, force + n_dof * i, theta, out + n_dof * i) != 0;
                }
            }
            const double loop = now() - start;
            sink += out[0];
            start = now();
            switch (k) {
            case 0: failures += (int)BATCH(inverse_dynamics)(n, x, xd, xdd, theta, out, status); break;
            case 1: failures += (int)BATCH(regressor)(n, x, xd, xdd, out, status); break;
            case 2: failures += (int)BATCH(mass_matrix)(n, x, theta, out, status); break;
            default: failures += (int)BATCH(forward_dynamics)(n, x, xd, force, theta, out, status);
            }
            const double batch = now() - start;
            sink += out[0];
            printf("batch %s %.3f %.3f\n", names[k], 1e9 * loop / (double)n, 1e9 * batch / (double)n);
        }
    }
    printf("failures %d sink %g\n", failures, sink);
    free(status);
    free(force);
    free(out);
    free(q);
    free(x);
    return failures != 0;
}
