"""ContactModel (surface particles, mass shares, lumping, input checks) and StructureStepper
on supported frames."""
from dataclasses import replace

import numpy as np
import pytest

from structure_solver.asi_gauss.examples import cantilever, portal
from structure_solver.asi_gauss.solver import AsiGaussSolver
from structure_solver.contact.model import ContactModel
from structure_solver.contact.params import ContactParams, PlaneParams
from structure_solver.contact.walls import ContactWalls
from structure_solver.model import build_frame_model
from structure_solver.params import DampingParams
from structure_solver.stepping import ContactBlowUp, StructureStepper


def test_surface_layer_and_mass_shares():
    p = portal(width=0.1, subsets=2)
    m = build_frame_model(p, 2)
    c = ContactModel(ContactParams(spacing=0.02), m, None, dt=1e-4)
    total = float((m.rho * m.A * m.element_lengths()).sum())
    assert c.particles.mass.sum() == pytest.approx(total, rel=1e-12)
    # 2D square 0.1: 5 particles across; a 3 m column has 150 along, so 2*150 + 2*3 surface
    col = c.particles.particles.member == 1
    assert np.count_nonzero(col) == 2 * 150 + 2 * 3
    assert c.particles.radius == 0.01


def test_nodal_loads_carry_the_particle_forces():
    p = cantilever(length=1.0, width=0.1, subsets=3)
    m = build_frame_model(p, 2)
    walls = ContactWalls.planes([[0.0, -0.05]], [[-0.05, 1.0]])     # tilted, cuts the beam
    c = ContactModel(ContactParams(spacing=0.01), m, walls, dt=1e-4)
    x = c.particles.particles.x0
    v = np.tile([0.1, -0.2, 0.0], (c.particles.n, 1))
    res = c.evaluate(x, v, m.nodes)
    assert res.stats.touching > 0
    assert np.allclose(res.nodal[:, :3].sum(axis=0), res.forces.sum(axis=0), rtol=1e-12)
    # moment about the origin, axial components included (full_moment: angular momentum)
    f = res.forces
    mz_particles = np.sum(x[:, 0] * f[:, 1] - x[:, 1] * f[:, 0]) + res.torques[:, 2].sum()
    mz_nodes = np.sum(m.nodes[:, 0] * res.nodal[:, 1] - m.nodes[:, 1] * res.nodal[:, 0]) \
        + res.nodal[:, 5].sum()
    assert mz_nodes == pytest.approx(mz_particles, rel=1e-10)
    assert res.stats.normal_force > 0.0 and res.stats.deepest_member == 1


def test_stiffness_needing_a_smaller_dt_is_refused_with_the_dt_that_works():
    m = build_frame_model(cantilever(), 2)
    ok = ContactModel(ContactParams(spacing=0.01), m, None, dt=1e-4)
    with pytest.raises(ValueError, match=r"structure.contact.stiffness: .* needs structure.dt "
                                         r"<= 5e-05 s \(declared 0.0001 s\)"):
        ContactModel(ContactParams(spacing=0.01, stiffness=16 * ok.stiffness), m, None,
                     dt=1e-4)
    ContactModel(ContactParams(spacing=0.01, stiffness=4 * ok.stiffness), m, None, dt=1e-4)


def test_light_member_and_missing_spacing_are_refused():
    m = build_frame_model(cantilever(rho=5.0), 2)
    with pytest.raises(ValueError, match=r"structure.members\[0\].material: member 1 has "
                                         r"density 5 kg/m\^3; contact needs >= 10"):
        ContactModel(ContactParams(spacing=0.01), m, None, dt=1e-4)
    with pytest.raises(ValueError, match="structure.contact.spacing: required"):
        ContactModel(ContactParams(), build_frame_model(cantilever(), 2), None, dt=1e-4)


def run(p, steps, dt, contact):
    s = AsiGaussSolver(params=p, dimension=2, gravity=(0.0, 0.0), dt=dt)
    model = None if contact is None else ContactModel(contact, s.model, None, dt=dt)
    st = StructureStepper(s, model)
    tip = []
    for k in range(steps):
        st.advance(k * dt, (k + 1) * dt, 1, np.zeros((s.model.n_nodes, 6)))
        tip.append(s.displacements()[1, 1])
    return np.array(tip), st


def test_cantilever_pressed_onto_a_floor_rests_on_it():
    """A tip load that would bend the tip 20 mm down presses it onto a floor 1 mm below the
    beam: the tip stops there, within the allowed overlap (0.3 spacing = 3 mm)."""
    p = cantilever(length=1.0, width=0.1, E=2e9, tip_load=-1000.0, subsets=2,
                   damping=DampingParams(a0=60.0, a1=0.0))
    gap, sp = 1e-3, 0.01
    floor = ContactParams(spacing=sp, planes=(PlaneParams(point=(0.0, -0.05 - gap),
                                                          normal=(0.0, 1.0)),))
    free, _ = run(p, 1500, 2e-4, None)
    assert free[-1] < -0.015                                   # no floor: far below it
    tip, st = run(p, 1500, 2e-4, floor)
    assert -gap - 0.3 * sp < tip[-1] < -gap                   # on the floor
    assert st.last.stats.normal_force > 0.0
    assert np.ptp(tip[-100:]) < 1e-5                          # at rest


def test_stepper_without_contact_is_the_plain_loop():
    p = cantilever(length=1.0, width=0.1, tip_load=-1000.0, subsets=2)
    tip, _ = run(p, 20, 1e-4, None)
    s = AsiGaussSolver(params=p, dimension=2, gravity=(0.0, 0.0), dt=1e-4)
    ref = []
    for k in range(20):
        s.step((k + 1) * 1e-4, np.zeros((s.model.n_nodes, 6)))
        s.commit()
        ref.append(s.displacements()[1, 1])
    assert np.array_equal(tip, ref)


def test_too_soft_contact_stops_the_run_with_the_member_and_reason():
    p = cantilever(length=1.0, width=0.1, E=2e9, tip_load=-1000.0, subsets=2)
    soft = ContactParams(spacing=0.01, stiffness=1.0, planes=(
        PlaneParams(point=(0.0, -0.051), normal=(0.0, 1.0)),))
    with pytest.raises(ContactBlowUp, match=r"member 1 overlaps by .* beyond "
                                            r"structure.contact.max_penetration = 0.3"):
        run(p, 1500, 2e-4, soft)
