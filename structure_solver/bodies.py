"""Free bodies (``[[structure.bodies]]``): lumped masses, centres of mass and the initial
rigid-body velocity field every beam solver starts from.

A body is a group of members without supports.  Its initial velocity is a rigid motion about
its centre of mass: at each of its nodes

    v(x) = v0 + omega x (x - x_cm),        rotational DOFs: omega,

with ``x_cm`` the centre of the lumped masses (half of each element's ``rho A L`` at either
end plus point masses, the same lumping the solvers use, which puts the centre of a uniform
member at its midpoint exactly).  2D: omega = (0, 0, omega_z).
"""
from __future__ import annotations

import numpy as np

from .model import FrameModel


def lumped_node_mass(model: FrameModel) -> np.ndarray:
    """(n_nodes,) translational lumped mass: half of each element's rho A L at either end,
    plus the point masses."""
    m = model.point_mass.astype(float).copy()
    half = 0.5 * model.rho * model.A * model.element_lengths()
    np.add.at(m, model.elements.reshape(-1), np.repeat(half, 2))
    return m


def body_centres_of_mass(model: FrameModel, x=None) -> np.ndarray:
    """(n_bodies, 3) centre of mass of each body at node positions ``x`` (n_nodes, 3),
    default the reference configuration."""
    x = model.nodes if x is None else np.asarray(x, dtype=float)
    mass = lumped_node_mass(model)
    out = np.zeros((len(model.body_names), 3))
    for b in range(len(model.body_names)):
        rows = np.flatnonzero(model.node_body == b)
        w = mass[rows]
        if not w.sum() > 0.0:
            raise ValueError(f"structure.bodies[{b}]: body {model.body_names[b]!r} has no mass; "
                             f"give its materials rho > 0 or add point masses")
        out[b] = w @ x[rows] / w.sum()
    return out


def initial_body_velocities(params, model: FrameModel) -> np.ndarray:
    """(n_nodes, 6) initial velocities of the nodes of every body (zero elsewhere):
    v0 + omega x (x - x_cm) on ux uy uz, omega on rx ry rz (2D: omega about z)."""
    v = np.zeros((model.n_nodes, 6))
    if not params.bodies:
        return v
    dim = model.dimension
    centres = body_centres_of_mass(model)
    for b, body in enumerate(params.bodies):
        rows = np.flatnonzero(model.node_body == b)
        v0, w = np.zeros(3), np.zeros(3)
        if body.initial_velocity is not None:
            if len(body.initial_velocity) != dim:
                raise ValueError(f"structure.bodies[{b}].initial_velocity: expected {dim} "
                                 f"components, got {len(body.initial_velocity)}")
            v0[:dim] = body.initial_velocity
        if body.initial_angular_velocity is not None:
            spin = np.asarray(body.initial_angular_velocity, dtype=float)
            if spin.size != (1 if dim == 2 else 3):
                raise ValueError(f"structure.bodies[{b}].initial_angular_velocity: expected "
                                 f"{1 if dim == 2 else 3} component(s) in {dim}D, got "
                                 f"{spin.size}")
            w[2 if dim == 2 else slice(None)] = spin[0] if dim == 2 else spin
        v[rows, :3] = v0 + np.cross(w, model.nodes[rows] - centres[b])
        v[rows, 3:] = w
    return v


def rigid_body_accelerations(params, model: FrameModel, mass, dofs) -> np.ndarray:
    """(6 n_nodes,) accelerations of the bodies' initial rigid motions (zero elsewhere), so
    that a solver's first step continues it instead of exciting the stiff elastic modes.

    For a body spinning at omega: ``a = alpha x r + omega x (omega x r)`` on ux uy uz and
    ``alpha`` on rx ry rz, ``r = x - x_cm``.  ``alpha`` (and a zero acceleration of the
    centre) make the inertia forces free of net force and torque, ``Phi^T M a = 0`` with
    ``Phi`` the body's six rigid modes: Euler's torque-free equation for the solver's own
    mass matrix ``mass`` (sparse or dense, rows and columns ``dofs`` of the flat
    6 n_nodes DOF vector).  Loads and gravity are the solver's part (``M a = F - q``).
    """
    n = model.n_nodes
    out = np.zeros(6 * n)
    if not params.bodies:
        return out
    spin = initial_body_velocities(params, model)[:, 3:]
    centres = body_centres_of_mass(model)
    dofs = np.asarray(dofs)
    for b in range(len(params.bodies)):
        rows = np.flatnonzero(model.node_body == b)
        w = spin[rows[0]]
        if not w.any():
            continue
        r = model.nodes[rows] - centres[b]
        ac = np.zeros((n, 6))
        ac[rows, :3] = np.cross(w, np.cross(w, r))
        phi = np.zeros((n, 6, 6))                       # (node, dof, mode)
        for k in range(3):
            e = np.eye(3)[k]
            phi[rows, k, k] = 1.0
            phi[rows, :3, 3 + k] = np.cross(e, r)
            phi[rows, 3 + k, 3 + k] = 1.0
        P = phi.reshape(6 * n, 6)[dofs]
        P = P[:, np.linalg.norm(P, axis=0) > 0.0]       # 2D: the in-plane modes
        acf = ac.reshape(-1)[dofs]
        MP = mass @ P
        q = np.linalg.solve(P.T @ MP, -(MP.T @ acf))
        out[dofs] += P @ q + acf
    return out
