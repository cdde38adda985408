"""Free bodies (``[[structure.bodies]]``): scene checks, the mechanism check around them, the
initial rigid-body velocity field and large rigid motion of the ASI-Gauss solver.

Bodies are steel (E 2e11 Pa, rho 7800 kg/m^3), 5 cm square members."""
from __future__ import annotations

import numpy as np
import pytest

from coupling.config import parse_scene
from coupling.schema import ConfigError
from structure_solver.asi_gauss.solver import AsiGaussSolver
from structure_solver.bodies import body_centres_of_mass, initial_body_velocities
from structure_solver.interface import BeamSolver
from structure_solver.member_particles import MemberKinematics, generate_member_particles
from structure_solver.model import build_frame_model
from structure_solver.params import (BodyParams, MaterialParams, MemberParams, NodeParams,
                                     SectionParams, StructureParams, SupportParams)
from structure_solver.stability import check_mechanism

MECHANISM = r"structure\.supports: the frame is a mechanism"

# ------------------------------------------------------------------ scenes as TOML text
HEAD = """
[scene]
name = "bodies"
dimension = 2
end_time = 0.01
dt = 0.001
gravity = [0.0, -9.81]

[structure]
[[structure.materials]]
name = "steel"
E = 2.0e11
rho = 7800.0

[[structure.sections]]
name = "sq"
shape = "square"
width = 0.05
"""


def _nodes(*xy):
    return "".join(f"\n[[structure.nodes]]\nid = {i}\nx = [{x}, {y}]\n" for i, x, y in xy)


def _members(*pairs):
    return "".join(f"\n[[structure.members]]\nid = {i}\nnodes = [{a}, {b}]\nsection = \"sq\"\n"
                   f"material = \"steel\"\n" for i, a, b in pairs)


def _body(name, members, extra=""):
    return f"\n[[structure.bodies]]\nname = \"{name}\"\nmembers = {list(members)}\n{extra}"


def _support(node):
    return f"\n[[structure.supports]]\nnode = {node}\nfix = [\"all\"]\n"


# a fixed column 1-2 (member 1) and a free L-shaped body 3-4-5 (members 2, 3)
FRAME = (_nodes((1, 0.0, 0.0), (2, 0.0, 1.0), (3, 1.0, 0.0), (4, 1.5, 0.0), (5, 1.5, 0.4))
         + _members((1, 1, 2), (2, 3, 4), (3, 4, 5)))


def _parse(text):
    import tomllib
    return parse_scene(tomllib.loads(HEAD + text))


def test_a_scene_of_free_bodies_only_loads():
    scene = _parse(FRAME + _body("column", [1]) + _body(
        "debris", [2, 3], "initial_velocity = [1.0, 0.0]\ninitial_angular_velocity = [2.0]\n"))
    s = scene.structure
    assert [b.name for b in s.bodies] == ["column", "debris"] and not s.supports
    assert s.bodies[1].initial_velocity == (1.0, 0.0)
    assert s.bodies[1].initial_angular_velocity == (2.0,)


def test_a_supported_frame_next_to_a_free_body_loads():
    scene = _parse(FRAME + _support(1) + _body("debris", [2, 3]))
    assert scene.structure.bodies[0].members == (2, 3)


