"""The scene file: ``[scene] [fluid] [structure] [coupling] [output] [transport]``.

``load_scene(path)`` reads TOML with ``tomllib``, builds frozen dataclasses and validates
everything before any process starts.  A scene models only what it declares: without
``[fluid]`` no fluid process runs, without ``[structure]`` no structure process.
``launch.py --describe`` prints every key with its default, range and meaning.
"""
from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
from dataclasses import dataclass, field

from fluid_solver.params import FluidParams
from structure_solver.params import StructureParams, check_dof_in_plane

from .fidelity import PRESETS, apply_fidelity, describe_presets
from .overrides import apply_overrides, name_origin
from .schema import ConfigError, build, check_tree, describe, to_dict

Vec = tuple[float, ...]


def _m(doc, *, why=None, **kw):
    """Field metadata: ``doc`` (one line, at most ~200 characters: what, unit, when to change
    it), ``why`` (the measured reasons and the docs/decisions.md entry) and the bounds."""
    return dict(doc=doc, **kw) if why is None else dict(doc=doc, why=why, **kw)


@dataclass(frozen=True, kw_only=True)
class SceneParams:
    name: str = field(metadata=_m(
        "scene name (names the output folder and the run's key namespace): letters, digits, "
        "'_', '-' and '.', not starting with '-' or '.'"))
    dimension: int = field(metadata=_m("2 or 3", choices=(2, 3)))
    end_time: float = field(metadata=_m(
        "simulated end time [s]; the run takes the whole steps of dt that reach it", gt=0.0))
    dt: float = field(metadata=_m("coupling / fluid time step [s]", gt=0.0))
    gravity: Vec = field(metadata=_m("gravity vector [m/s^2] (2D: y up, 3D: z up)", length="dim"))
    fidelity: str | None = field(default=None, metadata=_m(
        "preset of the costly solver keys (laplacian, h_over_dx, PPE and Newton tolerances, "
        "shifting); none: the defaults (= standard). A key the scene sets wins. Measured: "
        "README 'Choosing fidelity'", choices=tuple(PRESETS)))

    def check(self, scene):
        # the name becomes a path, a command-line argument and a zenoh key expression
        if not re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.-]*", self.name):
            raise ValueError(f"name: {self.name!r} is not allowed; use letters, digits, '_', "
                             f"'-' and '.', not starting with '-' or '.'")
        if self.dt > self.end_time:
            raise ValueError(f"dt: {self.dt} exceeds end_time {self.end_time}")


@dataclass(frozen=True, kw_only=True)
class CouplingParams:
    """PMS coupling options (METHOD.md section 3)."""
    volume_correction: bool = field(default=True, metadata=_m(
        "correct solid-particle volumes by eqs 35-39"))


#: a wet member lighter than this x fluid.rho0 is warned of (Scene._light_member_warnings):
#: the lightest density ratio at which the explicit exchange held case 1's post
#: (benchmarks/extremes.py)
LIGHT_MEMBER = 0.1

MONITOR_KINDS = {
    # fluid monitors
    "kinetic_energy": "fluid", "max_speed": "fluid", "max_pressure": "fluid",
    "surge_front": "fluid",
    "pressure_probe": "fluid", "particles_outside": "fluid", "mass": "fluid",
    "wall_clamps": "fluid", "potential_energy": "fluid", "mechanical_energy": "fluid",
    "fluid_inside_members": "fluid", "member_penetration": "fluid", "solid_volume": "fluid",
    # structure monitors
    "node_displacement": "structure", "node_velocity": "structure",
    "strain_energy": "structure", "support_reaction": "structure", "base_shear": "structure",
    "fluid_force": "structure", "contact_force": "structure", "body_position": "structure",
    "body_velocity": "structure",
}
#: structure monitors that name a node and a DOF, a DOF only, or a member and a DOF
_NODE_MONITORS = ("node_displacement", "node_velocity", "support_reaction")
_FORCE_DOFS = ("ux", "uy", "uz")
#: monitors of a vector along dof ux/uy/uz
_FORCE_KINDS = ("base_shear", "fluid_force", "contact_force", "body_position", "body_velocity")


