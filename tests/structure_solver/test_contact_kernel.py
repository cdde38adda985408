"""Contact kernel (structure_solver.contact): force law, broad phase, walls, restitution."""
import numpy as np
import pytest

from structure_solver.contact.forces import contact_forces
from structure_solver.contact.grid import CellGrid
from structure_solver.contact.law import clipped_restitution, zeta_for_restitution
from structure_solver.contact.walls import ContactWalls

SP = 0.01          # spacing [m]
K = 1.0e4          # stiffness [N/m]


def forces(x, v, member, mass, *, walls=None, joined=None, k=K, e=0.5, mu=0.3, dim=3):
    """Kernel forces on particles x (n, 3) with member rows ``member`` and masses per member."""
    x = np.ascontiguousarray(x, dtype=float)
    n = x.shape[0]
    nm = int(np.max(member)) + 1
    joined = np.eye(nm, dtype=bool) if joined is None else joined
    grid = CellGrid(n, SP)
    grid.fill(x)
    out = [np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, np.int64), np.zeros(n), np.zeros(n)]
    contact_forces(1, x, np.ascontiguousarray(v, dtype=float), grid, dim,
                   np.asarray(member, np.int64), np.zeros(n, np.int64), np.zeros(n, np.uint8),
                   joined,
                   np.asarray(mass, float), k,
                   zeta_for_restitution(e), mu, SP, walls or ContactWalls.empty(), *out)
    return [out[0]] + out[2:]


def test_no_force_beyond_contact_distance_and_equal_opposite():
    for d, touching in ((1.5 * SP, False), (SP * (1 + 1e-9), False), (0.99 * SP, True)):
        x = np.array([[0.0, 0.0, 0.0], [d, 0.0, 0.0]])
        f, count, pen, fn = forces(x, [[0.3, 0.1, 0.0], [-0.2, 0.0, 0.05]], [0, 1], [1.0, 2.0])
        if not touching:
            assert np.all(f == 0.0) and np.all(count == 0)
        else:
            assert np.all(count == 1)
            assert np.array_equal(f[0], -f[1])                 # to the last bit
            assert f[0, 0] < 0.0                               # repulsive
            assert pen[0] == pytest.approx(0.01, rel=1e-9)
    # a pair that separates fast: the dashpot would pull, the clip leaves zero
    x = np.array([[0.0, 0.0, 0.0], [0.999 * SP, 0.0, 0.0]])
    f, *_ = forces(x, [[-5.0, 0, 0], [5.0, 0, 0]], [0, 1], [1.0, 1.0])
    assert np.all(f == 0.0)


def test_random_cloud_matches_brute_force_and_conserves_momentum():
    rng = np.random.default_rng(3)
    x = rng.uniform(0.0, 0.1, (600, 3))
    member = rng.integers(0, 4, 600)
    v = rng.normal(0.0, 1.0, (600, 3))
    joined = np.eye(4, dtype=bool)
    joined[0, 1] = joined[1, 0] = True                        # members 0 and 1 are joined
    f, count, pen, fn = forces(x, v, member, [1.0, 2.0, 3.0, 4.0], joined=joined)
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    touch = (d < SP) & ~joined[member][:, member]
    np.fill_diagonal(touch, False)
    assert np.array_equal(count, touch.sum(axis=1))          # the cell grid misses nothing
    assert touch.sum() > 100
    assert np.abs(f.sum(axis=0)).max() <= 1e-12 * np.abs(f).sum()


