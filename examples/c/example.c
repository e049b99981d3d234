/* Calling the generated C kernels from a plain C program: one sample, as in a control loop.
 *
 *   cc -std=c99 -O2 -I generated/gantry_tau -I src/gtau_runtime/support examples/c/example.c \
 *      generated/gantry_tau/gantry3.c -lm
 *   ./a.out 1.0 0.3 1.0
 *
 * Prints the actuator positions q (m) and the actuator forces (N) at rest at the given TCP
 * position (default 1.0 0.3 1.0 m), with the geometry's nominal inertial parameters, and the
 * TCP position the forward kinematics finds back from q (as from encoder readings).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "gantry3.h"

int main(int argc, char **argv)
{
    const double theta[GANTRY3_N_PARAMETERS] = GANTRY3_NOMINAL_PARAMETERS; /* from the geometry file */
    double x[3] = {1.0, 0.3, 1.0};
    const double xd[3] = {0.0, 0.0, 0.0};
    const double xdd[3] = {0.0, 0.0, 0.0};
    double q[3], ry[1], phi[6], theta_links[6], tau[3];

    for (int i = 0; i < 3 && i + 1 < argc; ++i) {
        x[i] = strtod(argv[i + 1], NULL);
    }
    int status = gantry3_ik(x, q, ry, phi, theta_links);
    if (status != 0) {
        fprintf(stderr, "inverse kinematics failed: %s\n", gantry3_status_message(status));
        return 1;
    }
    status = gantry3_inverse_dynamics(x, xd, xdd, theta, tau);
    if (status != 0) {
        fprintf(stderr, "inverse dynamics failed: %s\n", gantry3_status_message(status));
        return 1;
    }
    double pose[4] = {NAN, NAN, NAN, NAN}; /* NaN: cold start; in a loop, keep the last pose */
    double residual[6], iterations[1], ambiguous[1];
    status = gantry3_forward_kinematics(q, pose, residual, iterations, ambiguous);
    if (status != 0) {
        fprintf(stderr, "forward kinematics failed: %s\n", gantry3_status_message(status));
        return 1;
    }
    printf("q %.17g %.17g %.17g\n", q[0], q[1], q[2]);
    printf("x_fk %.17g %.17g %.17g\n", pose[0], pose[1], pose[2]);
    printf("rY %.17g\n", ry[0]);
    printf("tau %.17g %.17g %.17g\n", tau[0], tau[1], tau[2]);
    return 0;
}
