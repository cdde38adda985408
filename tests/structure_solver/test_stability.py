"""The solver-independent model checks (``structure_solver.stability``): the elastic frame
stiffness against hand values, mechanisms found and named on the dense and the sparse path
(above ``_DENSE_CHECK`` free DOFs), legitimate frames not flagged, nodes on no member."""
from dataclasses import replace

import numpy as np
import pytest

from structure_solver import stability
from structure_solver.asi_gauss.examples import cantilever, portal
from structure_solver.interface import BeamSolver
from structure_solver.model import build_frame_model
from structure_solver.params import MemberParams, NodeParams, SupportParams
from structure_solver.stability import check_mechanism, element_stiffness, frame_stiffness


def _supports(p, *fixes):
    return replace(p, supports=tuple(SupportParams(node=n, fix=f) for n, f in fixes))


def _check(p, dim):
    check_mechanism(build_frame_model(p, dim))


def test_one_element_fixed_at_a_is_the_timoshenko_cantilever():
    # a tilted 3D rectangle, one element: node B's flexibility (K_BB^-1) in the element's
    # local axes is diag(L/EA, L^3/3EIz + L/GAsy, L^3/3EIy + L/GAsz, L/GJ, ...), to 1e-9
    p = cantilever(dimension=3, width=0.1, depth=0.3)
    p = replace(p, nodes=(NodeParams(id=1, x=(0.0, 0.0, 0.0)),
                          NodeParams(id=2, x=(1.0, 2.0, 2.0))),
                members=(replace(p.members[0], orientation=(0.0, 1.0, 0.0)),))
    m = build_frame_model(p, 3)
    L, E, G = m.element_lengths()[0], m.E[0], m.G[0]
    R = m.element_triads()[0]
    C = np.linalg.inv(element_stiffness(m)[0][6:, 6:])
    trans, rot = R @ C[:3, :3] @ R.T, R @ C[3:, 3:] @ R.T
    assert np.diag(trans) == pytest.approx([
        L / (E * m.A[0]), L ** 3 / (3 * E * m.Iz[0]) + L / (G * m.Asy[0]),
        L ** 3 / (3 * E * m.Iy[0]) + L / (G * m.Asz[0])], rel=1e-9)
    assert np.diag(rot) == pytest.approx([L / (G * m.J[0]), L / (E * m.Iy[0]),
                                          L / (E * m.Iz[0])], rel=1e-9)
    assert m.Iy[0] != pytest.approx(m.Iz[0])           # the two bending planes are told apart


def test_cantilever_tip_stiffness_after_eliminating_the_fixed_dofs():
    # 2D, 4 elements assembled: tip uy flexibility L^3/(3 E Iz) + L/(G Asy), exact, to 1e-9
    m = build_frame_model(cantilever(length=2.0, width=0.05, subsets=2), 2)
    K = frame_stiffness(m)
    free = stability.free_dofs(m)
    assert K.shape == (free.size,) * 2 == (12, 12)
    f = np.zeros(free.size)
    f[free == 6 * 1 + 1] = 1.0                          # node row 1 (the tip), uy
    tip = np.linalg.solve(K.toarray(), f)[free == 7][0]
    assert tip == pytest.approx(8.0 / (3 * m.E[0] * m.Iz[0]) + 2.0 / (m.G[0] * m.Asy[0]),
                                rel=1e-9)


# paper case 2 column (L/h = 49): subsets 3 (dense), 1500 (9000 free DOFs in 2D, sparse)
@pytest.mark.parametrize("subsets", [3, 1500])
@pytest.mark.parametrize("dim, fixes, expect", [
    (2, [(1, ("ux", "uy"))], r"\(1 free motion\(s\)\).*node 2 uy"),            # pin: topples
    (2, [(1, ("uy",)), (2, ("uy",))], r"\(1 free motion\(s\)\).*node 1 ux"),    # on rollers
    (3, [(1, ("ux", "uy", "uz"))], r"\(3 free motion\(s\)\).*node 1 rx"),      # 3D pin, twist
])
def test_mechanism_is_found_and_its_dofs_named(subsets, dim, fixes, expect):
    p = _supports(cantilever(dimension=dim, length=2.453, width=0.05, subsets=subsets), *fixes)
    sparse = stability.free_dofs(build_frame_model(p, dim)).size > stability._DENSE_CHECK
    assert sparse == (subsets > 3)
    with pytest.raises(ValueError, match="structure.supports: the frame is a mechanism " + expect):
        _check(p, dim)


@pytest.mark.parametrize("dim, p", [
    (2, cantilever(length=2.453, width=0.05, subsets=6)),
    (2, cantilever(length=2.453, width=0.05, subsets=1500)),
    # slender 10 m x 1 cm, 5000 elements: smallest scaled eigenvalue 6.5e-14 (tolerance 1e-14;
    # Euler-Bernoulli blocks would give 8.8e-16 and flag it)
    (2, cantilever(length=10.0, width=0.01, subsets=2500)),
    (3, portal(subsets=2, dimension=3)),
    (3, portal(subsets=500, dimension=3)),                                  # 4000 elements
])
def test_supported_frame_is_not_a_mechanism(dim, p):
    _check(p, dim)


def test_node_on_no_member_is_named():
    p = cantilever(subsets=1)
    p = replace(p, nodes=p.nodes + (NodeParams(id=9, x=(5.0, 5.0)),))
    with pytest.raises(ValueError, match=r"structure.nodes: node\(s\) \[9\] are connected to "
                                         r"no member and not fully supported"):
        _check(p, 2)
    _check(_supports(p, (1, ("all",)), (9, ("all",))), 2)        # fully supported: harmless


def test_loose_member_is_a_mechanism():
    p = cantilever(subsets=1)
    p = replace(p, nodes=p.nodes + (NodeParams(id=3, x=(1.0, 1.0)),
                                    NodeParams(id=4, x=(2.0, 1.0))),
                members=p.members + (MemberParams(id=2, nodes=(3, 4), section="s", material="m"),))
    with pytest.raises(ValueError, match=r"mechanism \(3 free motion\(s\)\).*node 3 ux"):
        _check(p, 2)


class _AnySolver(BeamSolver):
    """A user's solver that defines no check_input of its own."""


def test_default_check_input_runs_the_model_checks_for_any_solver():
    p = _supports(cantilever(), (1, ("ux", "uy")))
    with pytest.raises(ValueError, match="structure.supports: the frame is a mechanism"):
        _AnySolver.check_input(params=p, dimension=2, gravity=(0.0, -9.81), dt=1e-3)
    _AnySolver.check_input(params=cantilever(), dimension=2, gravity=(0.0, -9.81), dt=1e-3)
