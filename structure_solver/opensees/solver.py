"""``OpenSeesSolver``: the ``BeamSolver`` interface on top of OpenSeesPy (optional extra).

The OpenSees model is built from the same ``FrameModel`` as every other beam solver
(``structure_solver.model.build_frame_model``): node rows -> node tags ``row + 1``,
element rows -> element tags ``row + 1``, so member particles and the fluid see the same
nodes and elements whichever solver runs.

Element: ``forceBeamColumn`` (OpenSees' force-based frame element, exact for a prismatic
elastic member) with Gauss-Lobatto integration and a shear-flexible section, i.e.
Timoshenko kinematics like the ASI-Gauss LTBE:

* elastic (``plasticity = false``): ``section Elastic E A Iz Iy G J Asy/A Asz/A``, 3 points;
* ``plasticity = true``: ``section Aggregator`` of bilinear ``Steel01`` springs for N, Mz, My
  yielding at the fully plastic values ``N0 = A sigma_y``, ``M0 = Zp sigma_y`` (METHOD.md
  section 2) with a 1e-4 hardening ratio, elastic Vy, Vz, T; 5 Lobatto points, so plastic
  hinges form at the element ends.  The N-M
  interaction of the paper's yield function is *not* modelled (uncoupled springs).

Transformation: ``Corotational`` when ``geometric_nonlinearity`` (large rotations), else
``Linear``.  (``ElasticTimoshenkoBeam`` is not used: measured, it silently ignores the
co-rotational transformation.)  OpenSees' ``vecxz`` lies in the local x-z plane; the frame
model's ``element_vecxy`` lies in the local x-y plane, so ``vecxz = e_x x vecxy`` (= local z)
is passed, and OpenSees' local axes then coincide with ours.

Time integration: ``integrator HHT (1 + hht_alpha)`` (OpenSees' alpha is 1 + ours: OpenSees
uses gamma = 3/2 - a, beta = (2 - a)^2 / 4, eqs 17-18), ``algorithm Newton``, ``test
NormDispIncr (newton_tolerance * model size)``, Rayleigh damping ``rayleigh a0 a1 0 0``
(current tangent).  Mass: lumped ``rho A`` per length (translations only; OpenSees'
forceBeamColumn ignores ``-cMass``, so ``mass = "consistent"`` is rejected).  Gravity acts
on the lumped nodal masses.  Loads of one step: the fluid's ``external`` + the scene's
``[[structure.loads]]`` at ``t_next`` + gravity, in one ``Constant`` load pattern rebuilt
every step (held constant over the step).

Kinematics reported: OpenSees' nodal rotation DOFs accumulate the iterative spins; the solver
composes each step's spin into a nodal rotation matrix ``R = exp(spin) R_old`` and reports
its rotation vector (continuous through +-pi).  ``element_frames`` uses the same mid-point
triad as OpenSees' co-rotational transformation.

**One model per process.**  OpenSees keeps a single global model: constructing an
``OpenSeesSolver`` wipes whatever model the process had, so each solver must own its process
(the structure process does).  A solver whose model was replaced raises ``RuntimeError``.

``commit`` / ``revert``: OpenSees commits inside ``analyze`` (and keeps co-rotational nodal
triads inside each element), so ``revert`` rebuilds the model and loads the committed nodal
displacements, rotations, velocities, accelerations and time into it.  That restores an
elastic model completely; a plastic model cannot be reverted (``RuntimeError``).  A step that
does not converge leaves OpenSees at its state before that step (``StructureDivergence``).
"""
from __future__ import annotations

import os
import tempfile
import weakref

import numpy as np

from ..damping import rayleigh_coefficients
from ..interface import BeamSolver, StepReport, StructureDivergence
from ..model import build_frame_model
from ..rotations import continuous_rotation_vectors, rotation_matrices, rotation_vectors
from .triads import midpoint_triads

try:
    import openseespy.opensees as ops
except (ImportError, RuntimeError) as e:       # openseespy raises RuntimeError if its .so fails
    raise ImportError(f"openseespy is not usable ({e}); it needs openseespy==3.7.1.2 and the "
                      f"system libraries libblas3 liblapack3 libgfortran5") from None

