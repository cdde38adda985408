"""Structure side of the coupling: a BeamSolver behind the participant loop.

Phase ``structure_6`` (PMS step 6): receive the element nodal loads of this step, advance
the beam solver (sub-stepping when ``[structure] dt`` divides the scene dt), move the member
particles (eq 28, eq 29) and publish their displacement increments, velocities and the element
axial strains.  The member particles' static description goes to the fluid once, in the
handshake metadata.

Fracture and plastic hinges (``BeamSolver.element_broken``, ``state_fields()["hinge"]``):
each side of a broken element's particles moves rigidly with its end node
(``MemberKinematics.update(broken=)``); in the step where the set of broken elements changes,
the motion message carries the new lumping map of every particle (``lumping_map``:
``structure_solver.broken_elements``), and a broken element's strain is sent as 0.  Each
fracture and each element's first hinge is one log line and one event (time, step, element,
member, end) in the phase reply's ``events``, which the coordinator writes to summary.json
``events`` and ``/structure/events``.
Phase ``checkpoint`` returns ``state()``; ``load_state`` restores it.
"""
from __future__ import annotations

import time

import numpy as np

from structure_solver.bodies import lumped_node_mass
from structure_solver.broken_elements import lumping_map, sent_strain
from structure_solver.contact.particles import member_rows
from structure_solver.interface import solver_class
from structure_solver.member_particles import MemberKinematics, generate_member_particles
from structure_solver.params import DOFS
from structure_solver.stepping import StructureStepper

from ..mapping import assemble_nodal_loads
from ..protocol import Message


#: an element axial strain beyond this is reported once: the solvers model large rotations
#: with a linear elastic (or elastic-plastic hinge) material, i.e. small strains; a tip load
#: of 8e7 N on the 1 m large-deflection cantilever ran 'ok' at a strain of 4.15
STRAIN_WARNING = 0.05


