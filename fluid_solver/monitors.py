"""Scalar monitors of the fluid state (``FluidSolver.monitor(kind, **options)``).

Each monitor is a function of the solver's fluid arrays; ``MONITORS`` is the registry and an
unknown kind raises an error listing the valid ones.

* kinetic_energy     sum_i m_i |v_i|^2 / 2 over fluid particles [J (per metre in 2D)]
* potential_energy   -sum_i m_i g . x_i over fluid particles (zero at the origin) [J (per m)]
* mechanical_energy  kinetic + potential; the flow can only dissipate it, so a rise is the
                     scheme's: the collapsing column of a coarse 2D dam break (quickstart
                     geometry, H = 0.3 m) gains 4.7 % by t sqrt(2g/L) = 3 at dx = H/12, 1.6 %
                     at H/24, 0.7 % at H/48 (benchmarks/energy_budget.py)
* max_speed          max_i |v_i| over fluid particles [m/s]
* max_pressure       max_i p_i over fluid particles [Pa]: the peak an impact puts on the water
* surge_front        max_i x_i[axis] over fluid particles (axis = 0 unless given) [m]
* pressure_probe     Shepard-normalised SPH interpolation of p at ``point`` [Pa]
* particles_outside  particles that went through a wall so far (put back by the safety net)
* wall_clamps        particles moved back to the wall clearance so far (walls.CLEARANCE)
* mass               total fluid mass [kg (per metre in 2D)]
* solid_volume       sum_i V_i over solid particles (eqs 37-39 with coupling.volume_correction;
                     V0 otherwise) [m^3 (m^2 per metre in 2D)]
* fluid_inside_members  fluid particles inside a member: closer than dx / 2 to a solid
                     particle's centre, inside the dx-cell it represents (member_contact.py)
* member_penetration the deepest of them, 1/2 - r_min / dx: a fraction of dx (0: none inside)
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from .kernel import kernel_w
from .member_contact import inside_members


@njit(cache=True, parallel=True)
def _shepard(x, f, vol, point, h, kind, radius):
    n, dim = x.shape
    num = np.zeros(n)
    den = np.zeros(n)
    for j in prange(n):
        r2 = 0.0
        for a in range(dim):
            d = x[j, a] - point[a]
            r2 += d * d
        if r2 < radius * radius:
            w = vol[j] * kernel_w(np.sqrt(r2), h, dim, kind)
            num[j] = w * f[j]
            den[j] = w
    return num.sum(), den.sum()


def kinetic_energy(s, **_):
    m = s.mass[:s.n_fluid]
    v = s.v[:s.n_fluid]
    return float(0.5 * np.sum(m * np.sum(v * v, axis=1)))


def potential_energy(s, **_):
    m = s.mass[:s.n_fluid]
    return float(-np.sum(m * (s.x[:s.n_fluid] @ s.gravity)))


def mechanical_energy(s, **_):
    return kinetic_energy(s) + potential_energy(s)


def max_speed(s, **_):
    v = s.v[:s.n_fluid]
    return float(np.sqrt(np.max(np.sum(v * v, axis=1)))) if len(v) else 0.0


def max_pressure(s, **_):
    return float(np.max(s.p[:s.n_fluid])) if s.n_fluid else 0.0


def surge_front(s, axis=0, **_):
    return float(np.max(s.x[:s.n_fluid, int(axis)]))


def pressure_probe(s, point=None, **_):
    if point is None or len(point) != s.dimension:
        raise ValueError(f"monitor pressure_probe: needs point with {s.dimension} coordinates")
    num, den = _shepard(s.x, s.p, s.vol, np.asarray(point, dtype=float), s.h, s.kernel_kind,
                        s.radius)
    return float(num / den) if den > 0 else 0.0


def particles_outside(s, **_):
    return float(s.safety_net_events)


def solid_volume(s, **_):
    return float(np.sum(s.vol[s.n_fluid:]))


def wall_clamps(s, **_):
    return float(s.wall_clamp_events)


def _inside(s):
    nf = s.n_fluid
    member = s.solids.member if s.solids is not None else np.zeros(0, dtype=np.int64)
    return inside_members(s.x[:nf], s.x[nf:], member, s.dx)


def fluid_inside_members(s, **_):
    return float(_inside(s).count)


def member_penetration(s, **_):
    return float(_inside(s).depth)


def mass(s, **_):
    return float(np.sum(s.mass[:s.n_fluid]))


MONITORS = {
    "kinetic_energy": kinetic_energy,
    "potential_energy": potential_energy,
    "mechanical_energy": mechanical_energy,
    "max_speed": max_speed,
    "max_pressure": max_pressure,
    "surge_front": surge_front,
    "pressure_probe": pressure_probe,
    "particles_outside": particles_outside,
    "mass": mass,
    "solid_volume": solid_volume,
    "wall_clamps": wall_clamps,
    "fluid_inside_members": fluid_inside_members,
    "member_penetration": member_penetration,
}


def evaluate(solver, kind, **options):
    """Value of monitor ``kind`` for ``solver``; ValueError listing the kinds otherwise."""
    try:
        fn = MONITORS[kind]
    except KeyError:
        raise ValueError(f"monitor: unknown kind {kind!r}; choose one of {sorted(MONITORS)}") from None
    return fn(solver, **options)
