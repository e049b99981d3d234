/* Single-sample C call of the generated inverse dynamics, as a control loop makes it.
 *
 * Build with -DGTAU_MACHINE=gantry3 (or gantry5) -DGTAU_DOF=3 (or 5) and -include <machine>.h.
 * Usage: c_bench SAMPLES CALLS RUNS LO HI ... (one LO HI pair per task coordinate: the box
 * the poses are drawn from). Prints one line per run: "ns_per_call <value>".
 */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define GTAU_CAT_(a, b) a##b
#define GTAU_CAT(a, b) GTAU_CAT_(a, b)
#define KERNEL GTAU_CAT(GTAU_MACHINE, _inverse_dynamics)
#define N_PARAMETERS GTAU_CAT(GTAU_MACHINE_UPPER, _N_PARAMETERS)
#define NOMINAL_PARAMETERS GTAU_CAT(GTAU_MACHINE_UPPER, _NOMINAL_PARAMETERS)

static double uniform(unsigned long long *state, double lo, double hi)
{
    *state = *state * 6364136223846793005ULL + 1442695040888963407ULL;
    return lo + (hi - lo) * (double)(*state >> 11) / 9007199254740992.0;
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
    printf("failures %d sink %g\n", failures, sink);
    free(x);
    return failures != 0;
}
