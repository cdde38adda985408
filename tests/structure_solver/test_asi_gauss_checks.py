"""ASI-Gauss input checks: the shared mechanism check (``structure_solver.stability``) on
ASI-Gauss's own stiffness for large models (sparse shift-invert, above ``_DENSE_CHECK`` free
DOFs), unsupported options, and the ``check_input`` hook."""
from dataclasses import replace

import pytest

from structure_solver import stability
from structure_solver.asi_gauss import checks
from structure_solver.asi_gauss.examples import cantilever, portal
from structure_solver.asi_gauss.solver import AsiGaussSolver
from structure_solver.params import SupportParams


def _solver(p, dim=2):
    return AsiGaussSolver(params=p, dimension=dim, gravity=(0.0,) * dim, dt=1e-3)


def _supports(p, *fixes):
    return replace(p, supports=tuple(SupportParams(node=n, fix=f) for n, f in fixes))


# paper case 2 column (L/h = 49) with 3000 elements: 9000 free DOFs in 2D, far above the
# dense limit; a splu of its stiffness did not fail for the pin, so these passed before
BIG = dict(length=2.453, width=0.05, subsets=1500)


@pytest.mark.parametrize("dim, fixes, expect", [
    (2, [(1, ("ux", "uy"))], r"\(1 free motion\(s\)\).*node 2 uy"),            # pin: topples
    (2, [(1, ("uy",)), (2, ("uy",))], r"\(1 free motion\(s\)\).*node 1 ux"),    # on rollers
    (3, [(1, ("ux", "uy", "uz"))], r"\(3 free motion\(s\)\).*node 1 rx"),      # 3D pin, twist
])
def test_large_mechanism_is_found_and_its_dofs_named(dim, fixes, expect):
    p = _supports(cantilever(dimension=dim, **BIG), *fixes)
    with pytest.raises(ValueError, match="structure.supports: the frame is a mechanism " + expect):
        _solver(p, dim)


@pytest.mark.parametrize("dim, p", [
    (2, cantilever(**BIG)),
    (3, cantilever(dimension=3, length=2.453, width=0.05, subsets=2500)),   # 5000 elements
    # slender 10 m x 1 cm, 5000 elements: smallest scaled eigenvalue 6.4e-14 (tolerance 1e-14)
    (2, cantilever(length=10.0, width=0.01, subsets=2500)),
    (3, portal(subsets=500, dimension=3)),                                  # 4000 elements
])
def test_fine_supported_frame_is_not_a_mechanism(dim, p):
    s = _solver(p, dim)
    assert s._asm.n_free > stability._DENSE_CHECK


@pytest.mark.parametrize("dim, fixes, count", [
    (2, [(1, ("ux", "uy"))], "1"), (3, [(1, ("ux", "uy", "uz"))], "3"),
    (3, [(1, ())], "at least 6"),         # free body: 6 motions, all the modes sought
])
def test_sparse_path_agrees_with_the_dense_one(monkeypatch, dim, fixes, count):
    p = _supports(cantilever(dimension=dim, subsets=3), *fixes)
    monkeypatch.setattr(stability, "_DENSE_CHECK", 0)
    with pytest.raises(ValueError, match=rf"mechanism \({count} free motion"):
        _solver(p, dim)


def test_contact_is_accepted():
    from structure_solver.contact.params import ContactParams
    assert _solver(cantilever(contact=ContactParams(spacing=0.01))).params.contact is not None


def test_check_input_runs_the_construction_checks():
    p = _supports(cantilever(), (1, ("rz",)))
    with pytest.raises(ValueError, match="mechanism"):
        AsiGaussSolver.check_input(params=p, dimension=2, gravity=(0.0, -9.81), dt=1e-3)
    AsiGaussSolver.check_input(params=cantilever(), dimension=2, gravity=(0.0, -9.81), dt=1e-3)


def test_check_input_runs_the_eigen_test_once_on_its_own_stiffness(monkeypatch):
    # the base check_input (frame_stiffness) is not run on top of the construction checks
    calls = []
    monkeypatch.setattr(checks, "check_mechanism", lambda m, K: calls.append(K.shape))
    monkeypatch.setattr(stability, "frame_stiffness", lambda m: pytest.fail("second check"))
    AsiGaussSolver.check_input(params=cantilever(), dimension=2, gravity=(0.0, -9.81), dt=1e-3)
    assert calls == [(6, 6)]
