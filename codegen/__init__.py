"""gtau codegen: the build-time SymPy pipeline that derives the Gantry-Tau's kinematics and
dynamics and emits Numba and C kernels into ``generated/``. Never imported by the runtime.

Flow: ``geometry`` -> ``kinematics`` -> ``jacobians`` -> ``rates`` -> ``link_dynamics`` /
``platform`` -> ``assembly`` (eq. 6.1) -> ``machines`` (kernels) -> ``emit`` (CSE, printers,
templates) -> ``generate`` (files, manifest, stale check).
"""

__version__ = "0.1.0"