@pytest.mark.parametrize("text, message", [
    (FRAME + _body("debris", [2, 3]),
     r"structure\.supports: the frame has no supports \(a mechanism\)"),
    (FRAME + _support(1) + _body("debris", [2, 7]),
     r"structure\.bodies\[0\]\.members: member 7 does not exist"),
    (FRAME + _support(1) + _body("a", [2]) + _body("b", [3, 2]),
     r"structure\.bodies\[1\]\.members: member 2 is already in body 'a'"),
    (FRAME + _support(1) + _body("a", [2, 3, 2]),
     r"structure\.bodies\[0\]\.members: member\(s\) \[2\] listed twice in body 'a'"),
    (FRAME + _support(1) + _body("debris", [2, 3]) + _body("debris", [1]),
     r"structure\.bodies\[1\]\.name: 'debris' is already defined by bodies\[0\]"),
    (FRAME + _support(1) + _body("debris", [2]),
     r"structure\.bodies\[0\]\.members: member 2 is joined at node 4 to member 3, which is "
     r"not in body 'debris'"),
    (FRAME + _support(1) + _support(5) + _body("debris", [2, 3]),
     r"structure\.bodies\[0\]\.members: node 5 of member 3 has a support, but body 'debris' "
     r"is free"),
    (FRAME + _support(1) + _body("debris", [2, 3], "initial_angular_velocity = [0, 0, 1.0]\n"),
     r"structure\.bodies\[0\]\.initial_angular_velocity: expected 1 component\(s\) in a 2D "
     r"scene"),
    (FRAME + _support(1) + _body("debris", [2, 3], "initial_velocity = [1.0, 0.0, 0.0]\n"),
     r"structure\.bodies\[0\]\.initial_velocity: expected 2 components, got 3"),
    (FRAME + _support(1) + _body("debris", []),
     r"structure\.bodies\[0\]\.members: a body needs at least one member"),
])
def test_bad_bodies_are_refused_naming_the_key(text, message):
    with pytest.raises(ConfigError, match=message):
        _parse(text)


def test_an_accidental_mechanism_next_to_a_free_body_keeps_todays_message():
    # the column 1-2 only pinned (ux, uy): it topples; the free body beside it is allowed
    pinned = "\n[[structure.supports]]\nnode = 1\nfix = [\"ux\", \"uy\"]\n"
    with pytest.raises(ConfigError, match=MECHANISM + r".*node 1 rz"):
        _parse(FRAME + pinned + _body("debris", [2, 3]))
    # and without the body declared, the loose L is refused with the same message
    with pytest.raises(ConfigError, match=MECHANISM):
        _parse(FRAME + _support(1))


# ------------------------------------------------------------------ params in Python
STEEL = MaterialParams(name="steel", E=2.0e11, rho=7800.0)
SQ = SectionParams(name="sq", shape="square", width=0.05)


def _params(nodes, members, *, bodies=(), supports=(), alpha=0.0, subsets=1):
    return StructureParams(
        hht_alpha=alpha, materials=(STEEL,), sections=(SQ,),
        nodes=tuple(NodeParams(id=i, x=tuple(x)) for i, x in nodes),
        members=tuple(MemberParams(id=i, nodes=(a, b), section="sq", material="steel",
                                   subsets=subsets) for i, a, b in members),
        bodies=bodies, supports=supports)


# a 3-member frame (an open box 0.6 x 0.4), free
BOX_2D = dict(nodes=[(1, (0.0, 0.0)), (2, (0.6, 0.0)), (3, (0.6, 0.4)), (4, (0.0, 0.4))],
              members=[(1, 1, 2), (2, 2, 3), (3, 3, 4)])


def test_the_model_groups_nodes_and_elements_by_body():
    p = _params([(1, (0, 0)), (2, (0, 1)), (3, (1, 0)), (4, (1.5, 0)), (5, (1.5, 0.4))],
                [(1, 1, 2), (2, 3, 4), (3, 4, 5)], bodies=(BodyParams(name="d", members=(2, 3)),),
                supports=(SupportParams(node=1, fix=("all",)),), subsets=2)
    m = build_frame_model(p, 2)
    assert m.body_names == ("d",)
    assert np.array_equal(m.element_body, np.repeat([-1, 0, 0], 4))
    assert np.array_equal(m.node_body[:5], [-1, -1, 0, 0, 0])
    assert np.all(m.node_body[m.elements[m.element_member == 1]] == -1)
    assert np.all(m.node_body[m.elements[m.element_member != 1]] == 0)
    check_mechanism(m)                  # the body's three rigid motions are intended
    AsiGaussSolver(params=p, dimension=2, gravity=(0.0, 0.0), dt=1e-3)      # check_model too


