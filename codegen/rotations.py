"""Elementary rotations and the hat/vee maps of so(3)."""

from __future__ import annotations

import sympy as sp


def rot_x(angle: sp.Expr, c: sp.Expr | None = None, s: sp.Expr | None = None) -> sp.Matrix:
    """Rotation about X by ``angle``; ``c``, ``s`` replace its cosine and sine when given."""
    c = sp.cos(angle) if c is None else c
    s = sp.sin(angle) if s is None else s
    return sp.Matrix([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(angle: sp.Expr, c: sp.Expr | None = None, s: sp.Expr | None = None) -> sp.Matrix:
    """Rotation about Y by ``angle``; ``c``, ``s`` replace its cosine and sine when given."""
    c = sp.cos(angle) if c is None else c
    s = sp.sin(angle) if s is None else s
    return sp.Matrix([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(angle: sp.Expr, c: sp.Expr | None = None, s: sp.Expr | None = None) -> sp.Matrix:
    """Rotation about Z by ``angle``; ``c``, ``s`` replace its cosine and sine when given."""
    c = sp.cos(angle) if c is None else c
    s = sp.sin(angle) if s is None else s
    return sp.Matrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def vee(skew: sp.Matrix) -> sp.Matrix:
    """The vector ``w`` of a skew-symmetric matrix ``hat(w)``."""
    return sp.Matrix([skew[2, 1], skew[0, 2], skew[1, 0]])


def hat(w: sp.Matrix) -> sp.Matrix:
    """The skew-symmetric matrix with ``hat(w)·v = w × v``."""
    return sp.Matrix([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
