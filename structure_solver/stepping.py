"""``StructureStepper``: sub-steps of any BeamSolver with the contact forces added each sub-step.

Uses only the solver's public interface (``model``, ``displacements``, ``velocities``,
``element_broken``, ``step``, ``commit``).  Per sub-step the contact particles are moved with the beam
(``MemberKinematics``, eqs 28-29), the contact forces are evaluated once and held over the
sub-step like the fluid's loads, and their nodal loads (eqs 31-34) are added to the external
ones.  They are evaluated at the predicted positions ``x + s dt v`` with ``s = 1 + hht_alpha``:
an HHT/Newmark step with a held load ``F`` advances the velocity by
``dt ((1 - gamma) F_prev + gamma F) / m``, so a force predicted ``(1 + alpha) dt`` ahead acts at
the middle of the step on average; docs/decisions.md "Particle contact: ..." gives the
restitution errors of the lagged (s = 0), half-step (s = 1/2) and this prediction.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .contact.model import ContactModel, ContactResult


class ContactBlowUp(RuntimeError):
    """A contact overlap beyond ``structure.contact.max_penetration``: the run stops."""


@dataclass(frozen=True)
class AdvanceReport:
    iterations: int                      # Newton iterations of all sub-steps
    contact: ContactResult | None        # the last sub-step's contact (None without contact)


class StructureStepper:
    """Advances ``solver`` over a coupling step in ``substeps`` sub-steps; ``contact`` may be
    None (plain sub-stepping).  ``prediction`` is s of the module docstring (default
    ``1 + solver.params.hht_alpha`` when the solver has one, else 1)."""

    def __init__(self, solver, contact: ContactModel | None = None, *, prediction=None):
        self.solver, self.contact = solver, contact
        if prediction is None:
            alpha = getattr(getattr(solver, "params", None), "hht_alpha", 0.0)
            prediction = 1.0 + float(alpha)
        self.prediction = float(prediction)
        self.last: ContactResult | None = None
        self.substep = 0
        self.contact_seconds = 0.0           # wall time in contact_loads (the cost split)
        if contact is not None:
            self.kin = contact.kinematics()
            self._nodes0 = solver.model.nodes
            self._broken = np.zeros(solver.model.n_elements, dtype=bool)

    def state(self) -> dict:
        """What the next sub-step reads besides the solver (a checkpoint): the contact
        particles' kinematics and the fracture pieces; the contact law holds no history."""
        if self.contact is None:
            return {"substep": self.substep}
        return {"substep": self.substep, "kinematics": self.kin.state(),
                "broken": self._broken.copy()}

    def load_state(self, st: dict, nodes_current=None) -> None:
        """Continue from ``state()``; the contact pieces and lumping are rebuilt from the
        broken elements and the restored particle positions."""
        self.substep = int(st["substep"])
        if self.contact is None:
            return
        self.kin.load_state(st["kinematics"])
        self._broken = np.array(st["broken"], dtype=bool)
        if self._broken.any():
            disp = self.solver.displacements()
            self.contact.set_broken(self._broken, self.kin.follow, self.kin.positions(),
                                    self._nodes0 + disp[:, :3])

    def contact_loads(self, dt: float) -> ContactResult:
        """Contact at the solver's current state, predicted ``prediction * dt`` ahead."""
        disp = self.solver.displacements()
        vel = self.solver.velocities()
        broken = np.asarray(self.solver.element_broken(), dtype=bool)
        _, v = self.kin.update(disp, vel, broken)      # a broken element's sides move apart
        x = self.kin.positions()
        if np.any(broken != self._broken):
            self.contact.set_broken(broken, self.kin.follow, x, self._nodes0 + disp[:, :3])
            self._broken = broken
        ahead = x + (self.prediction * dt) * v
        res = self.contact.evaluate_at(ahead, v, x, self._nodes0 + disp[:, :3])
        return res

    def advance(self, t_start: float, t_end: float, substeps: int,
                external_nodal: np.ndarray) -> AdvanceReport:
        """Sub-steps ``t_start -> t_end`` under ``external_nodal`` (n_nodes, 6), held."""
        dt = (t_end - t_start) / substeps
        iterations = 0
        for k in range(substeps):
            load = external_nodal
            if self.contact is not None:
                c0 = time.perf_counter()
                res = self.contact_loads(dt)
                self.contact_seconds += time.perf_counter() - c0
                self.last = res
                self._check(res, t_start + k * dt)
                load = external_nodal + res.nodal
            t_next = t_end if k == substeps - 1 else t_start + (k + 1) * dt
            rep = self.solver.step(t_next, load)
            self.solver.commit()
            iterations += rep.iterations
            self.substep += 1
        return AdvanceReport(iterations=iterations, contact=self.last)

    def _check(self, res: ContactResult, t: float) -> None:
        limit = self.contact.params.max_penetration
        s = res.stats
        if s.max_penetration > limit:
            hit = np.flatnonzero(np.linalg.norm(s.member_force, axis=1) > 0.0)
            members = sorted({int(self.contact.model.member_ids[j]) for j in hit})
            raise ContactBlowUp(
                f"contact: at t = {t:.6g} s (structure sub-step {self.substep}) member "
                f"{s.deepest_member} overlaps by {s.max_penetration:.3g} of the spacing "
                f"({s.max_penetration * self.contact.spacing:.3g} m), beyond "
                f"structure.contact.max_penetration = {limit:g}; members in contact: {members}. "
                f"The contact is too soft for these speeds or the step too long: raise "
                f"structure.contact.stiffness (with a smaller structure.dt) or check the loads")