def test_an_accidental_mechanism_is_refused_by_both_checks_next_to_a_body():
    # pinned column: today's message from the shared check and from ASI-Gauss's own stiffness
    p = _params([(1, (0, 0)), (2, (0, 1)), (3, (1, 0)), (4, (1.5, 0))], [(1, 1, 2), (2, 3, 4)],
                bodies=(BodyParams(name="d", members=(2,)),),
                supports=(SupportParams(node=1, fix=("ux", "uy")),))
    with pytest.raises(ValueError, match=MECHANISM + r".*node 1 rz"):
        check_mechanism(build_frame_model(p, 2))
    with pytest.raises(ValueError, match=MECHANISM + r".*node 1 rz"):
        AsiGaussSolver(params=p, dimension=2, gravity=(0.0, 0.0), dt=1e-3)


def test_solvers_without_free_bodies_refuse_them():
    p = _params(BOX_2D["nodes"], BOX_2D["members"], bodies=(BodyParams(name="d",
                                                                       members=(1, 2, 3)),))

    class Plain(BeamSolver):                      # the contract's default check_input
        name = "plain"
        step = displacements = velocities = element_axial_strain = element_frames = None
        commit = revert = reset = None

    with pytest.raises(ValueError, match=r"structure\.bodies: free bodies are not supported "
                                         r"by the 'plain' solver; use solver = 'asi_gauss'"):
        Plain.check_input(params=p, dimension=2, gravity=(0.0, 0.0), dt=1e-3)
    from structure_solver.opensees.solver import OpenSeesSolver
    with pytest.raises(ValueError, match=r"structure\.bodies: free bodies are not supported "
                                         r"by the 'opensees' solver"):
        OpenSeesSolver.check_input(params=p, dimension=2, gravity=(0.0, 0.0), dt=1e-3)


@pytest.mark.parametrize("dimension", [2, 3])
def test_initial_velocities_are_a_rigid_motion_about_the_centre_of_mass(dimension):
    v0 = (0.3, -0.2, 0.5)[:dimension]
    w = (1.5,) if dimension == 2 else (0.4, -0.7, 1.1)
    nodes = [(i, x + (0.0,) * (dimension - 2)) for i, x in BOX_2D["nodes"]]
    p = _params(nodes, BOX_2D["members"], subsets=2, bodies=(BodyParams(
        name="d", members=(1, 2, 3), initial_velocity=v0, initial_angular_velocity=w),))
    m = build_frame_model(p, dimension)
    v = initial_body_velocities(p, m)
    # uniform members: the lumped centre is the length-weighted mean of the member midpoints
    mid = np.array([[0.3, 0.0, 0.0], [0.6, 0.2, 0.0], [0.3, 0.4, 0.0]])
    lengths = np.array([0.6, 0.4, 0.6])
    cm = lengths @ mid / lengths.sum()
    assert body_centres_of_mass(m)[0] == pytest.approx(cm, abs=1e-12)
    w3 = np.array([0.0, 0.0, w[0]]) if dimension == 2 else np.array(w)
    v03 = np.r_[v0, np.zeros(3 - dimension)]
    assert np.allclose(v[:, :3], v03 + np.cross(w3, m.nodes - cm), rtol=0, atol=1e-14)
    assert np.allclose(v[:, 3:], w3, rtol=0, atol=0)
    # the solver starts there (2D: the out-of-plane DOFs are fixed and the velocity has none)
    s = AsiGaussSolver(params=p, dimension=dimension, gravity=(0.0,) * dimension, dt=1e-3)
    assert np.allclose(s.velocities(), v, rtol=0, atol=1e-14)
    s.step(1e-3, np.zeros((m.n_nodes, 6)))
    s.reset()
    assert np.allclose(s.velocities(), v, rtol=0, atol=1e-14)


# ------------------------------------------------------------------ large rigid motion
def _pair_distances(x):
    return np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)


