"""Structure side of the coupling: a BeamSolver behind the participant loop.

Phase ``structure_6`` (PMS step 6): receive the element nodal loads of this step, advance
the beam solver (sub-stepping when ``[structure] dt`` divides the scene dt), move the member
particles (eq 28, eq 29) and publish their displacement increments, velocities and the element
axial strains.  The member particles' static description goes to the fluid once, in the
handshake metadata.  Phase ``checkpoint`` returns ``state()``; ``load_state`` restores it.
"""
from __future__ import annotations

import time

import numpy as np

from structure_solver.interface import solver_class
from structure_solver.member_particles import MemberKinematics, generate_member_particles
from structure_solver.params import DOFS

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
        self.newton_iterations = 0
        self._strain_warned = False
        if self.coupled:
            wet = [m.id for m in params.members if m.particles]
            self.particles = generate_member_particles(self.model, scene.fluid.dx, members=wet)
            self.kin = MemberKinematics(particles=self.particles, model=self.model)
            self.pub = tr.publisher(tr.keys.motion)
            self.sub = tr.subscriber(tr.keys.loads)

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
        t0 = t - self.scene.dt
        for k in range(self.substeps):
            rep = self.solver.step(t0 + (k + 1) * self.dt_s, self.nodal)
            self.solver.commit()
            self.newton_iterations += rep.iterations
        if not self._strain_warned:
            self._check_strain(step, t)

    def _check_strain(self, step, t):
        """Say once if an element leaves the small-strain range (STRAIN_WARNING)."""
        eps = np.abs(self.solver.element_axial_strain())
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
                self.nodal = assemble_nodal_loads(msg.body["element_loads"], self.model.elements,
                                                  self.n_nodes)
                timing["exchange"] += c1 - c0
                timing["mapping"] += time.perf_counter() - c1
            c0 = time.perf_counter()
            self._advance(step, t)
            timing["structure_step"] = time.perf_counter() - c0
            if self.coupled:
                c0 = time.perf_counter()
                disp = self.solver.displacements()
                du, v = self.kin.update(disp, self.solver.velocities())  # eq 28, eq 29
                d = self.dim
                body = {"du": du[:, :d], "velocity": v[:, :d],
                        "element_strain": self.solver.element_axial_strain(),
                        "nodes": self.model.nodes + disp[:, :3]}
                c1 = time.perf_counter()
                self.tr.publish(self.pub, Message(type="motion", src=self.name, step=step, t=t,
                                                  body=body))
                timing["mapping"] += c1 - c0
                timing["exchange"] += time.perf_counter() - c1
            return {"monitors": {m: self.monitor(m) for m in monitors},
                    "report": {"newton_iterations": self.newton_iterations}, "timing": timing}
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

    def state(self) -> dict:
        """The checkpoint of this process: the beam solver's committed state
        (``BeamSolver.state()``: whatever the solver reports, its contact state included),
        the member particles' kinematics and this adapter's counters."""
        st = {"solver": self.solver.state(), "nodal": self.nodal.copy(),
              "newton_iterations": self.newton_iterations, "strain_warned": self._strain_warned}
        if self.coupled:
            st["kinematics"] = self.kin.state()
        return st

    def load_state(self, st: dict):
        """Continue from ``state()`` (a restart; after setup)."""
        self.solver.load_state(st["solver"])
        self.nodal = np.array(st["nodal"], dtype=float)
        self.newton_iterations = int(st["newton_iterations"])
        self._strain_warned = bool(st["strain_warned"])
        if self.coupled:
            self.kin.load_state(st["kinematics"])

    def monitor(self, name):
        m = next(m for m in self.scene.output.monitors if m.name == name)
        if m.kind in ("node_displacement", "node_velocity"):
            arr = self.solver.displacements() if m.kind == "node_displacement" else \
                self.solver.velocities()
            return float(arr[self.model.node_row(m.node), DOFS.index(m.dof)])
        if m.kind == "strain_energy":
            fn = getattr(self.solver, "strain_energy", None)
            if fn is None:
                raise ValueError(f"output.monitors: solver {self.scene.structure.solver!r} "
                                 f"does not report strain_energy")
            return float(fn())
        raise ValueError(f"output.monitors: {m.kind!r} is not a structure monitor")

    def close(self):
        close = getattr(self.solver, "close", None)
        if close is not None:
            close()
