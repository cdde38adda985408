"""Contact particles: the surface layer of each member's particle lattice.

The member particles (``structure_solver.member_particles``, eq 26) of spacing ``spacing``
fill each member's box ``L x width_y (x width_z)``; the ones on its surface (first or last
lattice index along any local axis) carry the contact, with radius ``spacing / 2`` so that two
members touch at their true surfaces.  Each has a mass share: its element's mass
``rho A L_e`` over the number of contact particles of that element (the lightest a single
contact can see, used for the default stiffness).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..member_particles import MemberParticles, generate_member_particles
from ..model import FrameModel


@dataclass(frozen=True)
class ContactParticles:
    """The surface particles (a subset of the member particles) and what contact needs."""
    particles: MemberParticles   # reference state, for ``MemberKinematics``
    mass: np.ndarray             # (n,) mass share [kg]
    member_index: np.ndarray     # (n,) row of the member in ``model.member_ids``
    radius: float                # spacing / 2
    spacing: float

    @property
    def n(self) -> int:
        return self.particles.n


def _surface(axes, spacing) -> np.ndarray:
    """True where a lattice point is first or last along one of its axes."""
    keep = np.zeros(axes[0].size, dtype=bool)
    for c in axes:
        idx = np.rint((c - c.min()) / spacing).astype(np.int64)
        keep |= (idx == 0) | (idx == idx.max())
    return keep


def contact_particles(model: FrameModel, spacing: float) -> ContactParticles:
    """Surface particles of every member at ``spacing`` (``structure.contact.spacing``)."""
    try:
        full = generate_member_particles(model, spacing, members=model.member_ids)
    except ValueError as e:
        raise ValueError(f"structure.contact.spacing: {spacing:g} m: {e}") from None
    triads = model.element_triads()
    keep = np.zeros(full.n, dtype=bool)
    for k, mid in enumerate(model.member_ids):
        sel = np.flatnonzero(full.member == mid)
        e0 = model.member_elements(mid)[0]
        ex, ey, ez = triads[e0]
        xa = model.nodes[model.member_end_rows[k, 0]]
        axis_point = full.x0[sel] - full.offset0[sel]
        s = (axis_point - xa) @ ex
        axes = (s, full.offset0[sel] @ ey) + ((full.offset0[sel] @ ez,)
                                              if model.dimension == 3 else ())
        keep[sel] = _surface(axes, spacing)
    pick = np.flatnonzero(keep)
    sub = MemberParticles(x0=full.x0[pick], volume0=full.volume0[pick],
                          element=full.element[pick], member=full.member[pick],
                          xi=full.xi[pick], offset0=full.offset0[pick])
    per_element = np.bincount(sub.element, minlength=model.n_elements)
    elem_mass = model.rho * model.A * model.element_lengths()
    mass = elem_mass[sub.element] / per_element[sub.element]
    return ContactParticles(particles=sub, mass=mass,
                            member_index=member_rows(model, sub.member),
                            radius=0.5 * spacing, spacing=spacing)


def member_rows(model: FrameModel, ids) -> np.ndarray:
    """Rows in ``model.member_ids`` of the member ids ``ids``."""
    order = np.argsort(model.member_ids)
    return order[np.searchsorted(model.member_ids[order], ids)].astype(np.int64)


def member_masses(model: FrameModel) -> np.ndarray:
    """(n_members,) mass of each member (rho A L), in ``model.member_ids`` order."""
    elem_mass = model.rho * model.A * model.element_lengths()
    return np.bincount(member_rows(model, model.element_member), weights=elem_mass,
                       minlength=model.member_ids.size)


def joined_members(model: FrameModel) -> np.ndarray:
    """(n_members, n_members) bool: same member, or members sharing a node (joined).  Their
    particles never contact each other: near a joint the sections of joined members overlap
    by construction, over more than the end element when elements are shorter than the
    section depth."""
    n = model.member_ids.size
    rows = {int(m): k for k, m in enumerate(model.member_ids)}
    nodes_of = [set() for _ in range(n)]
    for e, (a, b) in enumerate(model.elements):
        k = rows[int(model.element_member[e])]
        nodes_of[k].update((int(a), int(b)))
    out = np.eye(n, dtype=bool)
    for i in range(n):
        for j in range(i + 1, n):
            if nodes_of[i] & nodes_of[j]:
                out[i, j] = out[j, i] = True
    return out
