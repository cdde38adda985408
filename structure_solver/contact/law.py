"""The contact force law's constants: dashpot from the restitution, default stiffness, dt bound.

Normal force of a contact with overlap ``delta`` and approach speed ``-v_n`` (a linear
spring-dashpot, Cundall & Strack 1979, Geotechnique 29(1) 47-65):

    F_n = max(k delta - c v_n, 0),   c = 2 zeta sqrt(k m*)

never attractive, so the contact ends where F_n reaches zero, before delta does.  The textbook
``zeta = -ln e / sqrt(pi^2 + ln^2 e)`` is the restitution of the *unclipped* force and
overestimates e of the clipped one (0.55 for a declared 0.5); ``zeta_for_restitution`` inverts
the clipped law exactly (Schwager & Poeschel 2007, Granular Matter 9, 465-469): with
``s = sqrt(1 - zeta^2)`` the force vanishes at ``omega s t* = pi - atan2(2 zeta s, 1 - 2 zeta^2)``
and ``e = exp(-zeta omega t*) |cos(omega s t*) - zeta/s sin(omega s t*)|``; e falls from 1 to
exp(-2) = 0.135 as zeta goes from 0 to 1 (``RESTITUTION_MIN``).

Tangential force, regularised Coulomb friction (Cundall & Strack's sliding limit without the
tangential spring, as in e.g. Luding 2008, Granular Matter 10, 235-246):

    F_t = -min(mu F_n, c_t |v_t|) v_t / |v_t|,   c_t = 2 sqrt(k m*)

``m*`` is the mass per active contact of each side (its member's mass over the member's
number of contacts this step), reduced over the pair: then N contacts of a body act like one
spring-dashpot of N k on the body's mass with the same zeta, and the body rebounds with the
declared e.  The lightest a contact can see is a particle's mass share; the default stiffness
puts that contact at ``omega dt = OMEGA_DT_DEFAULT``.
"""
from __future__ import annotations

import math

from .params import OMEGA_DT_DEFAULT, OMEGA_DT_MAX


def clipped_restitution(zeta: float) -> float:
    """Restitution of the never-attractive linear spring-dashpot with damping ratio zeta < 1."""
    s = math.sqrt(1.0 - zeta * zeta)
    phase = math.pi - math.atan2(2.0 * zeta * s, 1.0 - 2.0 * zeta * zeta)
    return math.exp(-zeta * phase / s) * abs(math.cos(phase) - zeta / s * math.sin(phase))


def zeta_for_restitution(e: float) -> float:
    """Damping ratio whose clipped spring-dashpot collision has restitution ``e`` (bisection)."""
    if e >= 1.0:
        return 0.0
    lo, hi = 0.0, 1.0 - 1e-12
    if e < clipped_restitution(hi):
        raise ValueError(f"structure.contact.restitution: {e} is below "
                         f"{clipped_restitution(hi):.3f}, the least a spring-dashpot that "
                         f"never pulls can give")
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if clipped_restitution(mid) > e:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def default_stiffness(m_min: float, dt: float) -> float:
    """k with omega dt = OMEGA_DT_DEFAULT for a contact of mass ``m_min`` [kg] at step dt."""
    return m_min * (OMEGA_DT_DEFAULT / dt) ** 2


def largest_dt(k: float, m_min: float) -> float:
    """The largest structure dt at which stiffness k keeps omega dt <= OMEGA_DT_MAX."""
    return OMEGA_DT_MAX * math.sqrt(m_min / k)