class StructureAdapter:
    name = "structure"

    def __init__(self, scene, tr):
        self.scene, self.tr = scene, tr
        params = scene.structure
        self.dim = scene.dimension
        dt_s = params.dt or scene.dt
        self.substeps = int(round(scene.dt / dt_s))
        self.dt_s = dt_s
        try:
            cls = solver_class(params.solver)
        except ValueError as e:
            raise ValueError(f"structure.{e}") from None
        self.solver = cls(params=params, dimension=self.dim, gravity=scene.scene.gravity, dt=dt_s)
        self.model = self.solver.model
        self.coupled = scene.participants == ("fluid", "structure")
        self.n_nodes = self.model.n_nodes
        self.nodal = np.zeros((self.n_nodes, 6))
        self.element_loads = np.zeros((self.model.n_elements, 2, 6))
        self.newton_iterations = 0
        self._strain_warned = False
        ne = int(self.model.n_elements)
        self._broken = np.zeros(ne, dtype=bool)     # fractured elements seen so far
        self._hinged = np.zeros(ne, dtype=bool)     # elements whose first hinge was logged
        if self.coupled:
            wet = [m.id for m in params.members if m.particles]
            self.particles = generate_member_particles(self.model, scene.fluid.dx, members=wet)
            self.kin = MemberKinematics(particles=self.particles, model=self.model)
            self.pub = tr.publisher(tr.keys.motion)
            self.sub = tr.subscriber(tr.keys.loads)
        self._node_mass = lumped_node_mass(self.model)      # body centres of mass
        self.stepper = StructureStepper(self.solver, contact_model(scene, self.model, dt_s))

    def meta(self):
        meta = {"dimension": self.dim, "n_nodes": self.n_nodes,
                "n_elements": int(self.model.n_elements), "solver": self.scene.structure.solver,
                "substeps": self.substeps}
        if self.coupled:
            p, d = self.particles, self.dim
            meta["n_particles"] = int(p.n)
            meta["static"] = {"particles": {"x0": p.x0[:, :d], "volume0": p.volume0,
                                            "element": p.element, "member": p.member, "xi": p.xi},
                              "elements": self.model.elements, "nodes": self.model.nodes}
        return meta

    def setup(self, body):
        if self.coupled:
            self.tr.wait_matching(self.pub, self.scene.transport.handshake_timeout)
        return {"n_nodes": self.n_nodes, "n_elements": int(self.model.n_elements)}

    def _advance(self, step, t):
        rep = self.stepper.advance(t - self.scene.dt, t, self.substeps, self.nodal)
        self.newton_iterations += rep.iterations
        if not self._strain_warned:
            self._check_strain(step, t)

    def _check_strain(self, step, t):
        """Say once if an element leaves the small-strain range (STRAIN_WARNING)."""
        eps = sent_strain(np.abs(self.solver.element_axial_strain()),
                          self.solver.element_broken())     # a broken chord is no strain
        if eps.size and eps.max() > STRAIN_WARNING:
            e = int(np.argmax(eps))
            member = int(self.model.element_member[e])
            print(f"warning: step {step} (t = {t:.6g} s): element {e} of member {member} "
                  f"reaches an axial strain of {eps[e]:.3g} (> {STRAIN_WARNING:g}): beyond the "
                  f"small strains of the material model (large rotations are modelled, large "
                  f"strains are not); check the loads", flush=True)
            self._strain_warned = True

    def phase(self, name, step, t, monitors):
        if name == "structure_6":
            timing = {"exchange": 0.0, "mapping": 0.0}
            if self.coupled:
                c0 = time.perf_counter()
                msg = self.tr.receive(self.sub, expect="loads", step=step,
                                      timeout=self.scene.transport.phase_timeout(step),
                                      where=self.tr.keys.loads, partner="fluid")
                c1 = time.perf_counter()
                self.element_loads = np.asarray(msg.body["element_loads"], dtype=float)
                self.nodal = assemble_nodal_loads(self.element_loads, self.model.elements,
                                                  self.n_nodes)
                timing["exchange"] += c1 - c0
                timing["mapping"] += time.perf_counter() - c1
            c0, k0 = time.perf_counter(), self.stepper.contact_seconds
            self._advance(step, t)
            timing["structure_step"] = time.perf_counter() - c0
            timing["contact"] = self.stepper.contact_seconds - k0    # part of structure_step
            broken = np.asarray(self.solver.element_broken(), dtype=bool)
            events = self._events(step, t, broken)
            if self.coupled:
                c0 = time.perf_counter()
                disp = self.solver.displacements()
                du, v = self.kin.update(disp, self.solver.velocities(), broken)  # eq 28, 29
                d = self.dim
                nodes = self.model.nodes + disp[:, :3]
                body = {"du": du[:, :d], "velocity": v[:, :d],
                        "element_strain": sent_strain(self.solver.element_axial_strain(),
                                                      broken),
                        "nodes": nodes}
                if np.any(broken != self._broken):
                    p = self.particles
                    lm = lumping_map(p.element, p.xi, self.kin.positions(), self.model.nodes,
                                     nodes, self.model.elements, broken)
                    body["lumping_map"] = {"element": lm.element, "xi": lm.xi}
                c1 = time.perf_counter()
                self.tr.publish(self.pub, Message(type="motion", src=self.name, step=step, t=t,
                                                  body=body))
                timing["mapping"] += c1 - c0
                timing["exchange"] += time.perf_counter() - c1
            self._broken = broken
            reply = {"monitors": {m: self.monitor(m) for m in monitors},
                     "report": {"newton_iterations": self.newton_iterations}, "timing": timing}
            if events:
                reply["events"] = events
            return reply
        if name == "output":
            disp = self.solver.displacements()
            fields = {"nodes": self.model.nodes + disp[:, :3], "displacement": disp,
                      "velocity": self.solver.velocities(), "elements": self.model.elements,
                      "element_strain": self.solver.element_axial_strain()}
            fields.update({f"element_{k}": v for k, v in self.solver.state_fields().items()})
            return {"fields": fields}
        if name == "checkpoint":
            return {"state": self.state()}
        raise ValueError(f"structure process has no phase {name!r}")

    def _events(self, step, t, broken):
        """New fractures and first hinges of this step: a log line and a dict each."""
        events = []
        hinge = (self.solver.state_fields().get("hinge") if self.scene.structure.plasticity
                 else None)
        new_hinge = np.zeros_like(self._hinged)
        if hinge is not None:
            new_hinge = (np.asarray(hinge) != 0) & ~self._hinged
            self._hinged |= new_hinge
        found = [("hinge", int(e)) for e in np.flatnonzero(new_hinge)]
        found += [("fracture", int(e)) for e in np.flatnonzero(broken & ~self._broken)]
        for kind, e in found:
            member = int(self.model.element_member[e])
            end = ("A" if hinge[e] < 0 else "B") if kind == "hinge" else ""
            events.append({"kind": kind, "time": float(t), "step": int(step), "element": e,
                           "member": member, "end": end})
            what = f"first plastic hinge at end {end}" if end else "fractures"
            print(f"event: t = {t:.6g} s (step {step}): element {e} of member {member} {what}",
                  flush=True)
        return events

    def state(self) -> dict:
        """The checkpoint of this process: the beam solver's committed state
        (``BeamSolver.state()``: whatever the solver reports, its contact state included),
        the member particles' kinematics and this adapter's counters."""
        st = {"solver": self.solver.state(), "nodal": self.nodal.copy(),
              "newton_iterations": self.newton_iterations, "strain_warned": self._strain_warned,
              "element_loads": self.element_loads.copy(), "broken": self._broken.copy(),
              "hinged": self._hinged.copy(), "stepper": self.stepper.state()}
        if self.coupled:
            st["kinematics"] = self.kin.state()
        return st

    def load_state(self, st: dict):
        """Continue from ``state()`` (a restart; after setup)."""
        self.solver.load_state(st["solver"])
        self.nodal = np.array(st["nodal"], dtype=float)
        self.newton_iterations = int(st["newton_iterations"])
        self._strain_warned = bool(st["strain_warned"])
        self.element_loads = np.array(st["element_loads"], dtype=float)
        self._broken = np.array(st["broken"], dtype=bool)
        self._hinged = np.array(st["hinged"], dtype=bool)
        self.stepper.load_state(st["stepper"])
        if self.coupled:
            self.kin.load_state(st["kinematics"])

    def _elements_of(self, m):
        """Element rows a fluid_force / contact_force monitor sums over (a member, a body or
        all)."""
        if m.member is not None:
            return self.model.element_member == m.member
        if m.body is not None:
            return self.model.element_body == self.model.body_names.index(m.body)
        return np.ones(self.model.n_elements, dtype=bool)

    def monitor(self, name):
        m = next(m for m in self.scene.output.monitors if m.name == name)
        if m.kind in ("node_displacement", "node_velocity"):
            arr = self.solver.displacements() if m.kind == "node_displacement" else \
                self.solver.velocities()
            return float(arr[self.model.node_row(m.node), DOFS.index(m.dof)])
        if m.kind in ("strain_energy", "support_reaction", "base_shear"):
            what = "strain_energy" if m.kind == "strain_energy" else "reactions"
            fn = getattr(self.solver, what, None)
            if fn is None:
                raise ValueError(f"output.monitors: solver {self.scene.structure.solver!r} "
                                 f"does not report {what} (monitor {m.name!r})")
            if m.kind == "strain_energy":
                return float(fn())
            if m.kind == "support_reaction":
                return float(fn()[self.model.node_row(m.node), DOFS.index(m.dof)])
            # the force the frame puts on its supports along dof (minus the reactions' sum)
            return -float(np.sum(fn()[:, DOFS.index(m.dof)]))
        c = DOFS.index(m.dof) if m.dof else 0
        if m.kind == "fluid_force":
            # sum of the element end loads received this step (eqs 31-32 conserve the force)
            return float(np.sum(self.element_loads[self._elements_of(m), :, c]))
        if m.kind == "contact_force":
            res = self.stepper.last
            if res is None:
                return 0.0
            f = res.stats.member_force[:, c]            # per member row of the frame model
            rows = np.arange(f.size) if m.member is None and m.body is None else \
                member_rows(self.model, np.unique(self.model.element_member[self._elements_of(m)]))
            return float(np.sum(f[rows]))
        if m.kind in ("body_position", "body_velocity"):
            b = self.model.body_names.index(m.body)
            nodes = self.model.node_body == b
            w = self._node_mass[nodes]
            arr = (self.model.nodes + self.solver.displacements()[:, :3]
                   if m.kind == "body_position" else self.solver.velocities()[:, :3])
            return float(np.sum(w * arr[nodes, c]) / np.sum(w))
        raise ValueError(f"output.monitors: {m.kind!r} is not a structure monitor")

    def close(self):
        close = getattr(self.solver, "close", None)
        if close is not None:
            close()


def contact_walls(scene):
    """The fluid's tank box (open top as declared) and polygon walls as ``ContactWalls``
    (plain arrays: the structure solver never imports the fluid); empty without [fluid]."""
    from structure_solver.contact.walls import ContactWalls

    walls = ContactWalls.empty()
    fluid = scene.fluid
    if fluid is None:
        return walls
    if fluid.tank is not None:
        walls = walls + ContactWalls.box(fluid.tank.lower, fluid.tank.upper, fluid.tank.open_top)
    if fluid.walls:
        walls = walls + (ContactWalls.polylines([(w.points, w.closed) for w in fluid.walls])
                         if scene.dimension == 2 else
                         ContactWalls.polygons([w.points for w in fluid.walls]))
    return walls


def contact_model(scene, model, dt_s):
    """The scene's ``ContactModel`` (None without [structure.contact]); its spacing defaults
    to fluid.dx."""
    params = scene.structure.contact
    if params is None:
        return None
    from structure_solver.contact.model import ContactModel

    return ContactModel(params, model, contact_walls(scene), dt=dt_s,
                        spacing=scene.fluid.dx if scene.fluid is not None else None)
