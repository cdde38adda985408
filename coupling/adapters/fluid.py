"""Fluid side of the coupling: the FluidSolver behind the participant loop.

Phases of a coupled scene (coupling/coordinator.py):

``fluid_1_5``        PMS steps 1-4 (``FluidSolver.advance``) and step 5: forces on the solid
                     particles (eq 30) lumped to element nodal forces and torques (eqs 31-34),
                     published to the structure from inside the step, before the fluid's
                     shifting and checks (they change neither the forces nor the solids),
                     when the fluid's threads leave the structure a core; else at its end
``fluid_apply_1_5``  first apply the structure's motion of the previous step (below), then
                     as ``fluid_1_5``
``fluid_apply``      apply the structure's motion of this step: move the solid particles
                     (eq 28) and correct their volumes (eqs 35-39); a motion message with
                     ``lumping_map`` (after a fracture) replaces the per-particle (element,
                     xi) that eqs 31-34 lump with

The monitors a phase is asked for are evaluated right after its apply (the state at the end
of the step they belong to).  A fluid-only scene has ``fluid_1_4`` (the whole step).
``checkpoint`` returns ``state()``; ``load_state`` restores it (coupling/checkpoint.py).  Every
reply carries ``timing``: seconds in fluid_step, mapping, exchange, volume_correction.

After each apply the fluid particles inside a member are counted (member_contact.
inside_members); when some stay inside for more than INSIDE_WARN_STEPS steps in a row the
process warns once, naming the member and the time, and the report carries the largest count
and depth of the run (summary.json "reports").
"""
from __future__ import annotations

import time
from collections import defaultdict

import numba
import numpy as np

from fluid_solver.member_contact import inside_members
from fluid_solver.solids import SolidParticles
from fluid_solver.solver import FluidSolver

from ..config import cores_available
from ..mapping import element_nodal_loads
from ..protocol import Message


#: fluid particles inside a member for more than this many steps in a row: warn (once)
INSIDE_WARN_STEPS = 5


