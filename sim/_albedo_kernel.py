"""Numba kernels of the albedo truth model's per-cell work (sim/albedo.py ``_cell_kernel``).

The same element operations, in the same order and association, as the numpy form kept in
sim/albedo.py as ``_cell_kernel_reference`` (``fastmath=False``: no fused multiply-add, libm's
cos/acos/sqrt as numpy calls them on this platform), in one pass over the cells instead of ~25
array operations and their temporaries.  tests/sim/test_albedo.py checks both forms give the
same numbers.

Units: metres, radians; cell arrays as sim/albedo.py's ``_Cells`` (theta, sinphi, cosphi (n,),
xyz and unit (3, n)).
"""
import math

import numpy as np
from numba import njit


@njit(cache=True, fastmath=False, inline="always")
def _inside(cd, s0, c0, sinphi, cosphi, cr, rho):
    # one cell, one cap: c = cos(θ0 - θ) (s0 sin φ) + c0 cos φ; inside where acos(clip(c)) <= rho,
    # the acos taken only within 1e-9 of cos(rho)
    c = cd * (s0 * sinphi)
    c = c + c0 * cosphi
    if abs(c - cr) <= 1e-9:
        return math.acos(min(max(c, -1.0), 1.0)) <= rho
    return c > cr


@njit(cache=True, fastmath=False)
def cap_masks(s0a, c0a, cra, rhoa, tha, both, s0b, c0b, crb, rhob, thb, sinphi, cosphi, ut, col, out):
    """out[j] = cell j inside cap a (and, if ``both``, inside cap b); -> the count of True.

    A cap (earthfov.m): cos of the great-circle angle from the sub-point (θ0, φ0),
    c = cos(θ0 - θ) · (sin φ0 · sin φ) + cos φ0 · cos φ, inside where acos(clip(c)) <= rho; the acos
    is taken only within 1e-9 of cos(rho) (sim/albedo.py ``_cap_mask``).  s0 = sin φ0, c0 = cos φ0,
    cr = cos rho, th = θ0, per cap.  Cell j's longitude is ut[col[j]]: cos(θ0 - θ) is taken once
    per distinct longitude (the same value for every cell of that column)."""
    nu = ut.size
    ca = np.empty(nu)
    cb = np.empty(nu)
    for i in range(nu):
        ca[i] = math.cos(tha - ut[i])
        if both:
            cb[i] = math.cos(thb - ut[i])
    k = 0
    for j in range(col.size):
        inside = _inside(ca[col[j]], s0a, c0a, sinphi[j], cosphi[j], cra, rhoa)
        if inside and both:
            inside = _inside(cb[col[j]], s0b, c0b, sinphi[j], cosphi[j], crb, rhob)
        out[j] = inside
        if inside:
            k += 1
    return k


@njit(cache=True, fastmath=False)
def cell_power(sx, sy, sz, xyz, unit, p0, mask, p, d, dist):
    """Per cell j: d = sat - cell (3, n), dist = |d|, cos_out = (d · unit)/dist clipped and passed
    through cos(acos(.)) as the toolbox does, P = p0 cos_out / (π dist²) where ``mask`` else 0
    (the numpy form's ``p *= mask`` gives +-0 there, equal under == and in every sum), into p, d
    and dist."""
    for j in range(p0.size):
        dx = sx - xyz[0, j]
        dy = sy - xyz[1, j]
        dz = sz - xyz[2, j]
        d[0, j] = dx
        d[1, j] = dy
        d[2, j] = dz
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        dist[j] = r
        if not mask[j]:
            p[j] = 0.0          # the numpy form's v * 0 (+-0: the same in every sum over cells)
            continue
        c = dx * unit[0, j] + dy * unit[1, j] + dz * unit[2, j]
        c = c / r
        c = min(c, 1.0)
        c = max(c, -1.0)
        c = math.cos(math.acos(c))
        v = p0[j] * c
        p[j] = v / (math.pi * (r * r))


def warm():
    """Load both kernels (numba's cache) with the argument types sim/albedo.py passes, on one
    cell: nothing is kept.  Simulator.warm_kernels calls it before the twin freezes the desktop's
    objects out of the garbage collector's scans."""
    one = np.zeros(1)
    m = np.zeros(1, dtype=np.bool_)
    cap_masks(0.0, 1.0, 0.5, 1.0, 0.0, True, 0.0, 1.0, 0.5, 1.0, 0.0, one, one, one,
              np.zeros(1, dtype=np.int64), m)
    x3 = np.zeros((3, 1))
    cell_power(1.0, 0.0, 0.0, x3, x3, one, m, np.zeros(1), np.zeros((3, 1)), np.zeros(1))