@dataclass(frozen=True, kw_only=True)
class MonitorParams:
    """A scalar time series recorded every ``every`` steps."""
    name: str = field(metadata=_m("dataset name under /monitors"))
    kind: str = field(metadata=_m("what to record", choices=tuple(MONITOR_KINDS)))
    every: int = field(default=1, metadata=_m("record every N steps", ge=1))
    node: int | None = field(default=None, metadata=_m(
        "node id (node_* and support_reaction monitors)"))
    dof: str | None = field(default=None, metadata=_m(
        "DOF (node_*, support_reaction); force direction ux/uy/uz (base_shear, fluid_force)",
        choices=("ux", "uy", "uz", "rx", "ry", "rz")))
    member: int | None = field(default=None, metadata=_m(
        "member id (fluid_force, contact_force; default: all members)"))
    body: str | None = field(default=None, metadata=_m(
        "free body name (body_position, body_velocity: its centre of mass; fluid_force, "
        "contact_force: the sum over its members)"))
    point: Vec | None = field(default=None, metadata=_m("probe point [m] (pressure_probe)"))

    @property
    def source(self) -> str:
        return MONITOR_KINDS[self.kind]

    def options(self) -> dict:
        return {k: v for k, v in (("node", self.node), ("dof", self.dof), ("point", self.point),
                                  ("member", self.member), ("body", self.body))
                if v is not None}

    def check(self, scene):
        if self.kind in _NODE_MONITORS and (self.node is None or self.dof is None):
            raise ValueError(f"node: monitor {self.name!r} of kind {self.kind!r} needs node and dof")
        if self.kind in _FORCE_KINDS and self.dof not in _FORCE_DOFS:
            raise ValueError(f"dof: monitor {self.name!r} of kind {self.kind!r} needs dof, one of "
                             f"{list(_FORCE_DOFS)} (the force direction)")
        if self.member is not None and self.kind not in ("fluid_force", "contact_force"):
            raise ValueError(f"member: monitor {self.name!r}: only fluid_force and "
                             f"contact_force monitors take a member")
        if self.member is not None and self.body is not None:
            raise ValueError(f"body: monitor {self.name!r}: give member or body, not both")
        if self.kind in ("body_position", "body_velocity") and self.body is None:
            raise ValueError(f"body: monitor {self.name!r} of kind {self.kind!r} needs body, "
                             f"the name of a [[structure.bodies]] entry")
        if self.body is not None and self.kind not in ("fluid_force", "contact_force",
                                                       "body_position", "body_velocity"):
            raise ValueError(f"body: monitor {self.name!r}: a {self.kind!r} monitor takes no "
                             f"body")
        if self.kind == "pressure_probe":
            if self.point is None or len(self.point) != scene.scene.dimension:
                raise ValueError(f"point: monitor {self.name!r} needs a point with "
                                 f"{scene.scene.dimension} coordinates")
        if self.source == "fluid" and scene.fluid is None:
            raise ValueError(f"kind: monitor {self.name!r} records the fluid, "
                             f"but the scene has no [fluid]")
        if self.source == "structure" and scene.structure is None:
            raise ValueError(f"kind: monitor {self.name!r} records the structure, "
                             f"but the scene has no [structure]")
        if self.kind == "pressure_probe" and scene.fluid.tank is not None:
            # a probe outside the tank finds no particles and records 0 all run
            lo, hi = scene.fluid.tank.lower, scene.fluid.tank.upper
            if not all(lo[i] - 1e-12 <= x <= hi[i] + 1e-12 for i, x in enumerate(self.point)):
                raise ValueError(f"point: monitor {self.name!r} probes {list(self.point)}, "
                                 f"outside the fluid tank [{list(lo)}, {list(hi)}]")
        if self.kind in _NODE_MONITORS and self.node not in {n.id for n in scene.structure.nodes}:
            raise ValueError(f"node: monitor {self.name!r} names node {self.node}, "
                             f"which does not exist")
        if self.kind == "support_reaction" and self.node not in {
                s.node for s in scene.structure.supports}:
            raise ValueError(f"node: monitor {self.name!r} records the reaction at node "
                             f"{self.node}, which has no support; supported nodes: "
                             f"{sorted({s.node for s in scene.structure.supports})}")
        if self.body is not None and self.body not in {b.name for b in scene.structure.bodies}:
            raise ValueError(f"body: monitor {self.name!r} names body {self.body!r}; bodies: "
                             f"{sorted(b.name for b in scene.structure.bodies)}")
        if self.kind == "contact_force" and scene.structure.contact is None:
            raise ValueError(f"kind: monitor {self.name!r} records contact forces, but the "
                             f"scene has no structure.contact")
        if self.kind in ("fluid_force", "contact_force") and self.member is not None and \
                self.member not in {m.id for m in scene.structure.members}:
            raise ValueError(f"member: monitor {self.name!r} names member {self.member}, "
                             f"which does not exist")
        if self.kind == "fluid_force":
            if scene.participants != ("fluid", "structure"):
                raise ValueError(f"kind: monitor {self.name!r} records the fluid force on "
                                 f"members, but the scene is not coupled")
        if self.kind in _NODE_MONITORS + _FORCE_KINDS:
            try:                        # the loads' rule: a fixed out-of-plane DOF records 0
                check_dof_in_plane(self.dof, scene.dimension)
            except ValueError as e:
                raise ValueError(f"dof: monitor {self.name!r}: {e}") from None