def _run_rigid(p, dimension, *, dt, n_steps):
    """Run ``n_steps`` in zero gravity moving the member particles each step; returns the
    largest |axial strain|, the kinetic energy at the start and its largest relative change,
    the largest relative change of the particles' pairwise distances, and the solver."""
    s = AsiGaussSolver(params=p, dimension=dimension, gravity=(0.0,) * dimension, dt=dt)
    particles = generate_member_particles(s.model, 0.025)
    kin = MemberKinematics(particles=particles, model=s.model)
    d0 = _pair_distances(particles.x0)
    off = d0 > 1e-3                      # pairs apart (members overlap at their joints)
    k0 = s.energy()[0]
    ext = np.zeros((s.model.n_nodes, 6))
    strain = energy = rigid = 0.0
    for k in range(n_steps):
        s.step((k + 1) * dt, ext)
        s.commit()
        strain = max(strain, float(np.abs(s.element_axial_strain()).max()))
        energy = max(energy, abs(s.energy()[0] / k0 - 1.0))
        kin.update(s.displacements(), s.velocities())
        if k % 50 == 49 or k == n_steps - 1:
            d = _pair_distances(kin.positions())
            rigid = max(rigid, float(np.abs(d[off] / d0[off] - 1.0).max()))
    return strain, k0, energy, rigid, s, kin


def _angular_momentum(s):
    """Sum of x_i x p_i + (rotational momenta) with p = M v (the solver's mass matrix)."""
    f = s.free_dofs
    p = np.zeros(6 * s.model.n_nodes)
    p[f] = s.mass_matrix() @ s.velocities().reshape(-1)[f]
    p = p.reshape(-1, 6)
    x = s.model.nodes + s.displacements()[:, :3]
    return np.cross(x, p[:, :3]).sum(axis=0) + p[:, 3:].sum(axis=0)


def _check_drift(s, v0, t):
    """The centre of mass moved v0 t (zero gravity) to 1e-6 relative."""
    m = s.model
    x = m.nodes + s.displacements()[:, :3]
    moved = body_centres_of_mass(m, x)[0] - body_centres_of_mass(m)[0]
    assert np.linalg.norm(moved[:v0.size] - v0 * t) < 1e-6 * np.linalg.norm(v0 * t)
    return x, moved


def _spin(dimension, omega):
    """2D: about z; 3D: about the tilted axis (1, 2, 3)/sqrt(14)."""
    if dimension == 2:
        return (omega,)
    axis = np.array([1.0, 2.0, 3.0])
    return tuple(omega * axis / np.linalg.norm(axis))


#: a beam of three subsets (0.6 x 0.2 (x 0.1) m) spinning at 0.1 rad/s, stepped at
#: omega dt = 2e-3 with HHT alpha = 0 (no numerical damping).  A straight beam's centrifugal
#: load is axial: strain rho omega^2 L^2 / (8 E) = 2e-11, below the bounds, so any strain or
#: particle distortion above them is a kinematic error.  (Frames bend under it: see below.
#: With alpha = 0 the trapezoidal rule grows the axial and bending vibration exponentially
#: from about omega dt = 5e-3 here; alpha < 0 damps it.)
BEAM_OMEGA, BEAM_DT, TURNS = 0.1, 0.02, 2


@pytest.mark.parametrize("dimension", [2, 3])
def test_a_free_beam_turns_and_drifts_rigidly_and_keeps_its_energy(dimension):
    n = int(round(TURNS * 2 * np.pi / BEAM_OMEGA / BEAM_DT))
    v0 = np.array([0.12, -0.05, 0.03])[:dimension]        # 15 m, 6 m, 4 m over the turns
    end = (0.6, 0.2, 0.1)[:dimension]
    p = _params([(1, (0.0,) * dimension), (2, end)], [(1, 1, 2)], subsets=3, alpha=0.0,
                bodies=(BodyParams(name="log", members=(1,), initial_velocity=tuple(v0),
                                   initial_angular_velocity=_spin(dimension, BEAM_OMEGA)),))
    s0 = AsiGaussSolver(params=p, dimension=dimension, gravity=(0.0,) * dimension, dt=BEAM_DT)
    h0 = _angular_momentum(s0)
    strain, k0, energy, rigid, s, kin = _run_rigid(p, dimension, dt=BEAM_DT, n_steps=n)
    assert strain < 1e-9
    assert energy < 1e-6
    assert rigid < 1e-9
    t = n * BEAM_DT
    x, moved = _check_drift(s, v0, t)
    assert np.linalg.norm(_angular_momentum(s) - h0) < 1e-6 * np.linalg.norm(h0)
    if dimension == 2:
        # turned about the centre of mass by omega t less the trapezoidal rule's phase lag,
        # (omega dt)^2 / 12 per radian (4e-6 rad here): every node where the rigid motion
        # puts it, to 1e-8 m
        cm0 = body_centres_of_mass(s.model)[0]
        angle = BEAM_OMEGA * t * (1.0 - (BEAM_OMEGA * BEAM_DT) ** 2 / 12.0)
        c, sn = np.cos(angle), np.sin(angle)
        rot = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
        expect = cm0 + moved + (s.model.nodes - cm0) @ rot.T
        assert np.abs(x - expect).max() < 1e-8


