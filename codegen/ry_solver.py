"""rY from the C/E constraint pair as a polynomial root (thesis ch. 4.3.2, eq. 4.21–4.24, exact).

Links C and E run from carriage joints ``(q3 + o_k, Y_k, Z_k)`` on track 3 (``o_k`` the as-built
``carriage_offset``, zero on a drawing) to ``p_k = TCP + R·b_k``,
``R = Rxz·Ry(rY)`` with ``Rxz = Rx(rX)·Rz(rZ)``. With ``u = q3 - X`` and ``(c, s) = (cos rY,
sin rY)``, each constraint ``|a_k - p_k|^2 = L_k^2`` reads, in the platform frame,

    g_k = u^2 + u·m_k(c, s) + n_k(c, s) = 0,     m_k, n_k affine in (c, s),

so ``g_C - g_E = u·h + k`` (``h``, ``k`` affine) gives ``u = -k/h`` (eq. 4.23), and
``G = h^2·g_C(-k/h) = k^2 - k·m_C·h + n_C·h^2`` (eq. 4.24) is a trigonometric polynomial of
degree 3 in rY: a sextic in ``W = tan(rY/2)``. When C and E share a carriage joint and sit
mirror-symmetric on the platform, its third harmonic vanishes identically (checked
symbolically here) and it is a quartic.

The kernel finds the real root in ``W in (-1, 0]`` (rY in (-pi/2, 0]; the largest if several)
with a Descartes-rule isolation (``templates/*``, helper ``root_in_interval``), polishes it by
a Newton step on ``G`` itself (not the expanded polynomial) and reports a pose with no root
as unreachable. rY's rates follow by implicit differentiation of the constraint pair
(``codegen.kinematics.solved_rotation``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import sympy as sp

from codegen.geometry import Geometry, closed_form_violations
from codegen.graph import Graph
from codegen.rotations import rot_y

c_sym, s_sym, u_sym, W_sym = sp.symbols("c s u W", real=True)
LO, HI = sp.Integer(-1), sp.Integer(0)
"""The root interval in W: rY in (-pi/2, 0] (``root_in_interval`` takes no root exactly at LO:
there, rY = -pi/2, links C and E are degenerate, and whether the root rounds to it depends on
where the backends fuse multiply-adds)."""


GUESS_NEWTON_STEPS = {"closed form": 3, "workspace centre": 5}
"""Newton steps on the polynomial from each kind of guess (``_initial_guess``) before the helper
``root_in_interval`` takes over: it accepts their result where the last step was tiny, else
searches (a bracketed Newton, per sample: with two steps about 40 of the 5-DOF Numba block's 225
ns per sample of inverse dynamics). Measured on 400 workspace poses: from the closed form
(gantry_tau), two steps settle 16 %, three 99 %; from the centre's root (distinct_ce), three 17 %,
four 83 %, five 100 %."""


class RootInInterval(sp.Function):
    """``RootInInterval(lo, hi, guess, candidate, step, n, c_0..c_n, q_0..q_n)``: the largest real
    root in [lo, hi] of ``sum c_k W^k`` (NaN when there is none); ``q`` are the coefficients of
    ``(1 + t)^n·P((lo + hi·t)/(1 + t))``, whose sign changes bound the number of roots in the
    interval (Descartes). ``candidate`` came from Newton steps (the last one ``step``) started at
    ``guess``: it is taken when the interval holds exactly one root, it lies inside and the step
    was tiny; otherwise the search starts from ``guess``. Printed as a call of the backends'
    helper; never differentiated."""

    is_real = True
    iterative = True
    """Its helper loops per sample (a search, Newton steps): a kernel calling it keeps per-sample form."""


@dataclass
class RySolution:
    """The solved value ``W = tan(rY/2)`` (node) and ``pieces(cos rY, sin rY)``: the affine
    pieces ``h, k, m, n`` of the constraint there (``q3 = X - k/h``)."""

    w: sp.Expr
    pieces: Callable[[sp.Expr, sp.Expr], dict[str, sp.Expr]]
    degree: int


def constraint_pieces(geometry: Geometry, tcp: sp.Matrix, rotation_xz: sp.Matrix) -> dict[str, sp.Expr]:
    """``h, k, m, n`` of ``g_C - g_E = u·h + k`` and ``g_C = u^2 + u·m + n``, in (c, s)."""
    constraints = {}
    for name in ("C", "E"):
        link = geometry.links[name]
        b = sp.Matrix(link.platform)
        w = sp.Matrix([u_sym + link.carriage_offset, link.carriage[0] - tcp[1], link.carriage[1] - tcp[2]])  # a - TCP
        ry_b = rot_y(None, c_sym, s_sym) * b
        g = w.dot(w) - 2 * (rotation_xz.T * w).dot(ry_b) + b.dot(b) - link.length**2
        constraints[name] = sp.expand(g)
    g_c, g_e = constraints["C"], constraints["E"]
    difference = sp.expand(g_c - g_e)
    if g_c.coeff(u_sym, 2) != 1 or difference.coeff(u_sym, 2) != 0:
        raise ValueError("C/E constraint pair is not of the expected form")
    return {
        "h": difference.coeff(u_sym, 1),
        "k": difference.coeff(u_sym, 0),
        "m": g_c.coeff(u_sym, 1),
        "n": g_c.coeff(u_sym, 0),
    }


def _affine(expr: sp.Expr) -> tuple[sp.Expr, sp.Expr, sp.Expr]:
    """(constant, cos, sin) coefficients of an expression affine in (c, s)."""
    poly = sp.Poly(sp.expand(expr), c_sym, s_sym)
    if poly.total_degree() > 1:
        raise ValueError(f"{expr} is not affine in cos rY, sin rY")
    return (poly.coeff_monomial(1), poly.coeff_monomial(c_sym), poly.coeff_monomial(s_sym))


def _harmonics(poly_cs: sp.Expr, top: int) -> tuple[list[sp.Expr], list[sp.Expr]]:
    """``sum_k a_k cos(k rY) + b_k sin(k rY)`` of a polynomial in (c, s) of degree <= ``top``."""
    z = sp.Symbol("z")
    laurent = sp.expand(poly_cs.subs({c_sym: (z + 1 / z) / 2, s_sym: (z - 1 / z) / (2 * sp.I)}) * z**top)
    coefficient = sp.Poly(laurent, z)
    a, b = [], []
    for k in range(top + 1):
        positive = sp.expand(coefficient.coeff_monomial(z ** (top + k)))
        if k == 0:
            a.append(positive)
            b.append(sp.S.Zero)
        else:  # a_k cos + b_k sin = (a_k - i b_k)/2 z^k + conjugate
            a.append(sp.expand(2 * sp.re(positive)))
            b.append(sp.expand(-2 * sp.im(positive)))
    return a, b


def _w_polynomial(a: list[sp.Expr], b: list[sp.Expr], degree: int) -> list[sp.Expr]:
    """Coefficients (ascending) of ``(1 + W^2)^K · sum_k (a_k cos k rY + b_k sin k rY)``."""
    total = sp.S.Zero
    for k in range(degree + 1):
        turn = sp.expand((1 + sp.I * W_sym) ** (2 * k))  # (cos + i sin)(k rY) · (1 + W^2)^k
        total += (a[k] * sp.re(turn) + b[k] * sp.im(turn)) * (1 + W_sym**2) ** (degree - k)
    poly = sp.Poly(sp.expand(total), W_sym)
    return [poly.coeff_monomial(W_sym**j) for j in range(2 * degree + 1)]


def _descartes_coefficients(coefficients: list[sp.Expr]) -> list[sp.Expr]:
    """Coefficients of ``(1 + t)^n·P((LO + HI·t)/(1 + t))``: roots t > 0 <-> roots in (LO, HI)."""
    t = sp.Symbol("t")
    n = len(coefficients) - 1
    total = sum(ck * (LO + HI * t) ** k * (1 + t) ** (n - k) for k, ck in enumerate(coefficients))
    poly = sp.Poly(sp.expand(total), t)
    return [poly.coeff_monomial(t**j) for j in range(n + 1)]


def _initial_guess(
    graph: Graph, geometry: Geometry, tcp: sp.Matrix, coefficients: list[sp.Expr]
) -> tuple[sp.Expr, str]:
    """A start for the root search (speed only; any value is safe) and its kind (a key of
    ``GUESS_NEWTON_STEPS``): W of the 3-DOF closed form at the same TCP (rX = rZ = 0, ch. 4.3.1)
    where the geometry has it, else the root at the centre of the nominal workspace (exact, found
    here)."""
    X, Y, Z = tcp
    if not closed_form_violations(geometry):
        link = geometry.links["C"]
        half_width, y_mid, h_mid = link.platform
        track_y, track_z = link.carriage
        reach = graph.define("ry_guess_reach", link.length**2 - half_width**2 - (track_y - Y - y_mid) ** 2)
        cos_guess = graph.define("ry_guess_c", (track_z - Z) / (h_mid - sp.sqrt(reach)))
        sin_guess = graph.define("ry_guess_s", -sp.sqrt(1 - cos_guess**2))
        guess = graph.define("ry_guess", sin_guess / (1 + cos_guess))  # tan(rY/2); NaN out of reach
        return guess, "closed form"
    centre = {leaf: sp.Rational(str(sum(geometry.workspace[axis]) / 2)) for leaf, axis in zip(tcp, "xyz")}
    centre |= {leaf: sp.S.Zero for leaf in graph.leaves if leaf.name in ("rX", "rZ")}
    exact = [sp.nsimplify(graph.inline(c).xreplace(centre)) for c in coefficients]
    roots = [r for r in sp.Poly(list(reversed(exact)), W_sym).real_roots() if LO <= r <= HI]
    if not roots:
        raise ValueError(f"{geometry.path.name}: no rY in [-pi/2, 0] at the centre of the nominal workspace")
    return sp.Float(str(round(float(max(roots)), 6))), "workspace centre"


def solve_ry(graph: Graph, geometry: Geometry, tcp: sp.Matrix, rotation_xz: sp.Matrix) -> RySolution:
    """Stage ``ry_solve``: the polynomial, its root, the Newton polish and the implicit rates."""
    pieces = constraint_pieces(geometry, tcp, rotation_xz)
    with graph.stage("ry_solve"):
        affine = {}
        for name, expr in pieces.items():
            for suffix, part in zip(("0", "c", "s"), _affine(expr)):
                affine[sp.Symbol(f"{name}{suffix}", real=True)] = graph.define(f"ry_{name}{suffix}", part)
        generic = {
            name: sum(sp.Symbol(f"{name}{sfx}", real=True) * v for sfx, v in zip("0cs", (1, c_sym, s_sym)))
            for name in pieces
        }
        g_generic = generic["k"] ** 2 - generic["k"] * generic["m"] * generic["h"] + generic["n"] * generic["h"] ** 2
        a, b = _harmonics(sp.expand(g_generic), 3)
        a = [graph.define(f"ry_a{k}", ak.xreplace(affine)) for k, ak in enumerate(a)]
        b = [graph.define(f"ry_b{k}", bk.xreplace(affine)) for k, bk in enumerate(b)]
        degree = 3
        if sp.expand(graph.inline(a[3])) == 0 and sp.expand(graph.inline(b[3])) == 0:
            degree = 2  # shared carriage joint, symmetric platform joints: the quartic
        coefficients = [graph.define(f"ry_poly{j}", e) for j, e in enumerate(_w_polynomial(a, b, degree))]
        descartes = [graph.define(f"ry_descartes{j}", e) for j, e in enumerate(_descartes_coefficients(coefficients))]
        n = len(coefficients) - 1
        guess, kind = _initial_guess(graph, geometry, tcp, coefficients)
        # the common case inline: Newton steps on P from the guess; the helper accepts the result
        # when the interval holds one root and the last step was tiny, else searches
        candidate, last_step = guess, sp.S.Zero
        for step in range(1, GUESS_NEWTON_STEPS[kind] + 1):
            value, slope = coefficients[n], sp.S.Zero
            for c in reversed(coefficients[:n]):  # Horner: P and P' at the candidate
                slope = slope * candidate + value
                value = value * candidate + c
            last_step = graph.define(f"ry_guess_step{step}", value / slope)
            candidate = graph.define(f"ry_guess_newton{step}", candidate - last_step)
        root = graph.define(
            "ry_root",
            RootInInterval(LO, HI, guess, candidate, last_step, n, *coefficients, *descartes),
            guard=("found", "no solution of the C/E constraints with rY in (-pi/2, 0] (unreachable pose)"),
        )

        # one Newton step on G itself (not the expanded polynomial): the root to machine precision.
        # In (c, s) = (cos rY, sin rY) of W: dG/dW = dG/drY · 2/(1 + W^2), dG/drY = sum_p dG/dp·dp/drY
        inverse = graph.define("ry_polish_inv", 1 / (1 + root**2))
        c_w = graph.define("ry_polish_c", (1 - root**2) * inverse)
        s_w = graph.define("ry_polish_s", 2 * root * inverse)
        value = {
            name: graph.define(f"ry_polish_{name}", e.xreplace(affine).xreplace({c_sym: c_w, s_sym: s_w}))
            for name, e in generic.items()
        }
        h_, k_, m_, n_ = (value[name] for name in "hkmn")
        sensitivity = {"h": 2 * n_ * h_ - k_ * m_, "k": 2 * k_ - m_ * h_, "m": -k_ * h_, "n": h_ * h_}
        turn = sum(
            sensitivity[name]
            * (-affine[sp.Symbol(f"{name}c", real=True)] * s_w + affine[sp.Symbol(f"{name}s", real=True)] * c_w)
            for name in "hkmn"
        )
        residual = k_**2 - k_ * m_ * h_ + n_ * h_**2
        w = graph.define("ry_newton1", root - residual * (1 + root**2) / (2 * turn))
        w_node = graph.define("W_rY", w)
        graph.define("ry_range_low", w_node + 1, guard=("nonnegative", "platform rotation rY below -pi/2"))
        graph.define("ry_range_high", -w_node, guard=("nonnegative", "platform rotation rY above 0"))

    def at(cos_ry: sp.Expr, sin_ry: sp.Expr) -> dict[str, sp.Expr]:
        return {name: e.xreplace(affine).xreplace({c_sym: cos_ry, s_sym: sin_ry}) for name, e in generic.items()}

    return RySolution(w=w_node, pieces=at, degree=2 * degree)