@dataclass(frozen=True, kw_only=True)
class OutputParams:
    interval: float = field(default=0.05, metadata=_m("simulated seconds between field outputs",
                                                      gt=0.0))
    fields: bool = field(default=True, metadata=_m("write particle / beam fields (else monitors only)"))
    xdmf: bool = field(default=True, metadata=_m("write the XDMF sidecar for ParaView"))
    monitors: tuple[MonitorParams, ...] = field(default=(), metadata=_m("[[output.monitors]]"))
    checkpoint_interval: float | None = field(default=None, metadata=_m(
        "simulated seconds between checkpoints (RUN/checkpoints, for pms-fsi run --restart); "
        "none by default", gt=0.0))
    checkpoint_wall_minutes: float | None = field(default=None, metadata=_m(
        "also write a checkpoint once this many minutes of wall time passed since the last",
        gt=0.0))
    checkpoint_keep: int = field(default=2, metadata=_m(
        "how many of the latest checkpoints are kept", ge=1))

    @property
    def checkpoints(self) -> bool:
        return self.checkpoint_interval is not None or self.checkpoint_wall_minutes is not None

    def check(self, scene):
        names = [m.name for m in self.monitors]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"monitors: duplicate monitor names {dup}")
        if self.checkpoints:
            self._check_checkpoints(scene)

    def _check_checkpoints(self, scene):
        """Every solver of the scene must be able to save and load its state."""
        from structure_solver.interface import solver_class

        key = "checkpoint_interval" if self.checkpoint_interval is not None else \
            "checkpoint_wall_minutes"
        if self.checkpoint_interval is not None and self.checkpoint_interval < scene.scene.dt:
            raise ValueError(f"checkpoint_interval: {self.checkpoint_interval:g} s is shorter "
                             f"than scene.dt = {scene.scene.dt:g} s")
        if scene.structure is not None:
            try:
                cls = solver_class(scene.structure.solver)
            except ValueError:
                return   # the structure's own check names the bad solver
            if not cls.supports_state():
                raise ValueError(f"{key}: solver {scene.structure.solver!r} does not implement "
                                 f"state()/load_state() (docs/writing_a_beam_solver.md), so "
                                 f"the run cannot be checkpointed")
        if scene.fluid is not None and scene.fluid.pressure_solver.preconditioner == "pyamg":
            raise ValueError(f"{key}: fluid.pressure_solver.preconditioner = 'pyamg' keeps a "
                             f"preconditioner that cannot be saved; use 'amg' (the same "
                             f"Ruge-Stueben hierarchy) to checkpoint")


