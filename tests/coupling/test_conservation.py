"""Conservation of the PMS force transfer (METHOD.md eqs 30-34), without processes.

A horizontal member held at both ends, fully submerged in a still tank: the fluid force on
its particles (eq 30) must equal the buoyancy rho g V (tolerance 1 %, issue 5), and the
element nodal loads (eqs 31-32) must sum to the particle forces exactly.
"""
import tomllib

import numpy as np
import pytest

from coupling.config import parse_scene
from coupling.mapping import assemble_nodal_loads, element_nodal_loads
from fluid_solver.solids import SolidParticles
from fluid_solver.solver import FluidSolver
from structure_solver.member_particles import generate_member_particles
from structure_solver.model import build_frame_model

SCENE = """
[scene]
name = "buoyancy"
dimension = 2
end_time = 0.1
dt = 5e-4
gravity = [0.0, -9.81]
[fluid]
dx = 0.01
[fluid.tank]
lower = [0.0, 0.0]
upper = [0.4, 0.4]
[[fluid.blocks]]
lower = [0.0, 0.0]
upper = [0.4, 0.3]
[structure]
[[structure.materials]]
name = "m"
E = 1e9
rho = 500.0
[[structure.sections]]
name = "s"
shape = "rectangle"
width = 0.06
depth = 1.0
[[structure.nodes]]
id = 1
x = [0.1, 0.15]
[[structure.nodes]]
id = 2
x = [0.3, 0.15]
[[structure.members]]
id = 1
nodes = [1, 2]
section = "s"
material = "m"
[[structure.supports]]
node = 1
fix = ["all"]
[[structure.supports]]
node = 2
fix = ["all"]
"""


@pytest.fixture(scope="module")
def submerged():
    scene = parse_scene(tomllib.loads(SCENE))
    model = build_frame_model(scene.structure, 2)
    mp = generate_member_particles(model, scene.fluid.dx)
    solids = SolidParticles(x0=mp.x0[:, :2], volume0=mp.volume0, element=mp.element,
                            member=mp.member)
    fs = FluidSolver(params=scene.fluid, dimension=2, gravity=scene.scene.gravity, dt=scene.dt,
                     solids=solids)
    for _ in range(60):
        fs.advance()
    return scene, model, mp, fs


def test_fluid_removed_where_the_member_stands(submerged):
    _, _, mp, fs = submerged
    assert fs.n_solid == mp.n and fs.removed_overlapping == mp.n  # same lattice: one for one


def test_buoyancy_on_a_fixed_submerged_member(submerged):
    scene, _, mp, fs = submerged
    f = fs.solid_particle_forces().sum(axis=0)
    buoyancy = scene.fluid.rho0 * 9.81 * mp.volume0.sum()
    assert f[1] == pytest.approx(buoyancy, rel=0.01)
    assert abs(f[0]) < 1e-3 * buoyancy


def test_nodal_loads_sum_to_particle_forces(submerged):
    _, model, mp, fs = submerged
    f = fs.solid_particle_forces()
    loads = element_nodal_loads(f, fs.solid_positions(), mp.element, mp.xi, model.nodes,
                                model.elements, 2)
    nodal = assemble_nodal_loads(loads, model.elements, model.n_nodes)
    assert np.allclose(nodal[:, :2].sum(axis=0), f.sum(axis=0), rtol=1e-12, atol=1e-9)


def test_solid_forces_handed_on_before_the_step_ends(submerged):
    """The coupled fluid publishes the loads from inside ``advance`` (before the shifting and
    the checks, so that the structure's step overlaps them): the forces it is handed must be
    those the finished step reports, once per step, at the step's end time, and the solid
    particles must not move after it."""
    _, _, _, fs = submerged
    seen = []

    def hook(t_end):
        seen.append((t_end, fs.solid_particle_forces(), fs.solid_positions()))

    for _ in range(3):
        fs.advance(on_solid_forces=hook)
        t_end, f, xs = seen[-1]
        assert t_end == fs.time
        np.testing.assert_array_equal(f, fs.solid_particle_forces())
        np.testing.assert_array_equal(xs, fs.solid_positions())
    assert len(seen) == 3


class _StubTransport:
    """The transport calls the adapters make, recorded (no zenoh)."""

    class keys:
        loads, motion = "loads", "motion"

    def __init__(self):
        self.sent = []
        self.solver = None

    def publisher(self, key):
        return key

    def subscriber(self, key):
        return key

    def wait_matching(self, pub, timeout):
        pass

    def publish(self, pub, msg):
        index = self.solver.step_index if self.solver is not None else None
        self.sent.append((pub, msg, index))


@pytest.mark.parametrize("core_left", [True, False])
def test_fluid_adapter_publishes_the_loads_from_inside_the_step(core_left, monkeypatch):
    """PMS step 5 leaves before the fluid step ends (the structure's step 6 overlaps the
    shifting and checks) when the fluid leaves the structure a core, else after it; once,
    with the loads of the finished step's forces either way."""
    from coupling.adapters.fluid import FluidAdapter
    from coupling.adapters.structure import StructureAdapter
    monkeypatch.setattr(FluidAdapter, "_core_left", staticmethod(lambda: core_left))
    scene = parse_scene(tomllib.loads(SCENE))
    tr = _StubTransport()
    static = StructureAdapter(scene, tr).meta()["static"]
    fa = FluidAdapter(scene, tr)
    fa.setup(static)
    tr.solver = fa.solver
    out = fa.phase("fluid_1_5", 1, scene.dt, [])
    assert len(tr.sent) == 1
    key, msg, index = tr.sent[0]
    assert key == "loads" and msg.type == "loads" and msg.step == 1
    assert index == (0 if core_left else 1)    # 0: sent while step 1 was running
    assert fa.solver.step_index == 1
    f = fa.solver.solid_particle_forces()
    want = element_nodal_loads(f, fa.solver.solid_positions(), fa.element, fa.xi, fa.nodes,
                               fa.elements, 2)
    np.testing.assert_array_equal(msg.body["element_loads"], want)
    assert out["report"]["force_sum"] == f.sum(axis=0).tolist()
    assert out["report"]["ppe_iterations"] >= 1
    assert out["timing"]["exchange"] >= 0.0 and out["timing"]["fluid_step"] > 0.0
