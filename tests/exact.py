"""Independent references for the tests: exact volumes by quadrature, brute-force distances."""

import math

import numpy as np

from metagen.shape import s_of_u


def void_volume(design) -> float:
    """Volume of one full pore's void between the walls, integrated from the contour.

    A point of the void is lam * (R n + x t) + (z_j + lam y) z for (x, y) inside the contour
    and lam along the ray; the Jacobian is R lam^2, so the void between the two cylinders is
    the integral over the contour of R (r_o^3 - r_i^3) / (3 (R^2 + x^2)^(3/2)).
    """
    R, ro, ri = design.r_outer, design.r_outer, design.r_inner
    gu, wu = np.polynomial.legendre.leggauss(400)
    gr, wr = np.polynomial.legendre.leggauss(60)
    u = math.pi * (gu + 1.0)  # [0, 2 pi]
    s = s_of_u(u, design.a, design.b, design.c)
    rho = 0.5 * (gr[None, :] + 1.0) * s[:, None]  # [0, s(u)]
    x = rho * np.cos(u)[:, None]
    f = R * (ro**3 - ri**3) / (3.0 * (R * R + x * x) ** 1.5) * rho
    inner = (f * wr[None, :]).sum(axis=1) * 0.5 * s
    return float((inner * wu).sum() * math.pi)


def part_volume(design) -> float:
    """Exact volume: the tube minus pores * (layers + 1) full voids (the two half rows)."""
    tube = math.pi * (design.r_outer**2 - design.r_inner**2) * design.total_height
    return tube - design.pores * (design.layers + 1) * void_volume(design)
