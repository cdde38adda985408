"""``BeamSolver.model``: the frame model a solver runs, which the structure process moves the
member particles on (it no longer builds a second one)."""
import numpy as np
import pytest

from structure_solver.asi_gauss.examples import cantilever
from structure_solver.interface import BeamSolver, StepReport, solver_class
from structure_solver.model import build_frame_model


class _NoModel(BeamSolver):
    """A solver that never sets ``model`` (the contract's methods only)."""
    name = "no_model"

    def step(self, t_next, external):
        return StepReport(iterations=0, residual=0.0)

    def displacements(self):
        return np.zeros((0, 6))

    velocities = displacements

    def element_axial_strain(self):
        return np.zeros(0)

    def element_frames(self):
        return np.zeros((0, 3, 3))

    def commit(self):
        pass

    revert = reset = commit


def test_a_solver_that_sets_no_model_gets_the_frame_model_built_once():
    p = cantilever(subsets=2, dimension=3)
    s = _NoModel(params=p, dimension=3, gravity=(0.0, 0.0, -9.81), dt=1e-3)
    ref = build_frame_model(p, 3)
    assert s.model is s.model                                  # built on first use, kept
    np.testing.assert_array_equal(s.model.nodes, ref.nodes)
    np.testing.assert_array_equal(s.model.elements, ref.elements)


def test_asi_gauss_exposes_the_model_it_runs():
    p = cantilever(subsets=2)
    s = solver_class("asi_gauss")(params=p, dimension=2, gravity=(0.0, -9.81), dt=1e-3)
    assert s.model.n_nodes == s.nodes.shape[0] == 5
    assert s.model.nodes is s.nodes and s.model.elements is s.elements


def test_element_broken_defaults_to_none_and_asi_gauss_reports_its_fractures():
    p = cantilever(subsets=2, dimension=3)
    s = _NoModel(params=p, dimension=3, gravity=(0.0, 0.0, -9.81), dt=1e-3)
    b = s.element_broken()
    assert b.dtype == bool and b.shape == (4,) and not b.any()
    # a tip load whose support moment strains the extreme fibre beyond fracture_strain
    p = cantilever(length=1.0, width=0.1, subsets=1, tip_load=2.0e4, fracture=True,
                   fracture_strain=1e-4)
    a = solver_class("asi_gauss")(params=p, dimension=2, gravity=(0.0, 0.0), dt=1e-3)
    assert a.element_broken().tolist() == [False, False]
    a.static(1.0, steps=10)
    assert a.element_broken().tolist() == [True, False]
    assert a.element_broken().tolist() == a.state_fields()["fractured"].astype(bool).tolist()


def _steps(s, k0, n, force):
    ext = np.zeros((s.nodes.shape[0], 6))
    ext[s.model.node_row(2), 1] = force
    for k in range(k0, k0 + n):
        s.step((k + 1) * 1e-3, ext)
        s.commit()


def test_asi_gauss_state_round_trip_repeats_the_steps_bit_for_bit(tmp_path):
    """state() -> checkpoint file -> load_state() on a fresh solver: the next steps are those
    of the solver that went on (np.array_equal), hinges and plastic strains included (a tip
    load past the fully plastic moment, with plasticity on)."""
    from coupling.checkpoint import load_state, save_state

    p = cantilever(subsets=2, yield_stress=2.5e8, plasticity=True)
    make = solver_class("asi_gauss")
    a = make(params=p, dimension=2, gravity=(0.0, -9.81), dt=1e-3)
    _steps(a, 0, 20, 1.0e5)
    save_state(str(tmp_path / "s.npz"), a.state())
    b = make(params=p, dimension=2, gravity=(0.0, -9.81), dt=1e-3)
    b.load_state(load_state(str(tmp_path / "s.npz")))
    _steps(a, 20, 20, 1.0e5)
    _steps(b, 20, 20, 1.0e5)
    assert np.any(a.state()["hinge"] != 0)                   # the state carried a hinge
    for k, v in a.state().items():
        assert np.array_equal(v, b.state()[k]), k
    assert np.array_equal(a.displacements(), b.displacements())


def test_a_solver_without_state_methods_says_so():
    assert solver_class("asi_gauss").supports_state()
    assert not _NoModel.supports_state()
    s = _NoModel(params=cantilever(subsets=2), dimension=2, gravity=(0.0, -9.81), dt=1e-3)
    with pytest.raises(NotImplementedError, match="does not implement state"):
        s.state()
