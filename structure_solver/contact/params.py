"""The ``[structure.contact]`` table (standard library only, like ``structure_solver.params``).

``structure.contact = true`` is shorthand for the table with every default (the scene loader
turns it into ``{}``).  Ranges and the measured reasons: docs/decisions.md "Particle contact:
spring-dashpot with regularised Coulomb friction".
"""
from __future__ import annotations

from dataclasses import dataclass, field

Vec = tuple[float, ...]

#: omega dt of one particle contact at the default stiffness, and the largest allowed: the
#: restitution error of a held contact force is <= 0.6 % at 0.1 and <= 3.4 % at 0.2 for
#: e >= 0.5 (docs/decisions.md "Particle contact: ...")
OMEGA_DT_DEFAULT = 0.1
OMEGA_DT_MAX = 0.2
#: the clipped (never attractive) spring-dashpot cannot lose more energy than this
#: restitution, reached at critical damping (e^-2)
RESTITUTION_MIN = 0.14


def _m(doc, **kw):
    return dict(doc=doc, **kw)


@dataclass(frozen=True, kw_only=True)
class PlaneParams:
    """A half-space wall: the solid side is behind ``point`` against ``normal``."""
    point: Vec = field(metadata=_m("a point on the plane [m]", length="dim"))
    normal: Vec = field(metadata=_m("normal pointing to the free side (need not be unit)",
                                    length="dim"))

    def check(self, scene):
        if sum(c * c for c in self.normal) <= 0.0:
            raise ValueError("normal: must not be the zero vector")


@dataclass(frozen=True, kw_only=True)
class ContactParams:
    """Particle-based contact of member surfaces (METHOD.md section 2)."""
    spacing: float | None = field(default=None, metadata=_m(
        "contact particle spacing [m]; particles touch at spacing (radius spacing/2); default "
        "fluid.dx in coupled scenes, required in a structure-only scene", gt=0.0))
    stiffness: float | None = field(default=None, metadata=_m(
        f"normal spring per particle contact [N/m]; default: omega dt = {OMEGA_DT_DEFAULT} for "
        f"the lightest contact particle at structure.dt (larger needs a smaller dt)", gt=0.0))
    restitution: float = field(default=0.5, metadata=_m(
        "normal coefficient of restitution of a collision (1 elastic); sets the dashpot",
        ge=RESTITUTION_MIN, le=1.0))
    friction: float = field(default=0.3, metadata=_m(
        "Coulomb friction coefficient mu (0: frictionless)", ge=0.0, le=10.0))
    max_penetration: float = field(default=0.3, metadata=_m(
        "largest allowed overlap as a fraction of spacing; a run that exceeds it stops with "
        "the bodies, the step and the reason", gt=0.0, le=1.0))
    planes: tuple[PlaneParams, ...] = field(default=(), metadata=_m(
        "[[structure.contact.planes]] half-space walls (floors, walls)"))
