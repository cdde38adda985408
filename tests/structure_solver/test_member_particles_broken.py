"""Member particles of a fractured element (issue 25): each side moves rigidly with its end node,
exact at large rotations; nothing changes without fracture."""
import numpy as np
import pytest

from structure_solver.member_particles import MemberKinematics, generate_member_particles
from structure_solver.model import build_frame_model
from structure_solver.params import (MaterialParams, MemberParams, NodeParams, SectionParams,
                                     StructureParams, SupportParams)
from structure_solver.rotations import rotation_exp, rotation_log


def straight(dim, subsets=1):
    """A 0.4 m member along x, ``2 subsets`` elements, clamped at node 1."""
    pt = (lambda *x: x) if dim == 3 else (lambda *x: x[:2])
    return build_frame_model(StructureParams(
        materials=(MaterialParams(name="m", E=1e9, rho=500.0),),
        sections=(SectionParams(name="s", shape="rectangle", width=0.04, depth=0.03),),
        nodes=(NodeParams(id=1, x=pt(0.0, 0.0, 0.0)), NodeParams(id=2, x=pt(0.4, 0.0, 0.0))),
        members=(MemberParams(id=1, nodes=(1, 2), section="s", material="m", subsets=subsets),),
        supports=(SupportParams(node=1, fix=("all",)),)), dim)


def _rigid_about(X, c, R, t):
    return c + (X - c) @ R.T + t


@pytest.mark.parametrize("dim", [2, 3])
def test_each_side_of_a_broken_element_moves_rigidly_with_its_node(dim):
    # element 0 (nodes 0 = support, 2 = interior) breaks after the first call; then the free
    # part (nodes 2 and 1) turns by up to 2.6 rad (about z in 2D, a skew axis in 3D) about the
    # broken end and translates: the side xi >= 0 follows node 2 exactly (1e-12 m), the
    # side xi < 0 stays with the clamped node, and every distance within a side is kept
    m = straight(dim)
    p = generate_member_particles(m, 0.01)
    kin = MemberKinematics(particles=p, model=m)
    ne = m.n_elements
    assert ne == 2
    mid = m.elements[0, 1]
    broken = np.zeros(ne, dtype=bool)
    kin.update(np.zeros((m.n_nodes, 6)), np.zeros((m.n_nodes, 6)), broken)
    broken[0] = True
    axis = np.array([0.0, 0.0, 1.0]) if dim == 2 else np.array([0.3, -0.5, 0.8]) / np.sqrt(0.98)
    side_b = (p.element == 0) & (p.xi >= 0.0)
    side_a = (p.element == 0) & (p.xi < 0.0)
    X3 = np.zeros((m.n_nodes, 3))
    X3[:, :m.nodes.shape[1]] = m.nodes
    x_break = kin.positions()
    for k, angle in enumerate(np.linspace(0.4, 2.6, 6)):
        R = rotation_exp(angle * axis)
        t = np.array([0.05 * k, -0.02 * k, 0.0])
        d = np.zeros((m.n_nodes, 6))
        free = [mid, m.elements[1, 1]]
        d[free, :3] = _rigid_about(X3[free], X3[mid], R, t) - X3[free]
        d[free, 3:] = rotation_log(R)
        omega = 3.0 * axis
        vel = np.zeros((m.n_nodes, 6))
        vel[free, :3] = [0.2, 0.1, 0.0]
        vel[free, :3] += np.cross(omega, d[free, :3] + X3[free] - X3[mid])
        vel[free, 3:] = omega
        du, v = kin.update(d, vel, broken)
        x = kin.positions()
        expect = _rigid_about(x_break, X3[mid], R, t)
        assert np.abs(x[side_b] - expect[side_b]).max() < 1e-12
        assert np.abs(x[side_a] - x_break[side_a]).max() == 0.0
        assert np.abs(v[side_a]).max() == 0.0
        node_now = X3[mid] + d[mid, :3]
        v_expect = vel[mid, :3] + np.cross(omega, x[side_b] - node_now)
        assert np.abs(v[side_b] - v_expect).max() < 1e-12
        # the intact element 1 turns rigidly too (both its nodes share R): eqs 28-29 exact
        intact = p.element == 1
        assert np.abs(x[intact] - expect[intact]).max() < 1e-12
    for side in (side_a, side_b):
        q0, q = x_break[side], kin.positions()[side]
        d0 = np.linalg.norm(q0[:, None] - q0[None], axis=-1)
        d1 = np.linalg.norm(q[:, None] - q[None], axis=-1)
        assert np.abs(d1 - d0).max() < 1e-12


def test_no_broken_element_is_bit_for_bit_the_intact_motion():
    # broken=None, all False and no argument give identical arrays (the existing kernel)
    m = straight(3, subsets=2)
    p = generate_member_particles(m, 0.01)
    runs = []
    for broken in ("absent", None, np.zeros(m.n_elements, dtype=bool)):
        kin = MemberKinematics(particles=p, model=m)
        rng = np.random.default_rng(3)
        out = []
        for _ in range(3):
            d = rng.normal(scale=0.05, size=(m.n_nodes, 6))
            v = rng.normal(size=(m.n_nodes, 6))
            du, vv = kin.update(d, v) if isinstance(broken, str) else kin.update(d, v, broken)
            out.append((du.copy(), vv.copy(), kin.positions()))
        runs.append(out)
    for other in runs[1:]:
        for a, b in zip(runs[0], other):
            for u, w in zip(a, b):
                assert np.array_equal(u, w)


def test_an_element_cannot_heal():
    m = straight(2)
    kin = MemberKinematics(particles=generate_member_particles(m, 0.01), model=m)
    z = np.zeros((m.n_nodes, 6))
    kin.update(z, z, np.array([True, False]))
    with pytest.raises(ValueError, match="fracture is for good"):
        kin.update(z, z, np.array([False, False]))
    with pytest.raises(ValueError, match="broken: expected shape"):
        kin.update(z, z, np.array([True]))