_PATTERN = 1          # the per-step load pattern
_SERIES = 1           # its Constant time series
_HARDENING = 1e-4     # plastic/elastic slope of the hinge springs (a flat plateau makes the
                      # force-based element's section flexibility singular, measured)


class OpenSeesSolver(BeamSolver):
    """OpenSees frame model of ``params``; see the module docstring for the choices made."""

    name = "opensees"

    def __init__(self, *, params, dimension: int, gravity, dt: float):
        super().__init__(params=params, dimension=dimension, gravity=gravity, dt=dt)
        self.check_input(params=params, dimension=dimension, gravity=gravity, dt=dt)
        self.model = build_frame_model(params, dimension)
        m = self.model
        self.nodes, self.elements, self.element_member = m.nodes, m.elements, m.element_member
        g = np.zeros(3)
        g[:self.gravity.size] = self.gravity
        nodal_mass = m.point_mass.copy()
        np.add.at(nodal_mass, m.elements.ravel(),
                  np.repeat(0.5 * m.rho * m.A * m.element_lengths(), 2))
        self._weight = np.zeros((m.n_nodes, 6))
        self._weight[:, :3] = nodal_mass[:, None] * g
        self._length_scale = max(float(np.ptp(m.nodes, axis=0).max()), 1e-3)
        self._triads0 = m.element_triads()
        fd, self._log = tempfile.mkstemp(prefix="opensees_", suffix=".log")
        os.close(fd)
        weakref.finalize(self, _remove, self._log)
        self.reset()

    @classmethod
    def check_input(cls, *, params, dimension: int, gravity, dt: float) -> None:
        """The options this solver does not implement, the damping coefficients, then the
        shared model checks (mechanisms: OpenSees would run a pinned column 'ok' and let it
        topple), without building the OpenSees model, which would replace the process's one."""
        if params.fracture:
            raise ValueError("structure.fracture: not supported by the opensees solver; set "
                             "fracture = false or use solver = 'asi_gauss'")
        if params.contact:
            raise ValueError("structure.contact: particle-based member contact is not run by "
                             "the 'opensees' solver; remove [structure.contact] (or set "
                             "contact = false) or use solver = 'asi_gauss'")
        if params.bodies:
            raise ValueError("structure.bodies: free bodies are not supported by the "
                             "'opensees' solver; use solver = 'asi_gauss'")
        if params.mass != "lumped":
            raise ValueError(f"structure.mass: the opensees solver supports 'lumped' only "
                             f"(forceBeamColumn ignores -cMass), got {params.mass!r}")
        rayleigh_coefficients(params.damping)          # raises on negative coefficients
        super().check_input(params=params, dimension=dimension, gravity=gravity, dt=dt)

    # ------------------------------------------------------------------ model building
    def _call(self, what: str, fn, *args):
        """Run one OpenSees command; a rejection becomes ValueError naming ``what``."""
        pos = os.path.getsize(self._log)
        try:
            return fn(*args)
        except ops.OpenSeesError:
            raise ValueError(f"{what}: OpenSees rejected {fn.__name__}{args}: "
                             f"{self._log_since(pos) or 'no message'}") from None

    def _log_since(self, pos: int) -> str:
        with open(self._log) as f:
            f.seek(pos)
            return " | ".join(line.strip() for line in f if line.strip())

    def _node_name(self, row: int) -> str:
        m = self.model
        if row < m.node_ids.size:
            return f"structure.nodes: node {m.node_ids[row]}"
        e = int(np.flatnonzero(m.elements[:, 1] == row)[0])
        return (f"structure.members: interior node {m.element_position[e] + 1} of member "
                f"{m.element_member[e]}")

    def _build(self) -> None:
        m, p = self.model, self.params
        ops.wipe()
        ops.logFile(self._log, "-append", "-noEcho")
        ops.model("basic", "-ndm", 3, "-ndf", 6)
        for row in range(m.n_nodes):
            what = self._node_name(row)
            self._call(what, ops.node, row + 1, *map(float, m.nodes[row]))
            if m.fixed[row].any():
                self._call(what, ops.fix, row + 1, *map(int, m.fixed[row]))
            if m.point_mass[row] > 0.0:
                mass = float(m.point_mass[row])
                self._call(what, ops.mass, row + 1, mass, mass, mass, 0.0, 0.0, 0.0)
        transf = "Corotational" if p.geometric_nonlinearity else "Linear"
        vecxz = np.cross(self._triads0[:, 0], m.element_vecxy)
        for e in range(m.n_elements):
            what = (f"structure.members: member {m.element_member[e]} "
                    f"(element {m.element_position[e] + 1} of the member)")
            tag = e + 1
            self._call(what, ops.geomTransf, transf, tag, *map(float, vecxz[e]))
            npts = self._section(what, e, tag)
            self._call(what, ops.beamIntegration, "Lobatto", tag, tag, npts)
            i, j = (int(r) + 1 for r in m.elements[e])
            self._call(what, ops.element, "forceBeamColumn", tag, i, j, tag, tag,
                       "-mass", float(m.rho[e] * m.A[e]))
        a0, a1 = rayleigh_coefficients(p.damping)
        if a0 or a1:
            self._call("structure.damping", ops.rayleigh, a0, a1, 0.0, 0.0)
        ops.timeSeries("Constant", _SERIES)
        ops.system("UmfPack")
        ops.numberer("RCM")
        ops.constraints("Plain")
        ops.test("NormDispIncr", p.newton_tolerance * self._length_scale,
                 p.newton_max_iterations, 0)
        ops.algorithm("Newton")
        ops.integrator("HHT", 1.0 + p.hht_alpha)
        ops.analysis("Transient")

    def _section(self, what: str, e: int, tag: int) -> int:
        """Section ``tag`` of element ``e``; returns the number of integration points."""
        m = self.model
        E, G, A = float(m.E[e]), float(m.G[e]), float(m.A[e])
        Iy, Iz, J = float(m.Iy[e]), float(m.Iz[e]), float(m.J[e])
        if not self.params.plasticity:
            self._call(what, ops.section, "Elastic", tag, E, A, Iz, Iy, G, J,
                       float(m.Asy[e]) / A, float(m.Asz[e]) / A)
            return 3
        sy = float(m.yield_stress[e])
        base = 6 * tag
        springs = (("P", "Steel01", A * sy, E * A, _HARDENING),
                   ("Mz", "Steel01", float(m.Zpz[e]) * sy, E * Iz, _HARDENING),
                   ("My", "Steel01", float(m.Zpy[e]) * sy, E * Iy, _HARDENING),
                   ("Vy", "Elastic", G * float(m.Asy[e])), ("Vz", "Elastic", G * float(m.Asz[e])),
                   ("T", "Elastic", G * J))
        args = []
        for k, (code, kind, *values) in enumerate(springs):
            self._call(what, ops.uniaxialMaterial, kind, base + k, *values)
            args += [base + k, code]
        self._call(what, ops.section, "Aggregator", tag, *args)
        return 5

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        self._build()
        n = self.model.n_nodes
        self._time = 0.0
        self._disp = np.zeros((n, 6))          # OpenSees DOFs (rotations: accumulated spins)
        self._vel = np.zeros((n, 6))
        self._R = np.tile(np.eye(3), (n, 1, 1))
        self._rotvec = np.zeros((n, 3))
        self._pending = False
        self.commit()

    def _read(self, fn) -> np.ndarray:
        return np.array([fn(row + 1) for row in range(self.model.n_nodes)], dtype=float)

    def _check_owner(self) -> None:
        if (len(ops.getNodeTags()) != self.model.n_nodes
                or abs(ops.getTime() - self._time) > 1e-9 * max(1.0, abs(self._time))):
            raise RuntimeError("opensees: this process's OpenSees model was replaced (another "
                               "OpenSeesSolver was built?); OpenSees keeps one model per "
                               "process, so run each OpenSeesSolver in its own process")

    def step(self, t_next: float, external: np.ndarray) -> StepReport:
        self._check_owner()
        h = float(t_next) - self._time
        if not h > 0.0:
            raise ValueError(f"structure.dt: t_next {t_next} is not after the current time "
                             f"{self._time}")
        external = np.asarray(external, dtype=float)
        if external.shape != (self.model.n_nodes, 6):
            raise ValueError(f"external: expected shape ({self.model.n_nodes}, 6), "
                             f"got {external.shape}")
        load = external + self.model.external_loads(t_next) + self._weight
        ops.remove("loadPattern", _PATTERN)
        ops.pattern("Plain", _PATTERN, _SERIES)
        for row in np.flatnonzero(np.any(load != 0.0, axis=1)):
            ops.load(int(row) + 1, *map(float, load[row]))
        pos = os.path.getsize(self._log)
        rc = ops.analyze(1, h)
        iters = ops.testIter()
        norms = np.asarray(ops.testNorm()[:max(iters, 1)]) / self._length_scale
        if rc != 0:
            ops.setTime(self._time)
            raise StructureDivergence(
                f"opensees: step to t = {t_next:.6g} s did not converge in {iters} Newton "
                f"iterations (relative displacement increments {norms.tolist()}): "
                f"{self._log_since(pos) or 'no message'}", residuals=norms)
        disp = self._read(ops.nodeDisp)
        spin = disp[:, 3:] - self._disp[:, 3:]
        self._R = np.einsum("nij,njk->nik", rotation_matrices(spin), self._R)
        self._rotvec = continuous_rotation_vectors(rotation_vectors(self._R), self._rotvec)
        self._disp, self._vel = disp, self._read(ops.nodeVel)
        self._time = float(t_next)
        ops.setTime(self._time)                  # no drift of OpenSees' summed time steps
        self._pending = True
        return StepReport(iterations=int(iters), residual=float(norms[-1]))

    def commit(self) -> None:
        self._committed = dict(time=self._time, disp=self._disp.copy(), vel=self._vel.copy(),
                               acc=self._read(ops.nodeAccel), R=self._R.copy(),
                               rotvec=self._rotvec.copy())
        self._pending = False

    def revert(self) -> None:
        """Back to the last commit: rebuild the model and load the committed state into it.

        OpenSees commits inside ``analyze`` and its co-rotational transformation keeps nodal
        triads of its own, so the model is rebuilt and the committed displacements (rotation
        DOFs = rotation vectors, which a fresh transformation composes onto its reference
        triads), velocities, accelerations and time are set as its committed state.
        """
        if not self._pending:
            return
        if self.params.plasticity:
            raise RuntimeError("structure.plasticity: the opensees solver cannot revert a step "
                               "of a plastic model (OpenSees commits the hinge state inside "
                               "analyze); commit every step")
        c = self._committed
        if self.params.geometric_nonlinearity:     # a Linear transformation adds rotations up
            c["disp"][:, 3:] = c["rotvec"]
        self._build()
        for key, setter in (("disp", ops.setNodeDisp), ("vel", ops.setNodeVel),
                            ("acc", ops.setNodeAccel)):
            for row in range(self.model.n_nodes):
                for dof in range(6):
                    setter(row + 1, dof + 1, float(c[key][row, dof]), "-commit")
        ops.setTime(c["time"])
        ops.domainChange()
        self._time, self._disp, self._vel = c["time"], c["disp"].copy(), c["vel"].copy()
        self._R, self._rotvec = c["R"].copy(), c["rotvec"].copy()
        self._pending = False

    # ------------------------------------------------------------------ kinematics
    def displacements(self) -> np.ndarray:
        out = self._disp.copy()
        out[:, 3:] = self._rotvec
        return out

    def velocities(self) -> np.ndarray:
        return self._vel.copy()

    def _current_nodes(self) -> np.ndarray:
        return self.model.nodes + self._disp[:, :3]

    def element_axial_strain(self) -> np.ndarray:
        x = self._current_nodes()
        chord = np.linalg.norm(x[self.elements[:, 1]] - x[self.elements[:, 0]], axis=1)
        return chord / self.model.element_lengths() - 1.0

    def element_frames(self) -> np.ndarray:
        x = self._current_nodes()
        return midpoint_triads(x[self.elements[:, 1]] - x[self.elements[:, 0]],
                               self._R[self.elements[:, 0]], self._R[self.elements[:, 1]],
                               self._triads0)

    def state_fields(self) -> dict[str, np.ndarray]:
        """``basic_force`` (n_elem, 6): N, Mz_A, Mz_B, My_A, My_B, T of each element."""
        forces = [ops.eleResponse(e + 1, "basicForce") for e in range(self.model.n_elements)]
        return {"basic_force": np.array(forces, dtype=float).reshape(-1, 6)}


def _remove(path: str) -> None:
    try:
        os.remove(path)
    except OSError:
        pass