#: frames bend under their centrifugal load, theta ~ rho A omega^2 r L^3 / (6 E I) = 1.4e-8
#: rad at 0.1 rad/s for the 0.6 m arms; at 0.005 rad/s it is 3e-11.  Stepped at
#: omega dt = 5e-3 with the default HHT alpha (-0.05), which damps the stiff elastic modes.
FRAME_OMEGA, FRAME_DT = 0.005, 1.0
FRAMES = {2: BOX_2D,      # an open box 0.6 x 0.4 of three members
          3: dict(nodes=[(1, (0.0, 0.0, 0.0)), (2, (0.5, 0.0, 0.0)), (3, (0.0, 0.4, 0.0)),
                         (4, (0.0, 0.0, 0.3))],
                  members=[(1, 1, 2), (2, 1, 3), (3, 1, 4)])}   # a corner of three arms


@pytest.mark.parametrize("dimension", [2, 3])
def test_a_free_frame_turns_and_drifts_rigidly(dimension):
    n = int(round(TURNS * 2 * np.pi / FRAME_OMEGA / FRAME_DT))
    v0 = np.array([0.006, -0.0025, 0.0015])[:dimension]   # 15 m, 6 m, 4 m
    frame = FRAMES[dimension]
    p = _params(frame["nodes"], frame["members"], subsets=1, alpha=-0.05,
                bodies=(BodyParams(name="debris", members=(1, 2, 3), initial_velocity=tuple(v0),
                                   initial_angular_velocity=_spin(dimension, FRAME_OMEGA)),))
    strain, k0, energy, rigid, s, kin = _run_rigid(p, dimension, dt=FRAME_DT, n_steps=n)
    assert strain < 1e-9
    assert energy < 1e-6
    assert rigid < 1e-9
    _check_drift(s, v0, n * FRAME_DT)


@pytest.mark.parametrize("dimension", [2, 3])
def test_a_free_body_falls_with_g(dimension):
    # HHT (default alpha) integrates a constant acceleration exactly; the body stays unloaded
    g = np.zeros(dimension)
    g[-1] = -9.81
    frame = FRAMES[dimension]
    p = _params(frame["nodes"], frame["members"], subsets=2, alpha=-0.05,
                bodies=(BodyParams(name="debris", members=(1, 2, 3)),))
    dt, n = 1e-3, 500
    s = AsiGaussSolver(params=p, dimension=dimension, gravity=tuple(g), dt=dt)
    ext = np.zeros((s.model.n_nodes, 6))
    for k in range(n):
        s.step((k + 1) * dt, ext)
        s.commit()
    t = n * dt
    m = s.model
    moved = body_centres_of_mass(m, m.nodes + s.displacements()[:, :3])[0] \
        - body_centres_of_mass(m)[0]
    fall = 0.5 * g * t * t
    assert np.linalg.norm(moved[:dimension] - fall) < 1e-6 * np.linalg.norm(fall)
    assert s.velocities()[:, dimension - 1] == pytest.approx(g[-1] * t, rel=1e-9)
    assert np.abs(s.element_axial_strain()).max() < 1e-12
