/* Single-sample C call of the generated inverse dynamics, as a control loop makes it.
 *
 * Usage: c_bench SAMPLES CALLS RUNS  (poses uniform in the nominal workspace box)
 * Prints one line per run: "ns_per_call <value>".
 */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "gantry3.h"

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
    if (argc != 10) {
        fprintf(stderr, "usage: c_bench SAMPLES CALLS RUNS XLO XHI YLO YHI ZLO ZHI\n");
        return 2;
    }
    const size_t n = (size_t)strtoul(argv[1], NULL, 10);
    const size_t calls = (size_t)strtoul(argv[2], NULL, 10);
    const int runs = atoi(argv[3]);
    double box[6];
    for (int i = 0; i < 6; ++i) box[i] = strtod(argv[4 + i], NULL);
    const double theta[GANTRY3_N_PARAMETERS] = GANTRY3_NOMINAL_PARAMETERS;
    double *x = malloc(9 * n * sizeof *x);
    if (x == NULL) return 1;
    double *xd = x + 3 * n, *xdd = x + 6 * n;
    unsigned long long state = 12345;
    for (size_t i = 0; i < n; ++i) {
        for (int k = 0; k < 3; ++k) {
            x[3 * i + k] = uniform(&state, box[2 * k], box[2 * k + 1]);
            xd[3 * i + k] = uniform(&state, -0.5, 0.5);
            xdd[3 * i + k] = uniform(&state, -5.0, 5.0);
        }
    }
    double tau[3], sink = 0.0;
    int failures = 0;
    for (int r = 0; r < runs; ++r) {
        const double start = now();
        for (size_t c = 0; c < calls; ++c) {
            const size_t i = c % n;
            failures += gantry3_inverse_dynamics(x + 3 * i, xd + 3 * i, xdd + 3 * i, theta, tau) != 0;
            sink += tau[0];
        }
        printf("ns_per_call %.3f\n", 1e9 * (now() - start) / (double)calls);
    }
    printf("failures %d sink %g\n", failures, sink);
    free(x);
    return failures != 0;
}
