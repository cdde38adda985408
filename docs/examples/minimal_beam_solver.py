"""A complete minimal beam solver: linear Euler-Bernoulli frame, Newmark average acceleration.

Use it with ``[structure] solver = "docs.examples.minimal_beam_solver:MinimalBeamSolver"``
(the repository root on ``sys.path``; the scene sets ``geometric_nonlinearity = false``).
Small displacements only: stiffness and triads stay those of the reference configuration, so
one factorisation serves every step.  Lumped mass (translations), no damping.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import lu_factor, lu_solve

from structure_solver.interface import BeamSolver, StepReport
from structure_solver.model import build_frame_model


def frame_stiffness(L, E, G, A, Iy, Iz, J):
    """(n_elem, 12, 12) local Euler-Bernoulli stiffness, DOFs [u v w rx ry rz] at A then B."""
    k = np.zeros((L.size, 12, 12))
    for (i, j), s in (((0, 6), E * A / L), ((3, 9), G * J / L)):            # axial, torsion
        k[:, i, i] = k[:, j, j] = s
        k[:, i, j] = k[:, j, i] = -s
    one = np.ones_like(L)
    for dofs, EI, s in (((1, 5, 7, 11), E * Iz, 1.0), ((2, 4, 8, 10), E * Iy, -1.0)):
        c, q = 6.0 * s * L, L * L                     # bending in x-y (v, rz) and x-z (w, ry)
        kb = np.stack([[12 * one, c, -12 * one, c], [c, 4 * q, -c, 2 * q],
                       [-12 * one, -c, 12 * one, -c], [c, 2 * q, -c, 4 * q]])     # (4, 4, n)
        idx = np.array(dofs)
        k[:, idx[:, None], idx] = np.moveaxis(kb, -1, 0) * (EI / L ** 3)[:, None, None]
    return k


class MinimalBeamSolver(BeamSolver):
    name = "minimal"

    def __init__(self, *, params, dimension, gravity, dt):
        super().__init__(params=params, dimension=dimension, gravity=gravity, dt=dt)
        for key in ("geometric_nonlinearity", "plasticity", "fracture", "contact", "damping"):
            if getattr(params, key):
                raise ValueError(f"structure.{key}: not supported by MinimalBeamSolver")
        m = self.model = build_frame_model(params, dimension)
        self.nodes, self.elements, self.element_member = m.nodes, m.elements, m.element_member
        n, L = m.n_nodes, m.element_lengths()
        T = np.zeros((m.n_elements, 12, 12))
        for b in range(4):
            T[:, 3 * b:3 * b + 3, 3 * b:3 * b + 3] = m.element_triads()    # rows = local axes
        ke = np.swapaxes(T, 1, 2) @ frame_stiffness(L, m.E, m.G, m.A, m.Iy, m.Iz, m.J) @ T
        dof = (6 * m.elements[:, :, None] + np.arange(6)).reshape(-1, 12)
        self.K = np.zeros((6 * n, 6 * n))
        np.add.at(self.K, (dof[:, :, None], dof[:, None, :]), ke)
        node_mass = m.point_mass.copy()
        np.add.at(node_mass, m.elements.ravel(), np.repeat(0.5 * m.rho * m.A * L, 2))
        self.M = np.zeros(6 * n)                                  # lumped, translations only
        for c in range(3):
            self.M[c::6] = node_mass
        g = np.zeros(3)
        g[:self.gravity.size] = self.gravity
        self.weight = (node_mass[:, None] * np.r_[g, 0.0, 0.0, 0.0]).ravel()
        self.free = ~m.fixed.ravel()
        self.beta, self.gamma = 0.25, 0.5                         # average acceleration
        self._factor_h = None
        self.reset()

    def _factor(self, h):
        if self._factor_h != h:
            f = self.free
            K_eff = self.K[np.ix_(f, f)] + np.diag(self.M[f]) / (self.beta * h * h)
            self._lu, self._factor_h = lu_factor(K_eff), h
        return self._lu

    def step(self, t_next, external):
        h, b, g = t_next - self.t, self.beta, self.gamma
        u, v, a = self.u, self.v, self.a
        F = np.asarray(external, float).ravel() + self.model.external_loads(t_next).ravel()
        rhs = F + self.weight + self.M * (u / (b * h * h) + v / (b * h) + (0.5 / b - 1) * a)
        u1 = np.zeros_like(u)
        u1[self.free] = lu_solve(self._factor(h), rhs[self.free])
        a1 = (u1 - u) / (b * h * h) - v / (b * h) - (0.5 / b - 1.0) * a
        self.v = v + h * ((1.0 - g) * a + g * a1)
        self.u, self.a, self.t = u1, a1, t_next
        return StepReport(iterations=1, residual=0.0)                   # linear: one solve

    def displacements(self):
        return self.u.reshape(-1, 6).copy()

    def velocities(self):
        return self.v.reshape(-1, 6).copy()

    def element_axial_strain(self):
        d = self.displacements()[:, :3]
        ex = self.model.element_triads()[:, 0]
        du = d[self.elements[:, 1]] - d[self.elements[:, 0]]
        return np.einsum("ij,ij->i", du, ex) / self.model.element_lengths()

    def element_frames(self):
        return self.model.element_triads()                              # small rotations

    def commit(self):
        self._saved = (self.u.copy(), self.v.copy(), self.a.copy(), self.t)

    def revert(self):
        self.u, self.v, self.a = (x.copy() for x in self._saved[:3])
        self.t = self._saved[3]

    def reset(self):
        self.u, self.v, self.a = (np.zeros(6 * self.model.n_nodes) for _ in range(3))
        self.t = 0.0
        self.commit()

    def state(self):                                    # for checkpoints: the committed state
        u, v, a, t = self._saved
        return {"u": u.copy(), "v": v.copy(), "a": a.copy(), "t": t}

    def load_state(self, state):                        # continue from a state()
        self.u, self.v, self.a = (np.array(state[k], dtype=float) for k in "uva")
        self.t = float(state["t"])
        self.commit()
