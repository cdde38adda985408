"""``ContactModel``: contact particle forces -> nodal loads (n_nodes, 6) for any BeamSolver.

Built from the ``[structure.contact]`` table, the ``FrameModel`` and the walls.  ``evaluate``
takes the contact particles' positions and velocities (moved with the beam by
``MemberKinematics``, eqs 28-29), bins them (``grid``), counts the contacts of every member
(for the mass per contact m*, law.py), computes the forces (``forces``) and lumps them to the
element nodes by eqs 31-34 (``structure_solver.lumping``, the fluid loads' lumping).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..broken_elements import LumpingMap, lumping_map
from ..lumping import assemble_nodal_loads, element_nodal_loads
from ..member_particles import MemberKinematics
from ..model import FrameModel
from .forces import contact_forces
from .grid import CellGrid
from .law import default_stiffness, largest_dt, zeta_for_restitution
from .params import OMEGA_DT_MAX, ContactParams
from .particles import contact_particles, joined_members, member_masses
from .walls import ContactWalls

#: lightest member density contact accepts [kg/m^3] (a massless node cannot take a force)
MIN_DENSITY = 10.0


@dataclass(frozen=True)
class ContactStats:
    touching: int              # contact particles touching a partner or a wall
    max_penetration: float     # largest overlap as a fraction of spacing
    normal_force: float        # sum of the normal forces of all contacts [N]
    member_force: np.ndarray   # (n_members, 3) contact force on each member [N]
    deepest_member: int        # member id of the particle of the largest overlap (-1: none)


@dataclass(frozen=True)
class ContactResult:
    nodal: np.ndarray          # (n_nodes, 6) [Fx Fy Fz Mx My Mz] by eqs 31-34
    forces: np.ndarray         # (n, 3) force on each contact particle
    torques: np.ndarray        # (n, 3) their moment about its centre (contact points)
    stats: ContactStats


class ContactModel:
    """Particle contact of a frame; see the module docstring.  ``dt`` is the structure step
    (the default stiffness and the stiffness check use it); ``spacing`` is the default of
    ``contact.spacing`` (``fluid.dx`` in coupled scenes)."""

    def __init__(self, params: ContactParams, model: FrameModel, walls: ContactWalls | None,
                 *, dt: float, spacing: float | None = None):
        self.params, self.model = params, model
        self.walls = ContactWalls.empty() if walls is None else walls
        if params.planes:
            self.walls = self.walls + ContactWalls.planes([p.point for p in params.planes],
                                                          [p.normal for p in params.planes])
        spacing = params.spacing if params.spacing is not None else spacing
        if spacing is None:
            raise ValueError("structure.contact.spacing: required in a scene without [fluid] "
                             "(it defaults to fluid.dx); give the contact particle spacing [m], "
                             "e.g. a third of the thinnest section")
        self._check_density()
        self.particles = contact_particles(model, spacing)
        self.spacing = spacing
        self.dim = model.dimension
        self.joined = joined_members(model)
        self.member_mass = member_masses(model)
        m_min = float(self.particles.mass.min())
        self.m_min = m_min
        if params.stiffness is None:
            self.stiffness = default_stiffness(m_min, dt)
        else:
            self.stiffness = params.stiffness
            if dt > largest_dt(params.stiffness, m_min) * (1.0 + 1e-12):
                raise ValueError(
                    f"structure.contact.stiffness: {params.stiffness:g} N/m needs structure.dt "
                    f"<= {largest_dt(params.stiffness, m_min):.3g} s (declared {dt:g} s): "
                    f"omega dt <= {OMEGA_DT_MAX} for the lightest contact particle "
                    f"({m_min:.3g} kg); lower it or leave it out for the default "
                    f"{default_stiffness(m_min, dt):.3g} N/m")
        self.zeta = zeta_for_restitution(params.restitution)
        n = self.particles.n
        self.grid = CellGrid(n, spacing)
        self._f = np.zeros((n, 3))
        self._tq = np.zeros((n, 3))
        self._count = np.zeros(n, dtype=np.int64)
        self._pen = np.zeros(n)
        self._fn = np.zeros(n)
        self._elements = np.ascontiguousarray(model.elements, dtype=np.int64)
        p = self.particles.particles
        self.piece = np.zeros(n, dtype=np.int64)          # all one piece until a fracture
        # particles of an element at a support with fixed translations: the member is built
        # into the ground there, so its particles neither rest on nor rub the floor
        held = model.fixed[:, :3].all(axis=1)
        self.no_walls = np.ascontiguousarray(held[self._elements[p.element]].any(axis=1),
                                             dtype=np.uint8)
        self._lump = LumpingMap(element=p.element, xi=p.xi)

    def set_broken(self, broken, follow, positions, nodes_current) -> None:
        """After a fracture (``broken`` (n_elem,) bool; ``follow`` (n,) the node row each
        contact particle of a broken element moves with, -1 otherwise): the pieces are the
        connected parts of the frame through intact elements, and joined members (or one
        member) contact each other across a fracture; contact forces on a broken element's
        particles go to their own side (``broken_elements.lumping_map``, as the fluid's)."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        m, p = self.model, self.particles.particles
        intact = self._elements[~np.asarray(broken, dtype=bool)]
        graph = coo_matrix((np.ones(len(intact)), (intact[:, 0], intact[:, 1])),
                           shape=(m.n_nodes, m.n_nodes))
        _, label = connected_components(graph, directed=False)
        node = np.where(follow >= 0, follow, self._elements[p.element, 0])
        self.piece = np.ascontiguousarray(label[node], dtype=np.int64)
        self._lump = lumping_map(p.element, p.xi, positions, m.nodes, nodes_current,
                                 self._elements, broken)

    def _check_density(self):
        m = self.model
        for k, mid in enumerate(m.member_ids):
            rho = float(m.rho[m.member_elements(mid)[0]])
            if rho < MIN_DENSITY:
                raise ValueError(f"structure.members[{k}].material: member {mid} has density "
                                 f"{rho:g} kg/m^3; contact needs >= {MIN_DENSITY:g} kg/m^3 "
                                 f"(a lighter body takes contact forces on almost no mass)")

    def kinematics(self) -> MemberKinematics:
        """``MemberKinematics`` moving the contact particles with the beam (eqs 28-29)."""
        return MemberKinematics(particles=self.particles.particles, model=self.model)

    def _pass(self, mode, x, v, m_star):
        contact_forces(mode, x, v, self.grid, self.dim, self.particles.member_index,
                       self.piece, self.no_walls, self.joined, m_star, self.stiffness, self.zeta, self.params.friction,
                       self.spacing, self.walls, self._f, self._tq, self._count, self._pen,
                       self._fn)

    def evaluate(self, positions, velocities, nodes_current) -> ContactResult:
        """Contact forces at particle ``positions`` (n, 3) moving at ``velocities`` (n, 3),
        lumped on the frame whose nodes are at ``nodes_current`` (n_nodes, 3)."""
        return self.evaluate_at(positions, velocities, positions, nodes_current)

    def evaluate_at(self, positions, velocities, lump_positions, nodes_current) -> ContactResult:
        """``evaluate`` with the forces found at ``positions`` (e.g. predicted ahead, see
        ``structure_solver.stepping``) and lumped at ``lump_positions`` on ``nodes_current``."""
        x = np.ascontiguousarray(positions, dtype=float)
        v = np.ascontiguousarray(velocities, dtype=float)
        self.grid.fill(x)
        self._pass(0, x, v, self.member_mass)
        per_member = np.bincount(self.particles.member_index, weights=self._count,
                                 minlength=self.member_mass.size)
        m_star = self.member_mass / np.maximum(per_member, 1.0)
        self._pass(1, x, v, m_star)
        p = self.particles.particles
        f = self._f.copy()
        lump = self._lump
        el = element_nodal_loads(f, lump_positions, lump.element, lump.xi, nodes_current,
                                 self._elements, 3, full_moment=True)
        nodal = assemble_nodal_loads(el, self._elements, self.model.n_nodes)
        ends = self._elements[lump.element]            # particle torques by N1, N2 (eq 24-25)
        np.add.at(nodal[:, 3:], ends[:, 0], 0.5 * (1.0 - lump.xi)[:, None] * self._tq)
        np.add.at(nodal[:, 3:], ends[:, 1], 0.5 * (1.0 + lump.xi)[:, None] * self._tq)
        if self.dim == 2:
            nodal[:, 2:5] = 0.0
        member_force = np.stack([np.bincount(self.particles.member_index, weights=f[:, c],
                                             minlength=self.member_mass.size)
                                 for c in range(3)], axis=1)
        i = int(np.argmax(self._pen)) if self._pen.size else -1
        worst = float(self._pen[i]) if i >= 0 else 0.0
        stats = ContactStats(touching=int(np.count_nonzero(self._count)),
                             max_penetration=worst, normal_force=float(self._fn.sum()),
                             member_force=member_force,
                             deepest_member=int(p.member[i]) if worst > 0.0 else -1)
        return ContactResult(nodal=nodal, forces=f, torques=self._tq.copy(), stats=stats)
