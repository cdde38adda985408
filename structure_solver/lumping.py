"""Particle forces -> element nodal forces and torques (METHOD.md eqs 31-34).

For particle i of element G at ``xi`` with force ``f_i`` (eq 30):

    f_1 = sum N1(xi_i) f_i,   f_2 = sum N2(xi_i) f_i                          (31-32)
    t_1 = sum N1(xi_i) r_i x (I - e e) f_i,   t_2 likewise with N2             (33-34)

``e`` the unit axis of the element in the current configuration and ``r_i`` the particle's
offset from the current section centre ``N1 X_1 + N2 X_2``, projected perpendicular to ``e``.
Since N1 + N2 = 1 the forces are conserved exactly.  The moment of the particle forces about
any point equals the moment of the nodal forces plus the nodal torques for forces
perpendicular to the axis; eq 33 drops the bending moment ``r_i x (f_i . e) e`` of an axial
force component acting off the axis (and, after deformation, the moment of the particle's
small axial offset from the section centre), as in the paper.

2D: forces and positions have 2 components; they are padded to 3, so the torque lies along z.
The fluid's loads (in the fluid process, through ``coupling.mapping``) and the contact forces
(``structure_solver.contact``, in the structure process) both go through this one lumping,
so the structure solver sees one external load.  One numba pass over the particles.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _element_nodal_loads(f, x, element, xi, nodes, elements, full_moment, out):
    """Nodal forces (eq 31, eq 32) and torques (eq 33, eq 34) of every element, accumulated
    into out (n_elem, 2, 6), which is zeroed first.  ``full_moment``: the torque is
    ``r_i x f_i`` including the axial component (contact forces, which must conserve angular
    momentum); otherwise eq 33's ``r_i x (I - e e) f_i``."""
    out[...] = 0.0
    for i in range(xi.size):
        e = element[i]
        a = elements[e, 0]
        b = elements[e, 1]
        n1 = 0.5 * (1.0 - xi[i])                # eq 24
        n2 = 0.5 * (1.0 + xi[i])                # eq 25
        ax0 = nodes[b, 0] - nodes[a, 0]
        ax1 = nodes[b, 1] - nodes[a, 1]
        ax2 = nodes[b, 2] - nodes[a, 2]
        inv = 1.0 / np.sqrt(ax0 * ax0 + ax1 * ax1 + ax2 * ax2)
        ax0 *= inv
        ax1 *= inv
        ax2 *= inv
        r0 = x[i, 0] - (n1 * nodes[a, 0] + n2 * nodes[b, 0])
        r1 = x[i, 1] - (n1 * nodes[a, 1] + n2 * nodes[b, 1])
        r2 = x[i, 2] - (n1 * nodes[a, 2] + n2 * nodes[b, 2])
        re = r0 * ax0 + r1 * ax1 + r2 * ax2
        r0 -= re * ax0
        r1 -= re * ax1
        r2 -= re * ax2
        f0, f1, f2 = f[i, 0], f[i, 1], f[i, 2]
        fe = 0.0 if full_moment else f0 * ax0 + f1 * ax1 + f2 * ax2
        p0 = f0 - fe * ax0
        p1 = f1 - fe * ax1
        p2 = f2 - fe * ax2
        t0 = r1 * p2 - r2 * p1
        t1 = r2 * p0 - r0 * p2
        t2 = r0 * p1 - r1 * p0
        out[e, 0, 0] += n1 * f0                 # end A: eq 31, eq 33
        out[e, 0, 1] += n1 * f1
        out[e, 0, 2] += n1 * f2
        out[e, 0, 3] += n1 * t0
        out[e, 0, 4] += n1 * t1
        out[e, 0, 5] += n1 * t2
        out[e, 1, 0] += n2 * f0                 # end B: eq 32, eq 34
        out[e, 1, 1] += n2 * f1
        out[e, 1, 2] += n2 * f2
        out[e, 1, 3] += n2 * t0
        out[e, 1, 4] += n2 * t1
        out[e, 1, 5] += n2 * t2


def _pad3(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.shape[1] == 3:
        return np.ascontiguousarray(a)
    out = np.zeros((a.shape[0], 3))
    out[:, :a.shape[1]] = a
    return out


def element_nodal_loads(forces, positions, element, xi, nodes_current, elements, dimension,
                        out=None, *, full_moment=False) -> np.ndarray:
    """(n_elem, 2, 6) nodal [Fx Fy Fz Mx My Mz] at ends A, B of every element (eqs 31-34).

    ``forces``, ``positions`` (n, dim) of the member particles; ``element`` (n,) element
    rows; ``xi`` (n,) their axial coordinates; ``nodes_current`` (n_nodes, 3) current node
    positions; ``elements`` (n_elem, 2) node rows.  ``out`` may be passed to reuse storage.
    ``full_moment``: keep the moment of the axial force component too (see the kernel).
    """
    f = _pad3(forces)
    x = _pad3(positions)
    if f.shape[1] != 3 or f.shape[0] != x.shape[0] or f.shape[0] != np.shape(xi)[0]:
        raise ValueError(f"forces: shape {np.shape(forces)} must match positions "
                         f"{np.shape(positions)} and xi {np.shape(xi)} in a {dimension}D scene")
    elements = np.ascontiguousarray(elements, dtype=np.int64)
    if out is None:
        out = np.zeros((elements.shape[0], 2, 6))
    _element_nodal_loads(f, x, np.ascontiguousarray(element, dtype=np.int64),
                         np.ascontiguousarray(xi, dtype=float),
                         _pad3(nodes_current), elements, bool(full_moment), out)
    return out


def assemble_nodal_loads(element_loads, elements, n_nodes) -> np.ndarray:
    """(n_nodes, 6) nodal loads: the element end loads summed at their nodes."""
    out = np.zeros((n_nodes, 6))
    el = np.asarray(elements)
    np.add.at(out, el[:, 0], element_loads[:, 0])
    np.add.at(out, el[:, 1], element_loads[:, 1])
    return out
