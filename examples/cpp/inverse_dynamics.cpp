// The gantry_tau C library from C++17, found with CMake's find_package(gantry_tau).
//
//   gtau build-c --geometry geometry/gantry_tau.toml --out build/c-library/gantry_tau
//   cmake -S examples/cpp -B build/cpp -DCMAKE_PREFIX_PATH=$PWD/build/c-library/gantry_tau
//   cmake --build build/cpp
//   build/cpp/inverse_dynamics 1.0 0.3 1.0  0.1 -0.2 0.05  0.5 1.0 -0.3
//
// Arguments: the TCP position x = (X, Y, Z) in m, then optionally its rates xd (m/s) and its
// accelerations xdd (m/s^2); unset values are those of the line above. Prints the actuator
// forces tau (N) of the 3-DOF machine with the geometry's nominal inertial parameters, and the
// sha256 of the geometry file the kernels were generated from. Exit status 1 when the pose is
// refused (the kernel's status message on stderr), 2 on bad arguments.
#include <array>
#include <cstdio>
#include <cstdlib>

#include "gantry3.h"

int main(int argc, char **argv)
{
    std::array<double, 9> motion = {1.0, 0.3, 1.0, 0.1, -0.2, 0.05, 0.5, 1.0, -0.3};  // x, xd, xdd
    if (argc > 1 + static_cast<int>(motion.size())) {
        std::fprintf(stderr, "usage: %s [X Y Z [Xd Yd Zd [Xdd Ydd Zdd]]]\n", argv[0]);
        return 2;
    }
    for (int i = 1; i < argc; ++i) {
        char *end = nullptr;
        motion[i - 1] = std::strtod(argv[i], &end);
        if (end == argv[i] || *end != '\0') {
            std::fprintf(stderr, "%s: not a number: %s\n", argv[0], argv[i]);
            return 2;
        }
    }
    const std::array<double, 3> x = {motion[0], motion[1], motion[2]};
    const std::array<double, 3> xd = {motion[3], motion[4], motion[5]};
    const std::array<double, 3> xdd = {motion[6], motion[7], motion[8]};
    const double theta[GANTRY3_N_PARAMETERS] = GANTRY3_NOMINAL_PARAMETERS;  // from the geometry file
    std::array<double, 3> tau{};

    const int status = gantry3_inverse_dynamics(x.data(), xd.data(), xdd.data(), theta, tau.data());
    if (status != 0) {
        std::fprintf(stderr, "inverse dynamics failed (status %d): %s\n", status, gantry3_status_message(status));
        return 1;
    }
    std::printf("tau %.17g %.17g %.17g\n", tau[0], tau[1], tau[2]);
    std::printf("geometry %s\n", GANTRY3_GEOMETRY_SHA256);
    return 0;
}
