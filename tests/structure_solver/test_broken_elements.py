"""Lumping map after fracture (structure_solver/broken_elements.py): the fluid's loads on a
broken element's particles go to an intact element at the node on their side, conserving the
force and the moment of forces perpendicular to that element's chord."""
import sys
from pathlib import Path

import numpy as np
import pytest

from coupling.mapping import element_nodal_loads
from structure_solver.broken_elements import lumping_map, sent_strain
from structure_solver.member_particles import generate_member_particles
from structure_solver.rotations import rotation_exp

sys.path.insert(0, str(Path(__file__).parent))
from test_member_particles import frame  # noqa: E402  (members 7: 4 elements, 8: 2 elements)


def _moved(m, p, dim):
    """A rigid motion of the whole frame (turn 0.7 rad, shift): current nodes, particles."""
    R = rotation_exp(np.array([0.0, 0.0, 0.7]) if dim == 2 else np.array([0.2, -0.4, 0.6]))
    t = np.array([0.3, -0.1, 0.0 if dim == 2 else 0.2])
    return m.nodes @ R.T + t, p.x0 @ R.T + t


def _resultant(loads, nodes, elements, point):
    """Total force and moment about ``point`` of the nodal forces and torques (n_elem, 2, 6)."""
    F = loads[:, :, :3].sum(axis=(0, 1))
    arm = nodes[elements] - point                       # (n_elem, 2, 3)
    M = (np.cross(arm, loads[:, :, :3]) + loads[:, :, 3:]).sum(axis=(0, 1))
    return F, M


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("broken_rows", [[1], [3], [1, 2]])
def test_reassigned_particles_conserve_force_and_moment(dim, broken_rows):
    # [1]: interior element of member 7, both sides move to its neighbours 0 and 2 (aligned);
    # [3]: the last element of member 7, side B goes to member 8 at the corner node (the only
    # intact element there); [1, 2]: two broken elements in a row leave their shared node
    # with none intact, so those particles stay at xi = +-1 on it.  Forces perpendicular to the
    # chord of the element each particle is lumped to: force and moment about a random point
    # equal the particles' own to 1e-12 (relative)
    m = frame(dim)
    p = generate_member_particles(m, 0.01)
    nodes_now, x = _moved(m, p, dim)
    broken = np.zeros(m.n_elements, dtype=bool)
    broken[broken_rows] = True
    lm = lumping_map(p.element, p.xi, x, m.nodes, nodes_now, m.elements, broken)
    moved = broken[p.element]
    assert np.array_equal(lm.element[~moved], p.element[~moved])
    assert np.array_equal(lm.xi[~moved], p.xi[~moved])
    kept = moved & broken[lm.element]
    if broken_rows == [1, 2]:
        shared = m.elements[1, 1]
        assert kept.any() and np.all(m.elements[lm.element[kept], (lm.xi[kept] > 0).astype(int)]
                                     == shared)
        assert np.all(np.abs(lm.xi[kept]) == 1.0)
    else:
        assert not kept.any()
    side_node = m.elements[p.element, (p.xi >= 0).astype(int)]
    new = moved & ~kept
    assert np.all((m.elements[lm.element[new]] == side_node[new, None]).any(axis=1))
    rng = np.random.default_rng(7)
    f = rng.normal(size=(p.n, 3))
    if dim == 2:
        f[:, 2] = 0.0
    axis = nodes_now[m.elements[lm.element, 1]] - nodes_now[m.elements[lm.element, 0]]
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    f -= np.sum(f * axis, axis=1, keepdims=True) * axis
    f[kept] = 0.0           # on a node without an intact element: only the force is kept
    loads = element_nodal_loads(f[:, :dim], x[:, :dim], lm.element, lm.xi, nodes_now,
                                m.elements, dim)
    point = np.array([0.7, -0.3, 0.4 if dim == 3 else 0.0])
    F, M = _resultant(loads, nodes_now, m.elements, point)
    scale = np.abs(f).sum()
    assert np.abs(F - f.sum(axis=0)).max() < 1e-12 * scale
    assert np.abs(M - np.cross(x - point, f).sum(axis=0)).max() < 1e-12 * scale
    # a broken element passes loads only to a node of its own without an intact element
    bare = set(side_node[kept].tolist())
    for e in broken_rows:
        for end in (0, 1):
            if m.elements[e, end] not in bare:
                assert np.abs(loads[e, end]).max() == 0.0


def test_a_broken_base_keeps_its_support_side_on_the_support_node():
    m = frame(2)
    p = generate_member_particles(m, 0.01)
    broken = np.zeros(m.n_elements, dtype=bool)
    broken[0] = True
    lm = lumping_map(p.element, p.xi, p.x0, m.nodes, m.nodes, m.elements, broken)
    a = (p.element == 0) & (p.xi < 0)
    b = (p.element == 0) & (p.xi >= 0)
    assert np.all(lm.element[a] == 0) and np.all(lm.xi[a] == -1.0)
    assert np.all(lm.element[b] == 1) and np.all(lm.xi[b] < -1.0)
    assert sent_strain(np.array([0.1, 0.2]), np.array([True, False])).tolist() == [0.0, 0.2]
