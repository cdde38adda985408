"""``BeamSolver.model``: the frame model a solver runs, which the structure process moves the
member particles on (it no longer builds a second one)."""
import numpy as np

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
