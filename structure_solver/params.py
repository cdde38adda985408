"""The ``[structure]`` table of a scene: the frame model and the analysis options.

Plain frozen dataclasses (standard library only), built and validated by ``coupling.config``
from each field's ``metadata``; cross-field rules in ``check(scene)`` raise
``ValueError("key: message")``.  Every beam solver (``asi_gauss``, ``opensees``, a user's
class) builds its model from these same tables.

Coordinates: 3D scenes use (x, y, z) with z vertical.  2D scenes are plane frames in the
(x, y) plane with y vertical; the solver keeps 6 DOF per node and fixes uz, rx, ry.
DOF names: ux uy uz rx ry rz.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .contact.params import ContactParams

Vec = tuple[float, ...]
DOFS = ("ux", "uy", "uz", "rx", "ry", "rz")
#: most subsets per member and elements (2 per subset) per frame: asi_gauss holds about 12 kB
#: per element, so the caps keep a frame under a gigabyte (docs/decisions.md, "MAX_ELEMENTS
#: and MAX_MEMBER_SUBSETS").
MAX_MEMBER_SUBSETS = 5000
MAX_ELEMENTS = 50_000


def _m(doc, *, why=None, **kw):
    """Field metadata: ``doc`` (one line, at most ~200 characters: what, unit, when to change
    it), ``why`` (the measured reasons and the docs/decisions.md entry) and the bounds."""
    return dict(doc=doc, **kw) if why is None else dict(doc=doc, why=why, **kw)


@dataclass(frozen=True, kw_only=True)
class MaterialParams:
    name: str = field(metadata=_m("material name, referenced by members"))
    E: float = field(metadata=_m("Young's modulus [Pa]", gt=0.0))
    nu: float = field(default=0.3, metadata=_m("Poisson's ratio", gt=-1.0, lt=0.5))
    rho: float = field(metadata=_m("density [kg/m^3]", ge=0.0))
    yield_stress: float | None = field(default=None, metadata=_m("yield stress [Pa] (plasticity)",
                                                                gt=0.0))
    fracture_strain: float | None = field(default=None, metadata=_m(
        "member fracture when the extreme-fibre strain exceeds this", gt=0.0))


@dataclass(frozen=True, kw_only=True)
class SectionParams:
    """Cross-section by shape and dimensions; explicit properties override computed ones."""
    name: str = field(metadata=_m("section name, referenced by members"))
    shape: str = field(metadata=_m("shape", choices=("rectangle", "square", "circle",
                                                     "hollow_box", "i_section", "general")))
    width: float | None = field(default=None, metadata=_m("b [m] (along local y)", gt=0.0))
    depth: float | None = field(default=None, metadata=_m("d [m] (along local z)", gt=0.0))
    diameter: float | None = field(default=None, metadata=_m("circle diameter [m]", gt=0.0))
    thickness: float | None = field(default=None, metadata=_m("hollow box wall [m]", gt=0.0))
    flange_thickness: float | None = field(default=None, metadata=_m("I/H flange [m]", gt=0.0))
    web_thickness: float | None = field(default=None, metadata=_m("I/H web [m]", gt=0.0))
    A: float | None = field(default=None, metadata=_m("area [m^2]", gt=0.0))
    Iy: float | None = field(default=None, metadata=_m("second moment about local y [m^4]", gt=0.0))
    Iz: float | None = field(default=None, metadata=_m("second moment about local z [m^4]", gt=0.0))
    J: float | None = field(default=None, metadata=_m("torsion constant [m^4]", gt=0.0))
    Asy: float | None = field(default=None, metadata=_m("shear area along local y [m^2]", gt=0.0))
    Asz: float | None = field(default=None, metadata=_m("shear area along local z [m^2]", gt=0.0))
    Zpy: float | None = field(default=None, metadata=_m("plastic modulus about local y [m^3]",
                                                       gt=0.0))
    Zpz: float | None = field(default=None, metadata=_m("plastic modulus about local z [m^3]",
                                                       gt=0.0))


@dataclass(frozen=True, kw_only=True)
class NodeParams:
    id: int = field(metadata=_m("node id (any integer, unique)"))
    x: Vec = field(metadata=_m("coordinates [m]", length="dim"))


@dataclass(frozen=True, kw_only=True)
class MemberParams:
    id: int = field(metadata=_m("member id (unique)"))
    nodes: tuple[int, int] = field(metadata=_m("end node ids A, B"))
    section: str = field(metadata=_m("section name"))
    material: str = field(metadata=_m("material name"))
    subsets: int = field(default=1, metadata=_m(
        f"ASI-Gauss subsets (2 elements each) along the member; more resolve its deflection "
        f"shape finer; at most {MAX_ELEMENTS} elements in the frame (about 12 kB "
        f"each)", why=(
            "asi_gauss holds about 12 kB per element (peak RSS: 10 000 elements 0.3 GB, 50 000 "
            "elements 0.8 GB and 4 s for the first 3D step); 1 000 000 subsets grew the "
            "structure process past 15 GB with no output. 10 000 elements per member also keep "
            "its mechanism check valid up to L/h 1200. "
            'docs/decisions.md "MAX_ELEMENTS and MAX_MEMBER_SUBSETS"'),
        ge=1, le=MAX_MEMBER_SUBSETS))
    orientation: Vec | None = field(default=None, metadata=_m(
        "3D: a vector in the local x-y plane (default: global z, or global y for vertical members)"))
    particles: bool = field(default=True, metadata=_m(
        "represent this member by solid particles in coupled scenes"))


@dataclass(frozen=True, kw_only=True)
class SupportParams:
    node: int = field(metadata=_m("node id"))
    fix: tuple[str, ...] = field(metadata=_m("fixed DOFs, any of ux uy uz rx ry rz, or 'all'"))

    def check(self, scene):
        for d in self.fix:
            if d not in DOFS + ("all",):
                raise ValueError(f"fix: {d!r} is not a DOF; use any of {list(DOFS)} or 'all'")


@dataclass(frozen=True, kw_only=True)
class LoadParams:
    """Nodal load F(t) = value * g(t) on one DOF."""
    node: int = field(metadata=_m("node id"))
    dof: str = field(metadata=_m("DOF", choices=DOFS))
    value: float = field(metadata=_m("amplitude [N] or [N m]"))
    time_function: str = field(default="constant", metadata=_m(
        "g(t): constant 1; ramp t/duration then 1; impulse 1 for t < duration then 0; "
        "table: linear in (times, values)", choices=("constant", "ramp", "impulse", "table")))
    duration: float | None = field(default=None, metadata=_m("ramp/impulse duration [s]", gt=0.0))
    times: tuple[float, ...] | None = field(default=None, metadata=_m("table times [s]"))
    values: tuple[float, ...] | None = field(default=None, metadata=_m("table factors"))

    def check(self, scene):
        if self.time_function in ("ramp", "impulse") and self.duration is None:
            raise ValueError(f"duration: required for time_function = {self.time_function!r}")
        if self.time_function == "table":
            if not self.times or not self.values or len(self.times) != len(self.values):
                raise ValueError("times: table needs equal-length times and values")
            # np.interp needs increasing times; it gives a wrong g(t), not an error, otherwise
            for k in range(1, len(self.times)):
                if not self.times[k] > self.times[k - 1]:
                    raise ValueError(f"times: must be strictly increasing; times[{k}] = "
                                     f"{self.times[k]} follows {self.times[k - 1]}")


@dataclass(frozen=True, kw_only=True)
class PointMassParams:
    node: int = field(metadata=_m("node id"))
    mass: float = field(metadata=_m("lumped mass [kg]", gt=0.0))


@dataclass(frozen=True, kw_only=True)
class DampingParams:
    """Rayleigh damping C = a0 M + a1 K, by (a0, a1) or by two ratios at two frequencies."""
    a0: float | None = field(default=None, metadata=_m("mass coefficient [1/s]", ge=0.0))
    a1: float | None = field(default=None, metadata=_m("stiffness coefficient [s]", ge=0.0))
    ratios: tuple[float, float] | None = field(default=None, metadata=_m("zeta_1, zeta_2"))
    frequencies: tuple[float, float] | None = field(default=None, metadata=_m("f_1, f_2 [Hz]"))

    def check(self, scene):
        by_coef = self.a0 is not None or self.a1 is not None
        by_ratio = self.ratios is not None or self.frequencies is not None
        if by_coef and by_ratio:
            raise ValueError("ratios: give either (a0, a1) or (ratios, frequencies), not both")
        if by_ratio and (self.ratios is None or self.frequencies is None):
            raise ValueError("frequencies: ratios and frequencies go together")
        if self.frequencies is not None and min(self.frequencies) <= 0:
            raise ValueError("frequencies: must be > 0 Hz")


@dataclass(frozen=True, kw_only=True)
class BodyParams:
    """A group of members declared free: no support, its rigid-body motion intended (the
    mechanism check leaves its DOFs out); it starts with v0 + omega x (x - x_cm)."""
    name: str = field(metadata=_m("body name (unique), used by monitors and error messages"))
    members: tuple[int, ...] = field(metadata=_m(
        "ids of the members that form the body; they share no node with members outside it"))
    initial_velocity: Vec | None = field(default=None, metadata=_m(
        "velocity of the body's centre of mass at t = 0 [m/s] (default: at rest)",
        length="dim"))
    initial_angular_velocity: Vec | None = field(default=None, metadata=_m(
        "angular velocity about the centre of mass at t = 0 [rad/s]: 2D [omega_z], 3D "
        "[wx, wy, wz] (default: no spin)"))

    def check(self, scene):
        if not self.members:
            raise ValueError("members: a body needs at least one member")
        if len(set(self.members)) != len(self.members):
            dup = sorted({i for i in self.members if self.members.count(i) > 1})
            raise ValueError(f"members: member(s) {dup} listed twice in body {self.name!r}")
        w = self.initial_angular_velocity
        want = 1 if scene.dimension == 2 else 3
        if w is not None and len(w) != want:
            what = "[omega_z] about z" if want == 1 else "[wx, wy, wz]"
            raise ValueError(f"initial_angular_velocity: expected {want} component(s) in a "
                             f"{scene.dimension}D scene ({what}), got {len(w)}")


@dataclass(frozen=True, kw_only=True)
class StructureParams:
    """A frame model and how to integrate it (METHOD.md section 2)."""
    solver: str = field(default="asi_gauss", metadata=_m(
        "beam solver: a registered name or 'package.module:ClassName'"))
    dt: float | None = field(default=None, metadata=_m(
        "structure time step [s]; must divide scene.dt (default scene.dt)", gt=0.0))
    hht_alpha: float = field(default=-0.05, metadata=_m(
        "HHT alpha (eq 17): 0 is the trapezoidal rule, more negative damps high frequencies "
        "more (numerical damping)", ge=-1.0 / 3.0, le=0.0))
    newton_tolerance: float = field(default=1e-8, metadata=_m(
        "Newton convergence: relative residual / displacement norm (dimensionless)",
        gt=0.0, lt=1.0))
    newton_max_iterations: int = field(default=25, metadata=_m(
        "Newton iteration cap per structure step", ge=1))
    mass: str = field(default="lumped", metadata=_m("mass matrix", choices=("lumped", "consistent")))
    geometric_nonlinearity: bool = field(default=True, metadata=_m(
        "co-rotational large-rotation kinematics"))
    plasticity: bool = field(default=False, metadata=_m("plastic hinges (needs yield_stress)"))
    fracture: bool = field(default=False, metadata=_m("member fracture (needs fracture_strain)"))
    contact: ContactParams | None = field(default=None, metadata=_m(
        "particle-based contact of member surfaces, with walls and between members that are "
        "not joined; 'contact = true' takes every default; asi_gauss runs it, opensees refuses "
        "it"))
    damping: DampingParams | None = field(default=None, metadata=_m("Rayleigh damping"))
    materials: tuple[MaterialParams, ...] = field(metadata=_m("[[structure.materials]]"))
    sections: tuple[SectionParams, ...] = field(metadata=_m("[[structure.sections]]"))
    nodes: tuple[NodeParams, ...] = field(metadata=_m("[[structure.nodes]]"))
    members: tuple[MemberParams, ...] = field(metadata=_m("[[structure.members]]"))
    supports: tuple[SupportParams, ...] = field(default=(), metadata=_m("[[structure.supports]]"))
    loads: tuple[LoadParams, ...] = field(default=(), metadata=_m("[[structure.loads]]"))
    point_masses: tuple[PointMassParams, ...] = field(default=(), metadata=_m(
        "[[structure.point_masses]]"))
    bodies: tuple[BodyParams, ...] = field(default=(), metadata=_m(
        "[[structure.bodies]]: free bodies (members without supports, moving as they are "
        "loaded); every other member must be held by the supports"))

    def check(self, scene):
        node_ids = [n.id for n in self.nodes]
        if len(set(node_ids)) != len(node_ids):
            dup = sorted({i for i in node_ids if node_ids.count(i) > 1})
            raise ValueError(f"nodes: duplicate node ids {dup}")
        nodes = set(node_ids)
        for group, items in (("materials", self.materials), ("sections", self.sections)):
            first = {}
            for k, item in enumerate(items):
                if item.name in first:
                    raise ValueError(f"{group}[{k}].name: {item.name!r} is already defined by "
                                     f"{group}[{first[item.name]}]; names must be unique")
                first[item.name] = k
        n_elements = 2 * sum(m.subsets for m in self.members)
        if n_elements > MAX_ELEMENTS:
            raise ValueError(f"members: the frame has {n_elements} elements (2 per subset); "
                             f"at most {MAX_ELEMENTS} are allowed (about 12 kB of solver memory "
                             f"each); use fewer subsets")
        for k, mem in enumerate(self.members):
            check_member_references(self, k, mem)
            if mem.nodes[0] == mem.nodes[1]:
                raise ValueError(f"members[{k}].nodes: member {mem.id} has zero length")
        for group, items in (("supports", self.supports), ("loads", self.loads),
                             ("point_masses", self.point_masses)):
            for k, item in enumerate(items):
                if item.node not in nodes:
                    raise ValueError(f"{group}[{k}].node: node {item.node} does not exist")
        check_bodies(self)
        in_body = {mid for b in self.bodies for mid in b.members}
        if not self.supports and not {m.id for m in self.members} <= in_body:
            raise ValueError("supports: the frame has no supports (a mechanism)")
        if self.dt is not None:
            ratio = scene.dt / self.dt
            if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
                raise ValueError(f"dt: structure dt {self.dt} must divide scene.dt {scene.dt} "
                                 f"(ratio {ratio:.6g} is not an integer)")
        if self.plasticity and any(m.yield_stress is None for m in self.materials):
            raise ValueError("plasticity: every material needs yield_stress when plasticity = true")
        if self.fracture and any(m.fracture_strain is None for m in self.materials):
            raise ValueError("fracture: every material needs fracture_strain when fracture = true")


def check_bodies(params: StructureParams) -> None:
    """``[[structure.bodies]]``: unique names, existing members, each member in at most one
    body, no node shared with a member outside the body, no support on a body's node;
    raises ``ValueError("bodies[k].<key>: ...")``."""
    members = {m.id: m for m in params.members}
    owner, names = {}, {}
    for k, body in enumerate(params.bodies):
        if body.name in names:
            raise ValueError(f"bodies[{k}].name: {body.name!r} is already defined by "
                             f"bodies[{names[body.name]}]; names must be unique")
        names[body.name] = k
        for mid in body.members:
            if mid not in members:
                raise ValueError(f"bodies[{k}].members: member {mid} does not exist")
            if mid in owner:
                raise ValueError(f"bodies[{k}].members: member {mid} is already in body "
                                 f"{params.bodies[owner[mid]].name!r}; a member belongs to "
                                 f"at most one body")
            owner[mid] = k
    users = {}                                   # node id -> member ids on it
    for m in params.members:
        for n in m.nodes:
            users.setdefault(n, []).append(m.id)
    supported = {s.node for s in params.supports}
    for k, body in enumerate(params.bodies):
        for mid in body.members:
            for n in members[mid].nodes:
                other = [o for o in users[n] if owner.get(o) != k]
                if other:
                    raise ValueError(
                        f"bodies[{k}].members: member {mid} is joined at node {n} to member "
                        f"{other[0]}, which is not in body {body.name!r}; add it to the body "
                        f"or give the body its own node")
                if n in supported:
                    raise ValueError(f"bodies[{k}].members: node {n} of member {mid} has a "
                                     f"support, but body {body.name!r} is free; remove the "
                                     f"support or the member from the body")


def check_dof_in_plane(dof: str, dimension: int) -> None:
    """A 2D plane frame fixes uz, rx, ry: a load or monitor there acts on or records nothing."""
    if dimension == 2 and dof not in ("ux", "uy", "rz"):
        raise ValueError(f"{dof!r} is out of plane in a 2D scene; use ux, uy or rz")


def check_member_references(params: StructureParams, k: int, mem: MemberParams) -> None:
    """Member ``k`` names existing nodes, a defined section and a defined material; raises
    ``ValueError("members[k].<key>: ...")`` (used by the scene check and the frame model)."""
    nodes = {n.id for n in params.nodes}
    for n in mem.nodes:
        if n not in nodes:
            raise ValueError(f"members[{k}].nodes: member {mem.id} uses node {n}, "
                             f"which does not exist")
    secs = sorted(s.name for s in params.sections)
    if mem.section not in secs:
        raise ValueError(f"members[{k}].section: member {mem.id} names section "
                         f"{mem.section!r}; defined: {secs}")
    mats = sorted(m.name for m in params.materials)
    if mem.material not in mats:
        raise ValueError(f"members[{k}].material: member {mem.id} names material "
                         f"{mem.material!r}; defined: {mats}")
