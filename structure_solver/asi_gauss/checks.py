"""Per-element constants from the frame model and the input checks of the ASI-Gauss solver."""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..params import DOFS

#: eigenvalue of the Jacobi-scaled elastic stiffness (unit diagonal) below which a DOF
#: combination counts as free.  Measured (2D/3D cantilevers, pinned columns, portals, up to
#: 20 000 elements per member): a mechanism's eigenvalues are rounding, |lambda| <= 1e-16; a
#: supported frame's smallest is ~1.6 / (N L/h)^2 for N elements per member of slenderness
#: L/h (shear-dominated diagonal), e.g. 6.7e-10 for 1000 elements at L/h = 49, 6.4e-14 for
#: 5000 elements at L/h = 1000.  1e-14 leaves 100x over rounding and admits N L/h < 1.2e7.
_MECHANISM_TOL = 1e-14
#: largest free-DOF count for the dense check; above, the smallest modes by sparse shift-invert
_DENSE_CHECK = 800
#: smallest modes sought by the sparse check (a free 3D body has 6)
_SPARSE_MODES = 6


def section_stiffness(m) -> np.ndarray:
    """(ne, 6) D = (EA, G Asy, G Asz, G J, E Iy, E Iz) (section.py order)."""
    return np.stack([m.E * m.A, m.G * m.Asy, m.G * m.Asz, m.G * m.J, m.E * m.Iy, m.E * m.Iz],
                    axis=1)


def fully_plastic(m, params) -> np.ndarray:
    """(ne, 4) fully plastic (N0, Mx0, My0, Mz0) = sigma_y (A, Zt/sqrt(3), Zpy, Zpz).

    The torsional plastic modulus is approximated by ``Zt = 2/3 (Zpy + Zpz)``, exact for a
    square (sand-heap ``b^3/3``) and 15 % low for a circle.  Infinite without plasticity.
    """
    if not params.plasticity:
        return np.full((m.n_elements, 4), np.inf)
    sy = m.yield_stress
    zt = 2.0 / 3.0 * (m.Zpy + m.Zpz)
    return np.stack([sy * m.A, sy * zt / np.sqrt(3.0), sy * m.Zpy, sy * m.Zpz], axis=1)


def damping_coefficients(damping) -> tuple[float, float]:
    """Rayleigh (a0, a1) from (a0, a1) or from two ratios at two frequencies:
    zeta_i = a0/(2 w_i) + a1 w_i/2."""
    if damping is None:
        return 0.0, 0.0
    if damping.ratios is not None:
        w = 2.0 * np.pi * np.asarray(damping.frequencies, dtype=float)
        if abs(w[0] - w[1]) <= 1e-12 * w.max():
            raise ValueError("structure.damping.frequencies: the two frequencies must differ")
        A = np.array([[0.5 / w[0], 0.5 * w[0]], [0.5 / w[1], 0.5 * w[1]]])
        a0, a1 = np.linalg.solve(A, np.asarray(damping.ratios, dtype=float))
        if a0 < 0.0 or a1 < 0.0:
            raise ValueError(f"structure.damping.ratios: {damping.ratios} at "
                             f"{damping.frequencies} Hz give a negative Rayleigh coefficient "
                             f"(a0 = {a0:.4g}, a1 = {a1:.4g}); use closer ratios")
        return float(a0), float(a1)
    return float(damping.a0 or 0.0), float(damping.a1 or 0.0)


def _dof_names(solver, dofs) -> list[str]:
    ids = solver.model.node_ids
    n_decl = len(ids)
    out = []
    for g in dofs:
        row, c = divmod(int(g), 6)
        if row < n_decl:
            name = f"node {ids[row]}"
        else:
            e = int(np.flatnonzero(solver.model.elements[:, 0] == row)[0])
            name = (f"member {solver.model.element_member[e]} interior node "
                    f"{solver.model.element_position[e]}")
        out.append(f"{name} {DOFS[c]}")
    return out


def check_model(solver) -> None:
    """Bad input and mechanisms: raise ValueError naming the member / node / DOF."""
    m, p = solver.model, solver.params
    members = {int(mid): k for k, mid in enumerate(m.member_ids)}
    if p.fracture:
        bad = ~(np.isfinite(m.width_y) & np.isfinite(m.width_z))
        if bad.any():
            mid = int(m.element_member[np.flatnonzero(bad)[0]])
            raise ValueError(f"structure.members[{members[mid]}].section: member {mid} needs a "
                             f"section with width and depth for the fracture strain criterion")
        bad = ~np.isfinite(m.fracture_strain)
        if bad.any():
            mid = int(m.element_member[np.flatnonzero(bad)[0]])
            raise ValueError(f"structure.members[{members[mid]}].material: member {mid} needs "
                             f"fracture_strain when fracture = true")
    if p.plasticity:
        bad = ~(np.isfinite(solver._sig0).all(axis=1) & (solver._sig0 > 0).all(axis=1))
        if bad.any():
            mid = int(m.element_member[np.flatnonzero(bad)[0]])
            raise ValueError(f"structure.members[{members[mid]}].section: member {mid} needs "
                             f"yield_stress, Zpy and Zpz for plasticity")
    asm = solver._asm
    lonely = asm.free[asm.diagonal < 0]
    if lonely.size:
        rows = sorted({int(g) // 6 for g in lonely})
        raise ValueError(f"structure.nodes: node(s) {[int(m.node_ids[r]) for r in rows if r < len(m.node_ids)]} "
                         f"are connected to no member and not fully supported")
    # linear elastic stiffness at the reference configuration, Jacobi-scaled to unit diagonal
    Ke = np.einsum("eki,ekl,elj->eij", solver._B0, _local_stiffness(solver), solver._B0)
    K = asm.matrix(asm.assemble(Ke))
    D = sp.diags(1.0 / np.sqrt(np.abs(K.diagonal())))
    S = (D @ K @ D).tocsc()
    dense = asm.n_free <= _DENSE_CHECK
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
        involved = asm.free[vec > 0.3 * vec.max()]
        names = _dof_names(solver, involved[:12])
        count = null.size if dense or null.size < w.size else f"at least {null.size}"
        raise ValueError(f"structure.supports: the frame is a mechanism ({count} free "
                         f"motion(s)); unrestrained DOFs involved: {', '.join(names)}"
                         f"{' ...' if involved.size > 12 else ''}; add supports or connect "
                         f"the loose members")


def _local_stiffness(solver) -> np.ndarray:
    """(ne, 7, 7) elastic L0 Bl^T D Bl at the elements' initial integration points."""
    from .section import generalized_strain_matrix
    ne = solver.model.n_elements
    out = np.zeros((ne, 7, 7))
    Bl = np.zeros((6, 7))
    for e in range(ne):               # construction only
        generalized_strain_matrix(solver._asi_s[e], solver._L0[e], Bl)
        out[e] = solver._L0[e] * Bl.T @ (solver._D[e][:, None] * Bl)
    return out
