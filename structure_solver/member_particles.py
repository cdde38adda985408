"""Solid particles that represent the members in the fluid (METHOD.md eqs 26-29).

Generation: each member is filled with a lattice of spacing ``dx`` aligned with its local
axes: ``n_x = floor(L/dx + 1/2)`` particles along the axis, ``n_y`` likewise from
``width_y`` along local y and, in 3D, ``n_z`` from ``width_z``, centred on the member (the box
``L x width_y x width_z`` of the section envelope; hollow, I and circular sections are filled
as their bounding box).  Volumes are ``dx^3`` (3D) or ``dx^2`` (2D), so the total volume equals
the member's box volume up to the lattice quantisation (half a spacing per side).  In 2D the
solid is ``L x width_y`` in the x-y plane (width_y is the in-plane depth).

A particle belongs to the element whose axial span holds its axial coordinate ``s``
(``s = L`` goes to the last element); ``xi = 2 (s - s_e)/L_e - 1`` in [-1, 1] and ``r_i`` is the
offset from the axis point at ``s`` (perpendicular to the axis).  The element set G and the
per-section subsets never change (eq 26).

Motion (``MemberKinematics``): per structure step, with nodal increments ``du, dtheta`` since
the previous call interpolated by N1, N2 (eqs 24-25),

    du_i = du(xi) + (R(dtheta(xi)) - I) r_i,     r_i <- R r_i,     x_i <- x_i + du_i   (28-29)

with ``R`` the exact (Rodrigues) rotation of the incremental rotation vector; for small
increments ``R ~ P`` of eq 27, and a rigid rotation stays rigid at any angle.  Velocities
``v_i = v(xi) + omega(xi) x r_i``.  2D scenes keep three components; callers slice ``[:, :2]``.

A fractured element (``update(..., broken=)``) no longer interpolates: each of its particles
moves rigidly with the end node on its side (``xi < 0``: node A, else B), so the parts
separate at the fracture and keep their own particles (METHOD.md section 2, fracture).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from .model import FrameModel
from .rotations import incremental_rotation, rotate_vector
from .variants import parallel_and_serial


@dataclass(frozen=True)
class MemberParticles:
    """Reference state of the member particles (global components, 3 per vector)."""
    x0: np.ndarray          # (n, 3) reference positions
    volume0: np.ndarray     # (n,) dx^3 in 3D, dx^2 in 2D
    element: np.ndarray     # (n,) element row
    member: np.ndarray      # (n,) member id
    xi: np.ndarray          # (n,) in [-1, 1] within the element
    offset0: np.ndarray     # (n, 3) r_i: section centre on the axis -> particle

    @property
    def n(self) -> int:
        return self.x0.shape[0]


def _largest_spacing(bound: float, ok, digits: int = 4) -> float:
    """``bound`` to ``digits`` significant digits, one unit of the last digit lower if ``ok``
    (the check the spacing must pass) refuses the rounded value: the spacing a message quotes
    passes that check when used as given."""
    if not bound > 0.0:
        return bound
    y = float(f"{bound:.{digits}g}")
    if not ok(y):
        y -= 10.0 ** (math.floor(math.log10(bound)) - digits + 1)
    return y


def _lattice(extent: float, dx: float, what: str, member_id: int) -> np.ndarray:
    """Centred coordinates of ``floor(extent/dx + 1/2)`` lattice points of spacing dx."""
    if not np.isfinite(extent):
        raise ValueError(f"structure.sections: member {member_id} {what} is not known; give the "
                         f"section width/depth or set particles = false")
    n = int(np.floor(extent / dx + 0.5))
    if n < 1:
        raise ValueError(f"structure.members: member {member_id} {what} {extent:g} m is too small "
                         f"for particle spacing fluid.dx = {dx:g} m (needs >= {dx / 2:g} m); "
                         f"use fluid.dx <= {_largest_spacing(2.0 * extent, lambda d: extent / d >= 0.5):g} m "
                         f"(one particle layer) "
                         f"or set particles = false")
    return (np.arange(n) - 0.5 * (n - 1)) * dx


def generate_member_particles(model: FrameModel, dx: float, *, members=None) -> MemberParticles:
    """Particles of ``members`` (ids; default those with ``particles = true``) at spacing dx,
    each with its element (the set G, fixed for the run: eq 26) and ``xi``."""
    if not dx > 0.0:
        raise ValueError(f"fluid.dx: {dx} must be > 0")
    if members is None:
        members = model.member_ids[model.member_has_particles]
    dim = model.dimension
    parts = {k: [] for k in ("x0", "element", "member", "xi", "offset0")}
    triads = model.element_triads()
    for mid in np.asarray(members, dtype=np.int64):
        if mid not in model.member_ids:
            raise ValueError(f"structure.members: member {mid} does not exist")
        k = int(np.flatnonzero(model.member_ids == mid)[0])
        ra, rb = model.member_end_rows[k]
        xa = model.nodes[ra]
        elems = model.member_elements(mid)
        length = float(np.linalg.norm(model.nodes[rb] - xa))
        ex, ey, ez = triads[elems[0]]
        e0 = elems[0]
        if length < dx:
            raise ValueError(f"structure.members: member {mid} length {length:g} m is shorter "
                             f"than particle spacing fluid.dx = {dx:g} m; use fluid.dx <= "
                             f"{_largest_spacing(length, lambda d: length >= d):g} m or set particles = false")
        s = 0.5 * length + _lattice(length, dx, "length", mid)
        a = _lattice(model.width_y[e0], dx, "width_y (section extent along local y)", mid)
        b = (_lattice(model.width_z[e0], dx, "width_z (section extent along local z)", mid)
             if dim == 3 else np.zeros(1))
        S, Ay, Bz = (g.ravel() for g in np.meshgrid(s, a, b, indexing="ij"))
        n_el = elems.size
        le = length / n_el
        j = np.minimum((S // le).astype(np.int64), n_el - 1)
        r = Ay[:, None] * ey + Bz[:, None] * ez
        parts["x0"].append(xa + S[:, None] * ex + r)
        parts["offset0"].append(r)
        parts["element"].append(elems[j])
        parts["member"].append(np.full(S.size, mid))
        parts["xi"].append(np.clip(2.0 * (S - j * le) / le - 1.0, -1.0, 1.0))
    if not parts["x0"]:
        z3 = np.zeros((0, 3))
        return MemberParticles(z3, np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64),
                               np.zeros(0), z3.copy())
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return MemberParticles(x0=cat["x0"], volume0=np.full(cat["xi"].size, dx ** dim),
                           element=cat["element"].astype(np.int64),
                           member=cat["member"].astype(np.int64), xi=cat["xi"],
                           offset0=cat["offset0"])


#: members with fewer particles than this move in a serial kernel: the work per particle is
#: ~50 flops, and a parallel region costs 10-100 us to wake its threads (ms on a loaded machine)
PARALLEL_MIN_PARTICLES = 20000


@njit(cache=True, inline="always")
def _interpolated_particle(i, e, xi, elements, d_inc, vel, offset, x, du_out, v_out):
    """Particle i of intact element e: eq 29 (N1, N2 of eqs 24-25), velocity, eq 28."""
    na = elements[e, 0]
    nb = elements[e, 1]
    n1 = 0.5 * (1.0 - xi)
    n2 = 0.5 * (1.0 + xi)
    w0 = n1 * d_inc[na, 3] + n2 * d_inc[nb, 3]
    w1 = n1 * d_inc[na, 4] + n2 * d_inc[nb, 4]
    w2 = n1 * d_inc[na, 5] + n2 * d_inc[nb, 5]
    r0, r1, r2 = offset[i, 0], offset[i, 1], offset[i, 2]
    q0, q1, q2 = rotate_vector(w0, w1, w2, r0, r1, r2)
    du_out[i, 0] = n1 * d_inc[na, 0] + n2 * d_inc[nb, 0] + q0 - r0
    du_out[i, 1] = n1 * d_inc[na, 1] + n2 * d_inc[nb, 1] + q1 - r1
    du_out[i, 2] = n1 * d_inc[na, 2] + n2 * d_inc[nb, 2] + q2 - r2
    offset[i, 0] = q0
    offset[i, 1] = q1
    offset[i, 2] = q2
    o0 = n1 * vel[na, 3] + n2 * vel[nb, 3]
    o1 = n1 * vel[na, 4] + n2 * vel[nb, 4]
    o2 = n1 * vel[na, 5] + n2 * vel[nb, 5]
    v_out[i, 0] = n1 * vel[na, 0] + n2 * vel[nb, 0] + o1 * q2 - o2 * q1
    v_out[i, 1] = n1 * vel[na, 1] + n2 * vel[nb, 1] + o2 * q0 - o0 * q2
    v_out[i, 2] = n1 * vel[na, 2] + n2 * vel[nb, 2] + o0 * q1 - o1 * q0
    for c in range(3):
        x[i, c] += du_out[i, c]


@njit(cache=True, inline="always")
def _rigid_particle(i, n, d_inc, vel, offset, x, du_out, v_out):
    """Particle i carried rigidly by node n (a broken element's side): its lever arm from
    the node (``offset[i]``) turned by the node's exact incremental rotation, plus the
    node's translation increment; v = v_n + omega_n x r."""
    r0, r1, r2 = offset[i, 0], offset[i, 1], offset[i, 2]
    q0, q1, q2 = rotate_vector(d_inc[n, 3], d_inc[n, 4], d_inc[n, 5], r0, r1, r2)
    du_out[i, 0] = d_inc[n, 0] + q0 - r0
    du_out[i, 1] = d_inc[n, 1] + q1 - r1
    du_out[i, 2] = d_inc[n, 2] + q2 - r2
    offset[i, 0] = q0
    offset[i, 1] = q1
    offset[i, 2] = q2
    v_out[i, 0] = vel[n, 0] + vel[n, 4] * q2 - vel[n, 5] * q1
    v_out[i, 1] = vel[n, 1] + vel[n, 5] * q0 - vel[n, 3] * q2
    v_out[i, 2] = vel[n, 2] + vel[n, 3] * q1 - vel[n, 4] * q0
    for c in range(3):
        x[i, c] += du_out[i, c]


def _member_particle_motion(element, xi, elements, d_inc, vel, offset, x, du_out, v_out):
    """Particle increments du_i (eq 29, N1 and N2 of eq 24, eq 25) and velocities from the
    nodal increments; x_i += du_i (eq 28); updates offset, x."""
    for i in prange(xi.size):
        _interpolated_particle(i, element[i], xi[i], elements, d_inc, vel, offset, x, du_out,
                               v_out)


def _broken_particle_motion(element, xi, follow, elements, d_inc, vel, offset, x, du_out,
                            v_out):
    """As ``_member_particle_motion``, but a particle with ``follow[i] >= 0`` (of a broken
    element) moves rigidly with node row ``follow[i]`` (``_rigid_particle``)."""
    for i in prange(xi.size):
        if follow[i] >= 0:
            _rigid_particle(i, follow[i], d_inc, vel, offset, x, du_out, v_out)
        else:
            _interpolated_particle(i, element[i], xi[i], elements, d_inc, vel, offset, x,
                                   du_out, v_out)


_motion_par, _motion_ser = parallel_and_serial(_member_particle_motion)
_broken_par, _broken_ser = parallel_and_serial(_broken_particle_motion)


def member_particle_motion(element, xi, elements, d_inc, vel, offset, x, du_out, v_out):
    """eq 28, eq 29 (``_member_particle_motion``), parallel for large particle sets."""
    kernel = _motion_par if xi.size >= PARALLEL_MIN_PARTICLES else _motion_ser
    kernel(element, xi, elements, d_inc, vel, offset, x, du_out, v_out)


class MemberKinematics:
    """Moves the member particles with the beam (eq 28, eq 29); keeps the current offsets r_i.

    ``rotations``: how the solver's total nodal rotations (columns rx ry rz of
    ``displacements``) compose.  ``"vector"`` (default): they are rotation vectors of the
    total nodal rotation, exp(theta); the increment is the exact spatial rotation
    exp(w) = exp(theta_new) exp(theta_old)^T.  ``"additive"``: they are sums of spatial
    increments; the increment is the difference.  Both agree for rotations about a fixed axis
    (all 2D motion).
    """

    def __init__(self, *, particles: MemberParticles, model: FrameModel,
                 rotations: str = "vector"):
        if rotations not in ("vector", "additive"):
            raise ValueError(f"rotations: {rotations!r}; choose 'vector' or 'additive'")
        self.rotations = rotations
        self.particles = particles
        self.elements = np.ascontiguousarray(model.elements, dtype=np.int64)
        self.n_nodes = model.n_nodes
        n = particles.n
        self._du = np.zeros((n, 3))
        self._v = np.zeros((n, 3))
        self._inc = np.zeros((self.n_nodes, 6))
        self._nodes0 = np.zeros((self.n_nodes, 3))
        self._nodes0[:, :model.nodes.shape[1]] = model.nodes
        self.reset()

    def reset(self) -> None:
        """Back to the reference configuration (zero displacement, no broken element)."""
        self._offset = np.array(self.particles.offset0, dtype=float, order="C")
        self._x = np.array(self.particles.x0, dtype=float, order="C")
        self._last = np.zeros((self.n_nodes, 6))
        self._broken = np.zeros(self.elements.shape[0], dtype=bool)
        self._follow = np.full(self.particles.n, -1, dtype=np.int64)

    def state(self) -> dict:
        """What ``update`` carries from one call to the next (offsets, positions, the last
        nodal displacements), for a checkpoint."""
        return {"offset": self._offset.copy(), "x": self._x.copy(), "last": self._last.copy(),
                "broken": self._broken.copy(), "follow": self._follow.copy()}

    def load_state(self, state: dict) -> None:
        """Continue from ``state()`` of the same particles."""
        for k, have in (("offset", self._offset), ("x", self._x), ("last", self._last)):
            if np.shape(state[k]) != have.shape:
                raise ValueError(f"MemberKinematics.load_state: {k} has shape "
                                 f"{np.shape(state[k])}, expected {have.shape}")
        self._offset = np.array(state["offset"], dtype=float, order="C")
        self._x = np.array(state["x"], dtype=float, order="C")
        self._last = np.array(state["last"], dtype=float, order="C")
        self._broken = np.array(state["broken"], dtype=bool)
        self._follow = np.array(state["follow"], dtype=np.int64)

    def update(self, displacements, velocities, broken=None):
        """Nodal TOTAL displacements/rotations and velocities (n_nodes, 6) ->
        (du (n, 3) particle increments since the last call, v (n, 3)).  The returned arrays
        are reused by the next call.

        ``broken`` (n_elem,) bool, optional: the fractured elements.  From the call where an
        element is first broken, each of its particles moves rigidly with the end node on its
        side (``xi < 0``: node A, else node B): its lever arm from that node (taken at the
        previous call's configuration) turns by the node's exact incremental rotation and
        the node's translation increment is added, so the two parts separate and neither
        is stretched.  None or all False: eqs 28-29 for every particle."""
        d = np.asarray(displacements, dtype=float)
        if d.shape != (self.n_nodes, 6):
            raise ValueError(f"displacements: expected shape {(self.n_nodes, 6)}, got {d.shape}")
        if broken is not None:
            self._mark_broken(broken)
        np.subtract(d, self._last, out=self._inc)
        if self.rotations == "vector":
            self._inc[:, 3:] = incremental_rotation(self._last[:, 3:], d[:, 3:])
        self._last[...] = d
        vel = np.ascontiguousarray(velocities, dtype=float)
        p = self.particles
        if self._broken.any():
            kernel = _broken_par if p.n >= PARALLEL_MIN_PARTICLES else _broken_ser
            kernel(p.element, p.xi, self._follow, self.elements, self._inc, vel, self._offset,
                   self._x, self._du, self._v)
        else:
            member_particle_motion(p.element, p.xi, self.elements, self._inc, vel,
                                   self._offset, self._x, self._du, self._v)
        return self._du, self._v

    def _mark_broken(self, broken) -> None:
        """Hand the particles of newly broken elements to the end node on their side; their
        offsets become lever arms from that node at the last configuration."""
        b = np.asarray(broken, dtype=bool)
        if b.shape != self._broken.shape:
            raise ValueError(f"broken: expected shape {self._broken.shape}, got {b.shape}")
        if np.any(self._broken & ~b):
            raise ValueError("broken: an element fractured earlier is intact again; "
                             "fracture is for good (call reset() to start over)")
        new = b & ~self._broken
        if not new.any():
            return
        p = self.particles
        idx = np.flatnonzero(new[p.element])
        side = np.where(p.xi[idx] < 0.0, 0, 1)
        node = self.elements[p.element[idx], side]
        self._follow[idx] = node
        self._offset[idx] = self._x[idx] - (self._nodes0[node] + self._last[node, :3])
        self._broken |= new

    @property
    def follow(self) -> np.ndarray:
        """(n,) node row that carries each particle of a broken element rigidly, -1 for the
        particles moved by eqs 28-29."""
        return self._follow.copy()

    def positions(self) -> np.ndarray:
        """(n, 3) current positions."""
        return self._x.copy()

    def offsets(self) -> np.ndarray:
        """(n, 3) current offsets r_i from the section centre (for a particle of a broken
        element: its lever arm from the node that carries it, ``follow``)."""
        return self._offset.copy()
