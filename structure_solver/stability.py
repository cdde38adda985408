"""Mechanism check of a frame model and its supports, independent of the beam solver.

``frame_stiffness`` assembles the linear elastic stiffness of a ``FrameModel`` over its free
DOFs (global DOF of node row ``n``, component ``c`` in ux uy uz rx ry rz: ``6 n + c``);
``check_mechanism`` finds its near-zero eigenvalues and names the DOFs of the free motions.
``BeamSolver.check_input`` runs it for every solver; ASI-Gauss passes its own stiffness.
The DOFs of declared free bodies (``[[structure.bodies]]``) are left out: their rigid-body
motions are intended, and a body shares no node with the rest of the frame, so the
stiffness of the remaining DOFs is the same with or without them.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .params import DOFS

#: eigenvalue of the Jacobi-scaled elastic stiffness (unit diagonal) below which a DOF
#: combination counts as free: a mechanism's eigenvalues are rounding, a supported frame's
#: smallest ~1.6 / (N L/h)^2, so 1e-14 admits N L/h < 1.2e7 (docs/decisions.md
#: "structure_solver.stability._MECHANISM_TOL")
_MECHANISM_TOL = 1e-14
#: largest free-DOF count for the dense check; above, the smallest modes by sparse shift-invert
_DENSE_CHECK = 800
#: smallest modes sought by the sparse check (a free 3D body has 6)
_SPARSE_MODES = 6


def free_dofs(model) -> np.ndarray:
    """Global numbers of the unsupported DOFs, the row order of ``frame_stiffness``."""
    return np.flatnonzero(~model.fixed.reshape(-1))


def _bending(EI, L, phi, s) -> np.ndarray:
    """(ne, 4, 4) shear-flexible bending block on (w_A, t_A, w_B, t_B), phi = 12 EI/(G As L^2);
    s = -1 where the rotation is -w' (bending in local x-z)."""
    one, sl = np.ones_like(L), s * L
    a, b = (4.0 + phi) * L * L, (2.0 - phi) * L * L
    k = np.array([[12 * one, 6 * sl, -12 * one, 6 * sl], [6 * sl, a, -6 * sl, b],
                  [-12 * one, -6 * sl, 12 * one, -6 * sl], [6 * sl, b, -6 * sl, a]])
    return (EI / (L ** 3 * (1.0 + phi)))[:, None, None] * np.moveaxis(k, -1, 0)


def element_stiffness(model) -> np.ndarray:
    """(ne, 12, 12) linear elastic 3D frame elements in global axes, DOFs (node A, node B).

    Axial EA/L, torsion GJ/L, bending with EIz in local x-y and EIy in local x-z.  Shear
    flexibility (Timoshenko, exact two-node element) does not change the null space but the
    conditioning: with Euler-Bernoulli blocks the smallest scaled eigenvalue of a supported
    frame falls as ~0.5/N^4 (6e-15 for the 3000-element case-2 column, under the tolerance),
    with shear as ~1.6/(N L/h)^2 like ASI-Gauss (7e-11), measured.
    """
    m = model
    L = m.element_lengths()
    k = np.zeros((m.n_elements, 12, 12))
    bar = np.array([[1.0, -1.0], [-1.0, 1.0]])
    for i, c in ((0, m.E * m.A / L), (3, m.G * m.J / L)):          # axial, torsion
        k[:, [[i], [i + 6]], [[i, i + 6]]] += c[:, None, None] * bar
    for idx, EI, As, s in (((1, 5, 7, 11), m.E * m.Iz, m.Asy, 1.0),     # v, rz
                           ((2, 4, 8, 10), m.E * m.Iy, m.Asz, -1.0)):   # w, ry
        idx = np.array(idx)
        k[:, idx[:, None], idx[None, :]] += _bending(EI, L, 12.0 * EI / (m.G * As * L * L), s)
    T = np.zeros_like(k)
    triads = m.element_triads()              # rows local x, y, z: u_local = triad @ u_global
    for b in range(4):
        T[:, 3 * b:3 * b + 3, 3 * b:3 * b + 3] = triads
    return np.einsum("eki,ekl,elj->eij", T, k, T)


def frame_stiffness(model) -> sp.csr_matrix:
    """Free-free linear elastic stiffness of ``model`` (rows ``free_dofs(model)``)."""
    Ke = element_stiffness(model)
    g = (6 * model.elements[:, :, None] + np.arange(6)).reshape(-1, 12)
    rows = np.broadcast_to(g[:, :, None], Ke.shape).ravel()
    cols = np.broadcast_to(g[:, None, :], Ke.shape).ravel()
    n = 6 * model.n_nodes
    K = sp.coo_matrix((Ke.ravel(), (rows, cols)), shape=(n, n)).tocsr()   # sums duplicates
    free = free_dofs(model)
    return K[free][:, free]


def dof_names(model, dofs) -> list[str]:
    """'node 3 uy' (or 'member 2 interior node 4 rz') of each global DOF number."""
    ids = model.node_ids
    out = []
    for g in dofs:
        row, c = divmod(int(g), 6)
        if row < len(ids):
            name = f"node {ids[row]}"
        else:
            e = int(np.flatnonzero(model.elements[:, 0] == row)[0])
            name = f"member {model.element_member[e]} interior node {model.element_position[e]}"
        out.append(f"{name} {DOFS[c]}")
    return out


def check_mechanism(model, K=None) -> None:
    """Nodes on no member and mechanisms of ``model`` on its supports: raise ValueError
    naming the nodes / DOFs.  ``K``: a solver's own free-free elastic stiffness in the order
    of ``free_dofs`` (default ``frame_stiffness(model)``)."""
    on_member = np.zeros(model.n_nodes, dtype=bool)
    on_member[model.elements] = True
    lonely = np.flatnonzero(~on_member & ~model.fixed.all(axis=1))   # declared nodes only
    if lonely.size:
        raise ValueError(f"structure.nodes: node(s) {[int(model.node_ids[r]) for r in lonely]} "
                         f"are connected to no member and not fully supported")
    free = free_dofs(model)
    K = frame_stiffness(model) if K is None else K
    held = model.node_body[free // 6] < 0          # not in a free body
    if not held.all():
        free = free[held]
        if free.size == 0:
            return
        K = K.tocsr()[held][:, held]
    # Jacobi-scaled to unit diagonal, so that the tolerance does not depend on units or sizes
    D = sp.diags(1.0 / np.sqrt(np.abs(K.diagonal())))
    S = (D @ K @ D).tocsc()
    dense = free.size <= _DENSE_CHECK
    if dense:
        w, V = sla.eigh(S.toarray())
    else:
        # (a splu of K does not fail when K is singular only to rounding: a pinned column of
        # 280 elements passed.)  The shift -tol keeps S - sigma I definite and the modes near
        # the tolerance apart: 0.1-0.7 s for 120 000 free DOFs, where sigma = -1e-6 took 350 s.
        w, V = spla.eigsh(S, k=_SPARSE_MODES, sigma=-_MECHANISM_TOL, which="LM")
    null = np.flatnonzero(w < _MECHANISM_TOL)
    if null.size:
        vec = np.abs(V[:, null]).max(axis=1)
        involved = free[vec > 0.3 * vec.max()]
        names = dof_names(model, involved[:12])
        count = null.size if dense or null.size < w.size else f"at least {null.size}"
        raise ValueError(f"structure.supports: the frame is a mechanism ({count} free "
                         f"motion(s)); unrestrained DOFs involved: {', '.join(names)}"
                         f"{' ...' if involved.size > 12 else ''}; add supports or connect "
                         f"the loose members")