@dataclass(frozen=True, kw_only=True)
class TransportParams:
    """Zenoh transport.  Defaults: peer mode on loopback, ports chosen by launch.py."""
    mode: str = field(default="peer", metadata=_m("zenoh mode", choices=("peer", "client")))
    router: str | None = field(default=None, metadata=_m(
        "client mode: the zenoh router endpoint, e.g. 'tcp/10.0.0.1:7447'"))
    coordinator: str | None = field(default=None, metadata=_m(
        "peer mode: endpoint the coordinator listens on, e.g. 'tcp/10.0.0.1:7447'"))
    fluid: str | None = field(default=None, metadata=_m("peer mode: fluid listen endpoint"))
    structure: str | None = field(default=None, metadata=_m("peer mode: structure listen endpoint"))
    run_id: str | None = field(default=None, metadata=_m(
        "key-expression namespace shared by the processes (launch.py makes a fresh one)"))
    handshake_timeout: float = field(default=300.0, metadata=_m(
        "seconds to wait for every process to start and report (includes numba compilation)",
        gt=0.0))
    step_timeout: float = field(default=120.0, metadata=_m(
        "seconds one phase may take before the run is stopped", gt=0.0))
    first_steps_timeout: float = field(default=900.0, metadata=_m(
        "the same for the phases of steps 0-2, which compile the numba kernels when the "
        "cache is cold (about 2-3 min on 2 cores; more on a loaded machine)", gt=0.0))

    def phase_timeout(self, step: int) -> float:
        """Seconds the phase of ``step`` may take (``first_steps_timeout`` for steps 0-2)."""
        return max(self.step_timeout, self.first_steps_timeout) if step <= 2 else \
            self.step_timeout

    def check(self, scene):
        if self.mode == "client" and not self.router:
            raise ValueError("router: client mode needs router = 'tcp/HOST:PORT'")
        for key in ("router", "coordinator", "fluid", "structure"):
            ep = getattr(self, key)
            if ep is not None and "/" not in ep:
                raise ValueError(f"{key}: {ep!r} is not a zenoh endpoint like 'tcp/127.0.0.1:7447'")


#: more steps than this get a warning (launch.py): 1e7 steps are days of a small run
MANY_STEPS = 10**7


def cores_available() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:            # not on Linux
        return os.cpu_count() or 1


