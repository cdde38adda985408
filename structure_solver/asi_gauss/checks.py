"""Per-element constants from the frame model and the input checks of the ASI-Gauss solver."""
from __future__ import annotations

import numpy as np

from ..stability import check_mechanism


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
    # the shared test (nodes on no member, null space) on this solver's own elastic stiffness
    # at the reference configuration, so that its tolerance holds for what this solver solves
    asm = solver._asm
    Ke = np.einsum("eki,ekl,elj->eij", solver._B0, _local_stiffness(solver), solver._B0)
    check_mechanism(m, asm.matrix(asm.assemble(Ke)))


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
