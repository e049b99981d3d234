"""Hand-written numerics the generated kernels call: the same algorithms in two languages.

- ``solvers.py``: for the Numba kernels (and, run as plain Python, for the numpy backend);
- ``gtau_solvers.h``: for the C kernels.

Both hold the real-root isolation of the rY solve, Gaussian elimination and the damped-Newton
forward kinematics with its warm-start rule; the generated modules hold the machine's math and
call into them.
"""
