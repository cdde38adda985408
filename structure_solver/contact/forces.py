"""Contact forces on the contact particles: pairs from the cell grid, then the walls (law.py).

One pass per particle i (parallel over particles, no shared writes): every partner j within
``spacing`` in the 3^dim cells around i that is not of a joined member of the same piece
(``ContactModel.set_broken``: a fracture separates pieces), and every wall within
``radius``.  Each pair is evaluated from both sides with ``n_ij = -n_ji`` and
``v_ij = -v_ji``, so the two forces are equal and opposite to the last bit.  ``mode`` 0 only
counts contacts (for the mass per contact m*, law.py), mode 1 computes the forces.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..variants import parallel_and_serial
from .grid import cell_hash

#: below this many contact particles the serial kernel runs: a parallel region costs
#: 10-100 us to wake its threads, more than a few thousand particles' contacts
PARALLEL_MIN_PARTICLES = 4000


@njit(cache=True)
def _closest_on_triangle(px, py, pz, a, b, c):
    """Closest point of triangle (a, b, c) (3-vectors) to p (Ericson 2005, section 5.1.5)."""
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    acx, acy, acz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    apx, apy, apz = px - a[0], py - a[1], pz - a[2]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return a[0], a[1], a[2]
    bpx, bpy, bpz = px - b[0], py - b[1], pz - b[2]
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return b[0], b[1], b[2]
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        return a[0] + t * abx, a[1] + t * aby, a[2] + t * abz
    cpx, cpy, cpz = px - c[0], py - c[1], pz - c[2]
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return c[0], c[1], c[2]
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        return a[0] + t * acx, a[1] + t * acy, a[2] + t * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return (b[0] + t * (c[0] - b[0]), b[1] + t * (c[1] - b[1]), b[2] + t * (c[2] - b[2]))
    den = 1.0 / (va + vb + vc)
    v = vb * den
    w = vc * den
    return (a[0] + abx * v + acx * w, a[1] + aby * v + acy * w, a[2] + abz * v + acz * w)


def _contact_forces(mode, x, v, cell, starts, order, mask, dim, member, piece, no_walls, joined,
                    m_star,
                    k, zeta, mu, spacing, plane_p, plane_n, segs, tris,
                    f, tq, count, pen, fn_sum):
    """Per particle: the number of contacts (count), the largest overlap / spacing (pen), the
    normal force it takes (fn_sum, pairs counted half) and, mode 1, its force f (law.py) and
    the torque tq about its centre of the forces acting at the contact points (the pair's
    midpoint, the wall's closest point): without it the friction of a pair, acting at the two
    centres d apart, would be a couple that does not conserve angular momentum."""
    n = x.shape[0]
    r = 0.5 * spacing
    zr = 1 if dim == 3 else 0
    for i in prange(n):
        xi0, xi1, xi2 = x[i, 0], x[i, 1], x[i, 2]
        f0 = 0.0
        f1 = 0.0
        f2 = 0.0
        u0 = 0.0
        u1 = 0.0
        u2 = 0.0
        nc = 0
        worst = 0.0
        fsum = 0.0
        mi = member[i]
        for d0 in range(-1, 2):
            for d1 in range(-1, 2):
                for d2 in range(-zr, zr + 1):
                    c0 = cell[i, 0] + d0
                    c1 = cell[i, 1] + d1
                    c2 = cell[i, 2] + d2
                    h = cell_hash(c0, c1, c2, mask)
                    for q in range(starts[h], starts[h + 1]):
                        j = order[q]
                        if j == i or cell[j, 0] != c0 or cell[j, 1] != c1 or cell[j, 2] != c2:
                            continue
                        if joined[mi, member[j]] and piece[i] == piece[j]:
                            continue
                        e0 = xi0 - x[j, 0]
                        e1 = xi1 - x[j, 1]
                        e2 = xi2 - x[j, 2]
                        dd = e0 * e0 + e1 * e1 + e2 * e2
                        if dd >= spacing * spacing or dd == 0.0:
                            continue
                        d = np.sqrt(dd)
                        delta = spacing - d
                        nc += 1
                        worst = max(worst, delta / spacing)
                        if mode == 0:
                            continue
                        inv = 1.0 / d
                        n0, n1, n2 = e0 * inv, e1 * inv, e2 * inv
                        ma = m_star[mi]
                        mb = m_star[member[j]]
                        m = ma * mb / (ma + mb)
                        g0, g1, g2, fn = _law(n0, n1, n2, delta, v[i, 0] - v[j, 0],
                                              v[i, 1] - v[j, 1], v[i, 2] - v[j, 2],
                                              k, zeta, mu, m)
                        f0 += g0
                        f1 += g1
                        f2 += g2
                        h = -0.5 * d                   # lever arm h n to the midpoint
                        u0 += h * (n1 * g2 - n2 * g1)
                        u1 += h * (n2 * g0 - n0 * g2)
                        u2 += h * (n0 * g1 - n1 * g0)
                        fsum += 0.5 * fn
        n_walls = 0 if no_walls[i] else plane_p.shape[0] + segs.shape[0] + tris.shape[0]
        for w in range(n_walls):
            if w < plane_p.shape[0]:
                n0, n1, n2 = plane_n[w, 0], plane_n[w, 1], plane_n[w, 2]
                dist = ((xi0 - plane_p[w, 0]) * n0 + (xi1 - plane_p[w, 1]) * n1
                        + (xi2 - plane_p[w, 2]) * n2)
                if dist >= r:
                    continue
            else:
                if w < plane_p.shape[0] + segs.shape[0]:
                    s = w - plane_p.shape[0]
                    a0, a1, a2 = segs[s, 0, 0], segs[s, 0, 1], segs[s, 0, 2]
                    b0, b1, b2 = segs[s, 1, 0] - a0, segs[s, 1, 1] - a1, segs[s, 1, 2] - a2
                    bb = b0 * b0 + b1 * b1 + b2 * b2
                    t = ((xi0 - a0) * b0 + (xi1 - a1) * b1 + (xi2 - a2) * b2) / bb
                    t = min(max(t, 0.0), 1.0)
                    q0, q1, q2 = a0 + t * b0, a1 + t * b1, a2 + t * b2
                else:
                    s = w - plane_p.shape[0] - segs.shape[0]
                    q0, q1, q2 = _closest_on_triangle(xi0, xi1, xi2, tris[s, 0], tris[s, 1],
                                                      tris[s, 2])
                e0, e1, e2 = xi0 - q0, xi1 - q1, xi2 - q2
                dist = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                if dist >= r or dist == 0.0:
                    continue
                n0, n1, n2 = e0 / dist, e1 / dist, e2 / dist
            delta = r - dist
            nc += 1
            worst = max(worst, delta / spacing)
            if mode == 0:
                continue
            g0, g1, g2, fn = _law(n0, n1, n2, delta, v[i, 0], v[i, 1], v[i, 2], k, zeta, mu,
                                  m_star[mi])
            f0 += g0
            f1 += g1
            f2 += g2
            u0 -= dist * (n1 * g2 - n2 * g1)           # lever arm -dist n to the wall
            u1 -= dist * (n2 * g0 - n0 * g2)
            u2 -= dist * (n0 * g1 - n1 * g0)
            fsum += fn
        count[i] = nc
        pen[i] = worst
        fn_sum[i] = fsum
        f[i, 0] = f0
        f[i, 1] = f1
        f[i, 2] = f2
        tq[i, 0] = u0
        tq[i, 1] = u1
        tq[i, 2] = u2


@njit(cache=True)
def _law(n0, n1, n2, delta, w0, w1, w2, k, zeta, mu, m):
    """Force on the particle of a contact with unit normal n (towards it), overlap delta,
    relative velocity w and mass m*: (F_x, F_y, F_z, F_n) by law.py."""
    root = np.sqrt(k * m)
    vn = w0 * n0 + w1 * n1 + w2 * n2
    fn = k * delta - 2.0 * zeta * root * vn
    if fn < 0.0:
        fn = 0.0
    t0, t1, t2 = w0 - vn * n0, w1 - vn * n1, w2 - vn * n2
    vt = np.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    ft = 0.0
    if vt > 0.0:
        ft = min(mu * fn, 2.0 * root * vt) / vt
    return fn * n0 - ft * t0, fn * n1 - ft * t1, fn * n2 - ft * t2, fn


_forces_par, _forces_ser = parallel_and_serial(_contact_forces)


def contact_forces(mode, x, v, grid, dim, member, piece, no_walls, joined, m_star, k, zeta, mu,
                   spacing, walls, f, tq, count, pen, fn_sum):
    """``_contact_forces`` on the particles binned in ``grid`` (parallel for large sets)."""
    kernel = _forces_par if x.shape[0] >= PARALLEL_MIN_PARTICLES else _forces_ser
    kernel(mode, x, v, grid.cell, grid.starts, grid.order, grid.mask, dim, member, piece, no_walls,
           joined,
           m_star, k, zeta, mu, spacing, walls.plane_point, walls.plane_normal, walls.segments,
           walls.triangles, f, tq, count, pen, fn_sum)