class FluidAdapter:
    name = "fluid"

    def __init__(self, scene, tr):
        self.scene, self.tr = scene, tr
        self.dim = scene.dimension
        self.coupled = scene.participants == ("fluid", "structure")
        self.solver = None
        self.early_loads = False     # set in setup (FluidAdapter._core_left)
        self.force_mismatch = 0.0
        self.applied = 0    # last step whose structure motion moved the solid particles
        self.advanced = 0   # last step whose fluid steps 1-5 ran
        self.inside_steps = 0       # steps in a row with fluid particles inside a member
        self.inside_warned = False
        self.inside_max = {"fluid_inside_members_max": 0, "member_penetration_max": 0.0}
        if self.coupled:
            self.pub = tr.publisher(tr.keys.loads)
            self.sub = tr.subscriber(tr.keys.motion)

    def meta(self):
        return {"dimension": self.dim, "dx": self.scene.fluid.dx}

    def setup(self, body):
        solids = None
        if self.coupled:
            p = body["particles"]
            solids = SolidParticles(x0=np.array(p["x0"], dtype=float),
                                    volume0=np.array(p["volume0"], dtype=float),
                                    element=np.array(p["element"]), member=np.array(p["member"]))
            self.xi = np.array(p["xi"], dtype=float)
            self.element = np.array(p["element"])
            self.elements = np.array(body["elements"])
            self.nodes = np.array(body["nodes"], dtype=float)
        s = self.scene
        self.solver = FluidSolver(params=s.fluid, dimension=self.dim, gravity=s.scene.gravity,
                                  dt=s.dt, solids=solids)
        if self.solver.removed_overlapping:
            print(f"removed {self.solver.removed_overlapping} fluid particles where the members "
                  f"stand", flush=True)
        self.early_loads = self._core_left()   # the fluid's threads are set by now
        if self.coupled:
            self.tr.wait_matching(self.pub, s.transport.handshake_timeout)
        return {"n_fluid": int(self.solver.n_fluid), "n_solid": int(self.solver.n_solid),
                "removed_overlapping": int(self.solver.removed_overlapping)}

    def phase(self, name, step, t, monitors):
        sol = self.solver
        out = {}
        timing = defaultdict(float)
        if name == "output":
            return {"fields": sol.fields()}
        if name == "checkpoint":
            return {"state": self.state()}
        if name == "fluid_1_4" and not self.coupled:
            self._advance(t, timing, out)
        elif name in ("fluid_1_5", "fluid_apply_1_5") and self.coupled:
            if name == "fluid_apply_1_5":
                self._apply(step - 1, timing)
                out["monitors"] = {m: self.monitor(m) for m in monitors}
            elif self.applied != step - 1:
                raise RuntimeError(f"phase fluid_1_5 of step {step}: the structure's motion of "
                                   f"step {step - 1} has not been applied (coordinator order)")
            self._advance(t, timing, out, publish_step=step)
            self.advanced = step
        elif name == "fluid_apply" and self.coupled:
            if self.advanced != step:
                raise RuntimeError(f"phase fluid_apply of step {step}: the fluid is at step "
                                   f"{self.advanced} (coordinator order)")
            self._apply(step, timing)
        else:
            raise ValueError(f"fluid process has no phase {name!r}"
                             + ("" if self.coupled else " in a scene without structure"))
        out.setdefault("monitors", {m: self.monitor(m) for m in monitors})
        out["timing"] = dict(timing)
        return out

    def _advance(self, t, timing, out, publish_step=None):
        """PMS steps 1-4 up to time t (adaptive dt sub-steps); with ``publish_step``, also PMS
        step 5: the loads of the last sub-step are published from inside it, as soon as its
        solid forces are known (``FluidSolver.advance(on_solid_forces=...)``), so the
        structure's step 6 and the two messages overlap the fluid's shifting and checks, if
        a core is left for them (``early_loads``, from ``_core_left`` at setup); else after
        the step."""
        sol = self.solver
        report = {}
        spent = [0.0]     # seconds inside the publish hook (not fluid_step)

        def loads_ready(t_end):
            if t_end >= t - 1e-9 * self.scene.dt:     # the sub-step that ends this step
                c = time.perf_counter()
                report.update(self._publish_loads(publish_step, t, timing))
                spent[0] += time.perf_counter() - c

        hook = loads_ready if publish_step is not None and self.early_loads else None
        rep = None
        c0 = time.perf_counter()
        while sol.time < t - 1e-9 * self.scene.dt:      # the last sub-step ends on t
            rep = sol.advance(on_solid_forces=hook, until=t)
        timing["fluid_step"] += time.perf_counter() - c0 - spent[0]
        if publish_step is not None and not report:   # no sub-step was needed to reach t
            report.update(self._publish_loads(publish_step, t, timing))
        if rep is not None:
            report.update(ppe_iterations=int(rep.ppe_iterations),
                          ppe_residual=float(rep.ppe_residual), n_surface=int(rep.n_surface))
        if self.coupled:
            report.update(self.inside_max)
        out["report"] = report

    @staticmethod
    def _core_left():
        """Publish the loads early only when the fluid's threads leave the structure a core.
        Measured on 2 cores, 2D paper scene (2400 particles, ms per step, 3 runs each): loads
        after the step, 2 fluid threads 21.5; early, 2 threads 23.3 (the structure and zenoh
        threads preempt a fluid thread inside its parallel regions); early, 1 thread 18.7."""
        return numba.get_num_threads() < cores_available()

    def _publish_loads(self, step, t, timing):
        """PMS step 5: eq 30 forces -> element nodal loads (eqs 31-34) -> the structure;
        returns the force-balance report."""
        sol = self.solver
        c0 = time.perf_counter()
        f = sol.solid_particle_forces()
        c1 = time.perf_counter()
        loads = element_nodal_loads(f, sol.solid_positions(), self.element, self.xi,
                                    self.nodes, self.elements, self.dim)
        total = f.sum(axis=0)
        sent = loads[:, :, :self.dim].sum(axis=(0, 1))
        scale = max(np.abs(f).sum(), 1e-300)
        self.force_mismatch = max(self.force_mismatch, float(np.abs(total - sent).max() / scale))
        c2 = time.perf_counter()
        self.tr.publish(self.pub, Message(type="loads", src=self.name, step=step, t=t,
                                          body={"element_loads": loads}))
        timing["fluid_step"] += c1 - c0
        timing["mapping"] += c2 - c1
        timing["exchange"] += time.perf_counter() - c2
        return {"force_sum": total.tolist(), "nodal_force_sum": sent.tolist(),
                "max_relative_force_mismatch": self.force_mismatch}

    def _apply(self, step, timing):
        """The structure's motion of ``step``: move the solid particles (eq 28), correct
        their volumes (eqs 35-39)."""
        if self.applied >= step:
            raise RuntimeError(f"the structure's motion of step {step} was applied already")
        c0 = time.perf_counter()
        msg = self.tr.receive(self.sub, expect="motion", step=step,
                              timeout=self.scene.transport.phase_timeout(step),
                              where=self.tr.keys.motion, partner="structure")
        c1 = time.perf_counter()
        b = msg.body
        self.nodes = np.array(b["nodes"], dtype=float)
        if "lumping_map" in b:       # the structure's map after a fracture (eqs 31-34)
            self.element = np.array(b["lumping_map"]["element"], dtype=np.int64)
            self.xi = np.array(b["lumping_map"]["xi"], dtype=float)
        self.solver.move_solids(b["du"], b["velocity"], b["element_strain"],
                                self.scene.coupling.volume_correction)
        self.applied = step
        timing["exchange"] += c1 - c0
        timing["volume_correction"] += time.perf_counter() - c1
        self._watch_inside(step)

    def _watch_inside(self, step):
        """Count the fluid particles inside a member at the end of ``step``; warn once when
        some stay inside for more than INSIDE_WARN_STEPS steps in a row."""
        sol = self.solver
        nf = sol.n_fluid
        ins = inside_members(sol.x[:nf], sol.x[nf:], sol.solids.member, sol.dx)
        m = self.inside_max
        m["fluid_inside_members_max"] = max(m["fluid_inside_members_max"], ins.count)
        m["member_penetration_max"] = max(m["member_penetration_max"], ins.depth)
        self.inside_steps = self.inside_steps + 1 if ins.count else 0
        if self.inside_steps > INSIDE_WARN_STEPS and not self.inside_warned:
            self.inside_warned = True
            print(f"warning: {ins.count} fluid particles inside member {ins.member} (closer "
                  f"than dx/2 to a solid particle, deepest {ins.depth:.2f} dx) for "
                  f"{self.inside_steps} steps, at t = {step * self.scene.dt:.6g} s: fluid "
                  f"passes into the member; lower scene.dt or check "
                  f"fluid.member_contact", flush=True)

    def state(self) -> dict:
        """Everything the next step reads, for a checkpoint at a step boundary (the motion of
        the step applied): the solver's FluidState and what this adapter keeps between steps
        (the nodes of the last motion, the steps applied, the inside-member watch)."""
        if self.coupled and self.applied != self.advanced:
            raise RuntimeError(f"checkpoint: the structure's motion of step {self.advanced} is "
                               f"not applied yet (coordinator order)")
        st = {"solver": self.solver.state.to_dict(), "applied": self.applied,
              "advanced": self.advanced, "force_mismatch": self.force_mismatch,
              "inside_steps": self.inside_steps, "inside_warned": self.inside_warned,
              "inside_max": dict(self.inside_max)}
        if self.coupled:       # the lumping map changes after a fracture (lumping_map)
            st.update(nodes=self.nodes.copy(), element=self.element.copy(), xi=self.xi.copy())
        return st

    def load_state(self, st: dict):
        """Continue from ``state()`` (a restart; after setup)."""
        self.solver.load_state(st["solver"])
        self.applied, self.advanced = int(st["applied"]), int(st["advanced"])
        self.force_mismatch = float(st["force_mismatch"])
        self.inside_steps, self.inside_warned = int(st["inside_steps"]), bool(st["inside_warned"])
        self.inside_max = {"fluid_inside_members_max": int(st["inside_max"]
                                                           ["fluid_inside_members_max"]),
                           "member_penetration_max": float(st["inside_max"]
                                                           ["member_penetration_max"])}
        if self.coupled:
            self.nodes = np.array(st["nodes"], dtype=float)
            self.element = np.array(st["element"], dtype=np.int64)
            self.xi = np.array(st["xi"], dtype=float)

    def monitor(self, name):
        m = next(m for m in self.scene.output.monitors if m.name == name)
        return float(self.solver.monitor(m.kind, **m.options()))

    def close(self):
        pass