@dataclass(frozen=True, kw_only=True)
class Scene:
    scene: SceneParams
    fluid: FluidParams | None = None
    structure: StructureParams | None = None
    coupling: CouplingParams = field(default_factory=CouplingParams)
    output: OutputParams = field(default_factory=OutputParams)
    transport: TransportParams = field(default_factory=TransportParams)
    #: a coupling.fidelity.FidelityRecord, or None: what scene.fidelity set and which of its
    #: keys the scene kept; not a key of the file (typed object so that the key walks of
    #: --describe do not take it for a table)
    fidelity_record: object = field(default=None, init=False, compare=False, repr=False)

    # Nested checks see the whole scene; expose the parts they commonly need.
    @property
    def dimension(self) -> int:
        return self.scene.dimension

    @property
    def dt(self) -> float:
        return self.scene.dt

    @property
    def participants(self) -> tuple[str, ...]:
        return tuple(p for p in ("fluid", "structure") if getattr(self, p) is not None)

    @property
    def n_steps(self) -> int:
        # whole steps that reach end_time (not fewer: round() stopped 0.1 s at 0.0986 s for
        # dt 2.9 ms); the slack keeps an end_time that is a multiple of dt from a step more
        return max(math.ceil(self.scene.end_time / self.scene.dt - 1e-9), 1)

    def warnings(self) -> list[str]:
        """Valid but likely unintended choices, printed by launch.py before the run."""
        out = []
        if self.n_steps > MANY_STEPS:
            out.append(f"scene: {self.n_steps:.3g} steps of dt = {self.scene.dt:g} s to "
                       f"end_time = {self.scene.end_time:g} s")
        cores = cores_available()
        if self.fluid is not None and self.fluid.threads > cores:
            out.append(f"fluid.threads = {self.fluid.threads} exceeds the {cores} cores; "
                       f"{cores} are used")
        if self.fluid is not None:
            for k, b in enumerate(self.fluid.blocks):
                thin = [a for a, (lo, hi) in enumerate(zip(b.lower, b.upper))
                        if hi - lo < 2.5 * self.fluid.dx]
                if thin:
                    out.append(f"fluid.blocks[{k}]: one or two particles across axis {thin[0]} "
                               f"(dx = {self.fluid.dx:g} m): the kernel's support is 3 dx "
                               f"wide, so the block is not resolved")
        if self.fluid is not None and self.structure is not None and not any(
                m.particles for m in self.structure.members):
            out.append("no member carries solid particles (structure.members[*].particles): "
                       "the fluid and the structure run side by side, uncoupled")
        if self.fluid is not None and self.structure is not None and self.dimension == 2:
            # 2D: the fluid's loads are per metre of depth (local z), so the section must be too
            wet = {m.section for m in self.structure.members if m.particles}
            for k, sec in enumerate(self.structure.sections):
                deep = sec.depth if sec.shape == "rectangle" else \
                    sec.width if sec.shape == "square" else None
                if sec.name in wet and sec.shape != "general" and not (
                        deep is not None and abs(deep - 1.0) <= 1e-9):
                    size = f"{deep:g} m deep" if deep is not None else f"a {sec.shape}"
                    out.append(f"structure.sections[{k}]: section {sec.name!r} is {size}; in a "
                               f"2D scene the fluid's loads are per metre of depth, so a "
                               f"member section 1 m deep (a rectangle with depth = 1) matches "
                               f"them")
        if self.fluid is not None and self.structure is not None:
            out += self._thin_member_warnings()
            out += self._light_member_warnings()
        return out

    def _light_member_warnings(self):
        """Wet members lighter than LIGHT_MEMBER x fluid.rho0: the explicit PMS exchange (the
        structure takes the fluid's loads of the step before) amplifies the motion by about
        the added mass over the member's mass each step, so below some ratio that depends on
        the geometry it diverges whatever dt (the added-mass instability)."""
        mats = {m.name: m for m in self.structure.materials}
        out, seen = [], set()
        for m in self.structure.members:
            mat = mats.get(m.material)
            if not m.particles or mat is None or mat.name in seen:
                continue
            ratio = mat.rho / self.fluid.rho0
            if ratio < LIGHT_MEMBER:
                seen.add(mat.name)
                k = [x.name for x in self.structure.materials].index(mat.name)
                out.append(
                    f"structure.materials[{k}].rho: {mat.name!r} is {ratio:.3g} x fluid.rho0, "
                    f"below {LIGHT_MEMBER:g}: the explicit PMS exchange may diverge (added-mass "
                    f"instability; case 1's post stopped at rho_s / rho_w = 0.07 and 0.03 and "
                    f"ran with water at 15 m/s at 0.05, benchmarks/extremes.py); lowering dt "
                    f"does not help, sub-iterations are not implemented")
        return out

    def check(self, scene):
        if not self.participants:
            raise ValueError("fluid: the scene declares neither [fluid] nor [structure]")
        if self.fluid is not None and self.structure is not None and self.fluid.tank is not None:
            self._check_members_inside_tank()
        self._preflight()

    def _preflight(self):
        """The solvers' own input checks (particles, walls, dt limits, frame model, member
        particles, the beam solver's ``check_input``), run here so that bad input stops the
        run before any process starts."""
        from fluid_solver.solver import preflight as fluid_preflight
        from structure_solver.interface import solver_class
        from structure_solver.member_particles import generate_member_particles
        from structure_solver.model import build_frame_model

        s = self.scene
        wet = [m.id for m in self.structure.members if m.particles] \
            if self.structure is not None else []
        if self.fluid is not None:
            fluid_preflight(self.fluid, s.dimension, s.gravity, s.dt,
                            members=bool(wet))
        if self.structure is not None:
            model = build_frame_model(self.structure, s.dimension)
            if self.fluid is not None:
                particles = generate_member_particles(model, self.fluid.dx, members=wet)
                if self.fluid.tank is not None:
                    self._check_particles_inside_tank(particles)
            try:
                cls = solver_class(self.structure.solver)
            except ValueError as e:
                raise ValueError(f"structure.{e}") from None
            cls.check_input(params=self.structure, dimension=s.dimension, gravity=s.gravity,
                            dt=self.structure.dt or s.dt)
            if self.structure.contact is not None:
                from structure_solver.contact.checks import check_initial_overlap

                from .adapters.structure import contact_model
                check_initial_overlap(contact_model(self, model, self.structure.dt or s.dt))

    def _thin_member_warnings(self):
        """Wet members with fewer particle layers across a section axis than fill every lattice
        row the kernel of the fluid particle next to them reaches, n < ceil(radius / dx) - 1
        (2 for wendland_c2 at h = 1.5 dx).  The contact keeps water out of a member of one
        layer, but with air behind it the fluid particle next to it has a short support, reads
        as free surface (p = 0), and the water next to the member loses its pressure.  A
        warning, not an error: a submerged member of one layer has water on both sides."""
        from fluid_solver.kernel import kernel_code, support_radius
        from structure_solver.model import build_frame_model

        F, out = self.fluid, []
        wet = [m.id for m in self.structure.members if m.particles]
        if not wet:
            return out
        model = build_frame_model(self.structure, self.dimension)
        radius = support_radius(kernel_code(F.kernel), F.h_over_dx * F.dx)
        need = math.ceil(radius / F.dx - 1e-9) - 1
        axes = (("width_y", model.width_y),) + ((("width_z", model.width_z),)
                                                 if self.dimension == 3 else ())
        for mid in wet:
            e0 = int(model.member_elements(mid)[0])
            for what, widths in axes:
                w = float(widths[e0])
                n = int(math.floor(w / F.dx + 0.5))
                if n < need:
                    k = [m.id for m in self.structure.members].index(mid)
                    out.append(
                        f"structure.members[{k}].section: member {mid} is {n} particle "
                        f"layer{'s' * (n != 1)} thick along local {what[-1]} ({what} {w:g} m at "
                        f"fluid.dx = {F.dx:g} m), fewer than the {need} the kernel's support "
                        f"({radius:.3g} m) spans: with air behind it the water next to it reads "
                        f"as free surface; use fluid.dx <= {w / (need - 0.5):.4g} m or a "
                        f"section >= {(need - 0.5) * F.dx:.4g} m")
        return out

    def _check_particles_inside_tank(self, particles):
        """The section, not only the axis, must lie inside the tank: a member on a wall or
        the floor made solid particles outside it (x = 1.005 for a tank up to x = 1)."""
        import numpy as np

        lo, hi = self.fluid.tank.lower, self.fluid.tank.upper
        x = particles.x0[:, :len(lo)]
        out = np.flatnonzero(((x < np.asarray(lo) - 1e-12) | (x > np.asarray(hi) + 1e-12))
                             .any(axis=1))
        if out.size:
            mid = int(particles.member[out[0]])
            k = [m.id for m in self.structure.members].index(mid)
            raise ValueError(
                f"structure.members[{k}].nodes: member {mid} carries solid particles outside "
                f"the fluid tank [{list(lo)}, {list(hi)}] (e.g. at "
                f"{[round(float(c), 6) for c in x[out[0]]]}): its section reaches past a wall; "
                f"move it inside or set particles = false")

    def _check_members_inside_tank(self):
        """A member that carries solid particles must lie inside the fluid tank."""
        lo, hi = self.fluid.tank.lower, self.fluid.tank.upper
        xs = {n.id: n.x for n in self.structure.nodes}
        for k, m in enumerate(self.structure.members):
            if not m.particles:
                continue
            for nid in m.nodes:
                x = xs[nid]
                out = [i for i in range(len(x)) if not lo[i] - 1e-12 <= x[i] <= hi[i] + 1e-12]
                if out:
                    raise ValueError(
                        f"structure.members[{k}].nodes: member {m.id} carries solid particles "
                        f"but its node {nid} at {list(x)} lies outside the fluid tank "
                        f"[{list(lo)}, {list(hi)}]; move it or set particles = false")