def test_particle_on_planes_segments_and_triangles():
    r = 0.5 * SP
    delta = 0.1 * SP
    n = np.array([0.6, 0.8, 0.0])
    walls = ContactWalls.planes([[1.0, 2.0, 0.0]], [3.0 * n])
    x = np.array([[1.0, 2.0, 0.0]]) + (r - delta) * n
    f, count, pen, fn = forces(x, [[0.0, 0.0, 0.0]], [0], [1.0], walls=walls)
    assert np.allclose(f[0], K * delta * n, rtol=1e-12)      # at rest: spring only
    assert pen[0] == pytest.approx(0.1) and count[0] == 1
    x = np.array([[1.0, 2.0, 0.0]]) + (r + 1e-6) * n         # not touching
    assert np.all(forces(x, [[0, 0, 0]], [0], [1.0], walls=walls)[0] == 0.0)
    seg = ContactWalls.polylines([([[0.0, 0.0], [1.0, 0.0]], False)])
    f, *_ = forces([[0.5, r - delta, 0.0]], [[0, 0, 0]], [0], [1.0], walls=seg, dim=2)
    assert np.allclose(f[0], [0.0, K * delta, 0.0])
    f, *_ = forces([[1.0 + 0.6 * (r - delta), -0.8 * (r - delta), 0.0]], [[0, 0, 0]], [0],
                   [1.0], walls=seg, dim=2)                   # past the end: the end point
    assert np.allclose(f[0], K * delta * np.array([0.6, -0.8, 0.0]))
    tri = ContactWalls.polygons([[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]])
    f, *_ = forces([[0.3, 0.7, -(r - delta)]], [[0, 0, 0]], [0], [1.0], walls=tri)
    assert np.allclose(f[0], [0.0, 0.0, -K * delta])


def test_friction_is_coulomb_and_opposes_sliding():
    r = 0.5 * SP
    floor = ContactWalls.planes([[0.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]])
    f, *_ = forces([[0.0, 0.0, 0.5 * r]], [[2.0, -1.0, 0.0]], [0], [1.0], walls=floor, mu=0.4)
    fn = K * 0.5 * r
    assert f[0, 2] == pytest.approx(fn)
    assert np.allclose(f[0, :2], -0.4 * fn * np.array([2.0, -1.0]) / np.sqrt(5.0))


@pytest.mark.parametrize("e", [0.3, 0.5, 0.8, 1.0])
def test_clipped_damping_gives_the_declared_restitution(e):
    assert clipped_restitution(zeta_for_restitution(e)) == pytest.approx(e, abs=1e-9)


def collide(e, omega_dt, s, alpha=-0.05, phase=0.37):
    """Two particles (1 kg, 2 kg) head-on, integrated like the structure step: HHT-alpha
    Newmark kinematics with the force held over the step, evaluated at x + s dt v."""
    m = np.array([1.0, 2.0])
    m_red = m.prod() / m.sum()
    k = K
    dt = omega_dt * np.sqrt(m_red / k)
    beta, gamma = 0.25 * (1 - alpha) ** 2, 0.5 - alpha
    x = np.array([[0.0, 0.0, 0.0], [SP + 0.03 * dt * phase, 0.0, 0.0]])
    v = np.array([[0.02, 0.0, 0.0], [-0.01, 0.0, 0.0]])      # overlap ~ 0.02 spacing
    a = np.zeros((2, 3))
    v_in = v[1, 0] - v[0, 0]
    seen = False
    for _ in range(100000):
        f, count, *_ = forces(x + s * dt * v, v, [0, 1], m, k=k, e=e, mu=0.0)
        seen |= bool(count[0])
        a1 = f / m[:, None]
        x = x + dt * v + dt * dt * ((0.5 - beta) * a + beta * a1)
        v = v + dt * ((1 - gamma) * a + gamma * a1)
        a = a1
        if seen and count[0] == 0 and x[1, 0] - x[0, 0] > SP:
            break
    return -(v[1, 0] - v[0, 0]) / v_in


@pytest.mark.parametrize("e", [0.5, 0.8])
def test_restitution_of_one_pair_collision_within_2_percent(e):
    """At the default stiffness (omega dt = 0.1) with the stepper's prediction
    s = 1 + alpha: within 2 % (measured <= 0.6 %; 17 % with the lagged force)."""
    got = collide(e, 0.1, 0.95)
    assert got == pytest.approx(e, rel=0.02)
    assert abs(collide(e, 0.1, 0.0) - e) > 0.1 * e           # the lagged force gains energy

