"""Fractured elements in a coupled scene: where the fluid's loads on their particles go.

The fluid lumps the force on a member particle to the two nodes of its element by N1, N2 of
its ``xi`` (eqs 31-34).  Once an element is broken it transmits nothing, and each side of its
particles moves rigidly with the end node on that side (``MemberKinematics``: ``xi < 0``
node A, else node B), so the force on a particle must reach that node's part, not the other
one.  ``lumping_map`` reassigns each such particle to an intact element at its node, the one
whose reference chord is most aligned with the broken element's (typically the next element
of the same member), with ``xi`` extrapolated along that element's current chord to the
particle's projection on it: then N1 + N2 = 1 still conserves the force (eqs 31-32) and the
nodal forces act at the particle's foot on the chord, so with the torque of its perpendicular
lever arm (eqs 33-34) the moment about any point is exact for forces perpendicular to the
chord.  A node with no intact element (a support under a broken column base) keeps the
particles on the broken element at ``xi = -1`` or ``+1``: all their force goes to that node.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LumpingMap:
    """Per-particle element row and axial coordinate used for eqs 31-34."""
    element: np.ndarray     # (n,) int64
    xi: np.ndarray          # (n,) float, outside [-1, 1] for a reassigned particle


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def lumping_map(element, xi, positions, nodes_ref, nodes_now, elements, broken) -> LumpingMap:
    """The lumping map with the particles of ``broken`` elements reassigned (module docstring).

    ``element``, ``xi`` (n,) the static map of generation (eq 26); ``positions`` (n, 3)
    current particle positions; ``nodes_ref``, ``nodes_now`` (n_nodes, 3) reference and
    current node positions; ``elements`` (n_elem, 2) node rows; ``broken`` (n_elem,) bool.
    """
    element = np.asarray(element, dtype=np.int64)
    out_e = element.copy()
    out_xi = np.array(xi, dtype=float)
    broken = np.asarray(broken, dtype=bool)
    if not broken.any():
        return LumpingMap(out_e, out_xi)
    elements = np.asarray(elements, dtype=np.int64)
    x = np.asarray(positions, dtype=float)
    axis_ref = _unit(nodes_ref[elements[:, 1]] - nodes_ref[elements[:, 0]])
    intact = np.flatnonzero(~broken)
    for e in np.flatnonzero(broken):
        mine = element == e
        for end, on_side in ((0, mine & (out_xi < 0.0)), (1, mine & (out_xi >= 0.0))):
            idx = np.flatnonzero(on_side)
            if idx.size == 0:
                continue
            node = elements[e, end]
            at = intact[(elements[intact, 0] == node) | (elements[intact, 1] == node)]
            if at.size == 0:
                out_xi[idx] = 2.0 * end - 1.0
                continue
            target = at[np.argmax(np.abs(axis_ref[at] @ axis_ref[e]))]
            a, b = nodes_now[elements[target, 0]], nodes_now[elements[target, 1]]
            chord = b - a
            t = (x[idx] - a) @ chord / (chord @ chord)
            out_e[idx] = target
            out_xi[idx] = 2.0 * t - 1.0
    return LumpingMap(out_e, out_xi)


def sent_strain(strain, broken) -> np.ndarray:
    """Element axial strains for the volume renormalisation (eq 39), 0 for a broken element:
    its chord joins two separate parts and says nothing about its particles' volumes."""
    out = np.array(strain, dtype=float)
    out[np.asarray(broken, dtype=bool)] = 0.0
    return out