def parse_scene(data: dict, *, source: str = "<scene>") -> Scene:
    """Build and validate a Scene from parsed TOML."""
    if not isinstance(data.get("scene"), dict):
        raise ConfigError(f"{source}: missing [scene] table (name, dimension, end_time, dt, gravity)")
    dim = data["scene"].get("dimension")
    if dim not in (2, 3):
        raise ConfigError(f"scene.dimension: {dim!r} is not allowed; choose 2 or 3")
    structure = data.get("structure")
    if isinstance(structure, dict) and isinstance(structure.get("contact"), bool):
        # the shorthand: contact = true is the [structure.contact] table of defaults
        structure = dict(structure)
        if structure.pop("contact"):
            structure["contact"] = {}
        data = {**data, "structure": structure}
    data, record = apply_fidelity(data)
    scene = build(Scene, data, "", dim=dim)
    object.__setattr__(scene, "fidelity_record", record)   # frozen: set once, here
    check_tree(scene, scene, "")
    return scene


def _strip(e: ConfigError) -> ConfigError:
    msg = str(e)
    return ConfigError(msg[1:] if msg.startswith(".") else msg)


def load_scene(path, *, end_time: float | None = None, overrides=()) -> Scene:
    """Read, build and validate a scene file; ``end_time`` overrides ``[scene] end_time``,
    ``overrides`` are ``KEY=VALUE`` texts of ``--set`` (``coupling.overrides``)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ConfigError(f"scene file not found: {path}")
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    if end_time is not None:
        data.setdefault("scene", {})["end_time"] = end_time
    applied = apply_overrides(data, overrides)
    try:
        return parse_scene(data, source=path)
    except ConfigError as e:
        raise name_origin(_strip(e), applied) from None


def resolved_dict(scene: Scene) -> dict:
    """The scene as TOML-able data; what ``scene.fidelity`` set and which of its keys the scene
    kept go as comments under ``[scene]`` (the ``"#"`` entry of ``dumps_toml``)."""
    data = to_dict(scene)
    record = data.pop("fidelity_record", None)
    if record is not None:
        data["scene"] = {"#": scene.fidelity_record.comments(), **data["scene"]}
    return data


def dumps_toml(data: dict) -> str:
    """Minimal TOML writer for the resolved config (tables, arrays of tables, scalars, arrays).

    Hand-written because the standard library reads TOML but does not write it.  A table's
    ``"#"`` entry, a list of lines, is written as comments under its header.
    """
    lines: list[str] = []

    def scalar(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, float):
            return repr(v) if v == v and abs(v) != float("inf") else ("nan" if v != v else
                                                                      ("inf" if v > 0 else "-inf"))
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(scalar(x) for x in v) + "]"
        return str(v)

    def table(prefix: str, d: dict):
        simple = {k: v for k, v in d.items() if k != "#" and not isinstance(v, dict) and not (
            isinstance(v, list) and v and all(isinstance(x, dict) for x in v))}
        if prefix:
            lines.append(f"\n[{prefix}]")
        lines.extend(f"# {c}" for c in d.get("#", ()))
        for k, v in simple.items():
            lines.append(f"{k} = {scalar(v)}")
        for k, v in d.items():
            if k in simple or k == "#":
                continue
            sub = f"{prefix}.{k}" if prefix else k
            if isinstance(v, dict):
                table(sub, v)
            else:
                for item in v:
                    lines.append(f"\n[[{sub}]]")
                    for ik, iv in item.items():
                        if isinstance(iv, dict):
                            raise TypeError("nested table in array of tables not supported")
                        lines.append(f"{ik} = {scalar(iv)}")

    table("", data)
    return "\n".join(lines).lstrip("\n") + "\n"


def describe_all() -> str:
    """Every key of a scene file with its default, range and meaning."""
    out = []
    for f in (f for f in dataclasses.fields(Scene) if f.init):
        tp = {"scene": SceneParams, "fluid": FluidParams, "structure": StructureParams,
              "coupling": CouplingParams, "output": OutputParams,
              "transport": TransportParams}[f.name]
        out.append(f"[{f.name}]")
        out += ["  " + line for line in describe(tp, f.name)]
    out.append("[scene.fidelity presets] (keys the scene sets itself win)")
    out += ["  " + line for line in describe_presets()]
    return "\n".join(out)
