"""Free bodies in contact (structure only, 2D, asi_gauss through StructureStepper): a drop on
the floor, a block sliding to rest, two bodies head-on in air."""
import numpy as np
import pytest

from structure_solver import params as sp
from structure_solver.asi_gauss.solver import AsiGaussSolver
from structure_solver.contact.model import ContactModel
from structure_solver.contact.params import ContactParams, PlaneParams
from structure_solver.stepping import StructureStepper

pytestmark = pytest.mark.skipif(not hasattr(sp, "BodyParams"),
                                reason="free bodies ([[structure.bodies]]) not merged yet")

G = 9.81
SPACING = 0.01
FLOOR = (PlaneParams(point=(0.0, 0.0), normal=(0.0, 1.0)),)


def blocks(specs, contact):
    """Free 2D blocks: specs of (x_left, y_bottom, length, depth, rho, v0); each one member
    of 2 elements along x, section depth (in plane) x 1 m."""
    nodes, members, sections, materials, bodies = [], [], [], [], []
    for k, (x0, y0, length, depth, rho, v0) in enumerate(specs):
        yc = y0 + 0.5 * depth
        nodes += [sp.NodeParams(id=2 * k + 1, x=(x0, yc)),
                  sp.NodeParams(id=2 * k + 2, x=(x0 + length, yc))]
        sections.append(sp.SectionParams(name=f"s{k}", shape="rectangle", width=depth,
                                         depth=1.0))
        materials.append(sp.MaterialParams(name=f"m{k}", E=1e9, rho=rho))
        members.append(sp.MemberParams(id=k + 1, nodes=(2 * k + 1, 2 * k + 2),
                                       section=f"s{k}", material=f"m{k}"))
        bodies.append(sp.BodyParams(name=f"b{k}", members=(k + 1,), initial_velocity=v0))
    return sp.StructureParams(materials=tuple(materials), sections=tuple(sections),
                              nodes=tuple(nodes), members=tuple(members), bodies=tuple(bodies),
                              contact=contact)


class Run:
    def __init__(self, p, dt, gravity):
        self.solver = AsiGaussSolver(params=p, dimension=2, gravity=gravity, dt=dt)
        self.contact = ContactModel(p.contact, self.solver.model, None, dt=dt)
        self.stepper = StructureStepper(self.solver, self.contact)
        self.dt, self.t = dt, 0.0
        self.zero = np.zeros((self.solver.model.n_nodes, 6))

    def step(self):
        self.stepper.advance(self.t, self.t + self.dt, 1, self.zero)
        self.t += self.dt
        return self.stepper.last

    def centre(self, body=0):
        x = self.solver.model.nodes + self.solver.displacements()[:, :3]
        return x[2 * body:2 * body + 2].mean(axis=0)

    def velocity(self, body=0):
        return self.solver.velocities()[2 * body:2 * body + 2, :3].mean(axis=0)


def test_drop_rebounds_with_the_restitution_and_comes_to_rest():
    """Drop 0.05 m: rebound height e^2 h0 within 5 %, overlap below max_penetration (0.3),
    then at rest: drift below 1e-3 of the block size over 10^4 steps."""
    e, h0, dt = 0.5, 0.05, 5e-5
    p = blocks([(0.0, h0, 0.2, 0.1, 600.0, (0.0, 0.0))],
               ContactParams(spacing=SPACING, restitution=e, planes=FLOOR))
    run = Run(p, dt, (0.0, -G))
    y0 = run.centre()[1]
    pen, apex, touched = 0.0, -np.inf, False
    while True:
        res = run.step()
        pen = max(pen, res.stats.max_penetration)
        touched |= res.stats.touching > 0
        if touched and res.stats.touching == 0:
            apex = max(apex, run.centre()[1])                  # in flight after the bounce
            if run.velocity()[1] < 0.0:
                break                                          # past the first apex
    h1 = apex - (y0 - h0)                                      # above the resting centre
    print(f"rebound h1/(e^2 h0) = {h1 / (e * e * h0):.4f}, max overlap {pen:.3f} spacing")
    assert h1 == pytest.approx(e * e * h0, rel=0.05)
    assert pen < 0.3
    for _ in range(int(0.5 / dt)):                             # bounces die out
        run.step()
    start = run.centre().copy()
    for _ in range(10_000):
        res = run.step()
    drift = np.linalg.norm(run.centre() - start)
    print(f"drift over 10^4 steps: {drift:.3g} m, overlap {res.stats.max_penetration:.3g}")
    assert drift < 1e-3 * 0.2
    assert res.stats.max_penetration < 0.3


def test_block_sliding_stops_at_v2_over_2_mu_g():
    v, mu, dt = 1.0, 0.3, 2e-4
    p = blocks([(0.0, 0.0, 0.2, 0.1, 600.0, (v, 0.0))],
               ContactParams(spacing=SPACING, friction=mu, planes=FLOOR))
    run = Run(p, dt, (0.0, -G))
    x0 = run.centre()[0]
    for _ in range(int(2.0 * v / (mu * G) / dt)):
        run.step()
        if abs(run.velocity()[0]) < 1e-4 and run.t > 0.5 * v / (mu * G):
            break
    d = run.centre()[0] - x0
    print(f"stopping distance {d:.5f} m against {v * v / (2 * mu * G):.5f} m")
    assert d == pytest.approx(v * v / (2 * mu * G), rel=0.03)


def angular_momentum(run):
    """p (3,) and L_z about the origin from the solver's mass matrix (lumped: m v, J omega)."""
    s = run.solver
    v = s.velocities().reshape(-1)
    mv = np.zeros_like(v)
    mv[s._free] = s._M @ v[s._free]
    mv = mv.reshape(-1, 6)
    x = s.model.nodes + s.displacements()[:, :3]
    return mv[:, :3].sum(axis=0), float(np.sum(x[:, 0] * mv[:, 1] - x[:, 1] * mv[:, 0])
                                        + mv[:, 5].sum())


def test_two_bodies_head_on_conserve_momentum_and_do_not_interpenetrate():
    """Off-centre impact (0.04 m offset) in air: linear momentum within 0.5 %, angular
    momentum within 1 %, overlap below max_penetration."""
    dt = 1e-4
    p = blocks([(0.0, 0.0, 0.2, 0.1, 600.0, (0.6, 0.0)),
                (0.25, 0.04, 0.2, 0.1, 900.0, (-0.3, 0.0))],
               ContactParams(spacing=SPACING, restitution=0.7, friction=0.3))
    run = Run(p, dt, (0.0, 0.0))
    p0, l0 = angular_momentum(run)
    pen, touched = 0.0, False
    for _ in range(2000):
        res = run.step()
        pen = max(pen, res.stats.max_penetration)
        touched |= res.stats.touching > 0
        if touched and res.stats.touching == 0:
            break
    assert touched
    p1, l1 = angular_momentum(run)
    print(f"p {p0} -> {p1}, L {l0:.6g} -> {l1:.6g}, overlap {pen:.3f}")
    scale = np.abs(p0).max() + 1e-300
    assert np.abs(p1 - p0).max() < 0.005 * scale
    assert abs(l1 - l0) < 0.01 * abs(l0)
    assert pen < 0.3
    assert run.velocity(1)[0] > run.velocity(0)[0]             # they separate
