"""ASI-Gauss frame solver: the ``BeamSolver`` behind ``[structure] solver = "asi_gauss"``.

Linear Timoshenko beam elements (``element``) with the co-rotational transformation
(``transformation``), ASI-Gauss integration points and plastic hinges (``section``,
``hinges``), HHT-alpha (``integrator``) solved by Newton-Raphson (``algorithm``) on a sparse
free-DOF system (``assembly``).  Besides the ``BeamSolver`` contract it offers a static
load-controlled path (``static``), natural frequencies (``natural_frequencies``), energies
(``energy``) and initial velocities (``set_initial_velocity``); ``analysis`` computes the first
two through ``tangent_stiffness``, ``mass_matrix``, ``free_dofs``, ``self_weight``,
``load_factor``, ``static_increment`` and ``accept``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..bodies import rigid_body_accelerations
from ..damping import rayleigh_coefficients
from ..interface import BeamSolver, StepReport, StructureDivergence
from ..model import build_frame_model
from ..params import DOFS
from ..rotations import rotation_vectors
from ..stability import dof_names
from .algorithm import newton
from .analysis import StaticResult, natural_frequencies, static_path
from .assembly import build_assembly, scatter_blocks, scatter_vectors
from .checks import check_model, elastic_element_stiffness
from .element import element_mass, element_state
from .hinges import apply_events, end_yield
from .integrator import HHT
from .section import ASI_POINT, fully_plastic, section_stiffness
from .transformation import corotational_kinematics, rotate_nodes


#: most sub-steps a failing step is split into before StructureDivergence propagates
MAX_SUBSTEPS = 16


def _norm(x: np.ndarray) -> float:
    return float(np.sqrt(x @ x))


@dataclass
class FrameState:
    """Everything that ``commit`` / ``revert`` / ``reset`` save and restore."""
    t: float
    load_factor: float
    d: np.ndarray           # (n_dof,) displacements and additive rotation DOFs
    R: np.ndarray           # (n_nodes, 3, 3) nodal rotations
    v: np.ndarray
    a: np.ndarray
    q: np.ndarray           # internal forces at this state
    fd: np.ndarray          # stiffness-proportional damping forces at this state
    F: np.ndarray           # scene loads [[structure.loads]] at t
    s: np.ndarray           # (ne,) integration points
    eps_p: np.ndarray       # (ne, 6)
    hinge: np.ndarray       # (ne,) 0 elastic, -1 hinge at xi=-1, +1 at xi=+1
    broken: np.ndarray      # (ne,) bool
    sigma: np.ndarray       # (ne, 6) section forces
    dl: np.ndarray          # (ne, 7) local deformations
    frames: np.ndarray      # (ne, 3, 3)

    def copy(self) -> "FrameState":
        return FrameState(**{k: (v.copy() if isinstance(v, np.ndarray) else v)
                             for k, v in self.__dict__.items()})


class AsiGaussSolver(BeamSolver):
    """ASI-Gauss beam solver (METHOD.md section 2)."""

    name = "asi_gauss"
    free_bodies = True

    def __init__(self, *, params, dimension: int, gravity, dt: float):
        super().__init__(params=params, dimension=dimension, gravity=gravity, dt=dt)
        p = params
        m = build_frame_model(p, dimension)
        self.model = m
        self.nodes, self.elements, self.element_member = m.nodes, m.elements, m.element_member
        g = np.asarray(gravity, dtype=float).reshape(-1)
        if g.size != dimension:
            raise ValueError(f"scene.gravity: expected {dimension} components, got {g.size}")
        self._g3 = np.zeros(3)
        self._g3[:dimension] = g
        self._hht = HHT(alpha=p.hht_alpha, dt=p.dt if p.dt is not None else dt)
        self._geometric = bool(p.geometric_nonlinearity)
        self._plastic = bool(p.plasticity)
        self._fracture = bool(p.fracture)
        ne, nn = m.n_elements, m.n_nodes
        self._T0 = np.ascontiguousarray(m.element_triads())
        self._L0 = m.element_lengths()
        self._D = section_stiffness(m)
        self._sig0 = fully_plastic(m, p)
        self._asi_s = np.where(m.element_position % 2 == 0, ASI_POINT, -ASI_POINT)
        self._B0 = np.zeros((ne, 7, 12))
        dl, E = np.zeros(7), np.zeros((3, 3))
        for e in range(ne):                                  # once, at construction
            i, j = m.elements[e]
            corotational_kinematics(m.nodes[j] - m.nodes[i], np.zeros(3), np.eye(3), np.eye(3),
                                    self._T0[e], self._L0[e], dl, self._B0[e], E)
        self._asm = build_assembly(m.elements, m.fixed)
        self._free = self._asm.free
        emass = element_mass(L0=self._L0, A=m.A, rho=m.rho, Iy=m.Iy, Iz=m.Iz, T0=self._T0,
                             consistent=p.mass == "consistent")
        self._M_data = self._asm.assemble(emass)
        node_mass = np.zeros(nn)
        np.add.at(node_mass, m.elements.reshape(-1), np.repeat(0.5 * m.rho * m.A * self._L0, 2))
        node_mass += m.point_mass
        pm = np.zeros(6 * nn)
        pm.reshape(nn, 6)[:, :3] = m.point_mass[:, None]
        pm_free = pm[self._free]
        slots = self._asm.diagonal
        self._M_data[slots[pm_free > 0]] += pm_free[pm_free > 0]
        self._M = self._asm.matrix(self._M_data)
        self._K = self._asm.matrix(np.zeros_like(self._M_data))
        self._weight = np.zeros(6 * nn)
        self._weight.reshape(nn, 6)[:, :3] = node_mass[:, None] * self._g3
        self._F_ref = np.zeros(6 * nn)
        for load, row in zip(m.loads, m.load_rows):
            self._F_ref[6 * row + DOFS.index(load.dof)] += load.value
        self._a0, self._a1 = rayleigh_coefficients(p.damping)
        self._Md_data = self._mass_damping_data(m)
        self._Md = self._asm.matrix(self._Md_data)
        Ke = elastic_element_stiffness(self._B0, self._asi_s, self._L0, self._D)
        check_model(m, p, sig0=self._sig0, stiffness=self._asm.matrix(self._asm.assemble(Ke)))
        self._v_start = self.initial_velocities().reshape(-1)
        self._a_rigid = rigid_body_accelerations(p, m, self._M, self._free)
        self._buf = dict(f_int=np.zeros((ne, 12)), f_damp=np.zeros((ne, 12)),
                         Ke=np.zeros((ne, 12, 12)), sigma=np.zeros((ne, 6)),
                         eps_p=np.zeros((ne, 6)), dlam=np.zeros(ne), eps_gen=np.zeros((ne, 6)),
                         dl=np.zeros((ne, 7)), frames=np.zeros((ne, 3, 3)))
        self.reset()

    @classmethod
    def check_input(cls, *, params, dimension: int, gravity, dt: float) -> None:
        """All construction checks (model, damping, mechanisms) by constructing the solver:
        0.2 s for the example scenes, 1 s for 10 000 elements; on a cold numba cache 3 s
        more, compiling only the construction kernels, which the run then loads from cache.
        Not the base class's check: check_model runs the same mechanism test
        (stability.check_mechanism) on this solver's own stiffness, once."""
        cls(params=params, dimension=dimension, gravity=gravity, dt=dt)

    # ---------------------------------------------------------------- element evaluation
    def _evaluate(self, st: FrameState, *, v=None, want_K=False, cK=1.0, cD=0.0, mode=None):
        """Run the element kernel on state ``st`` (velocities ``v``, plastic ``mode`` per
        element, default: return mapping at hinges); returns the buffers."""
        b = self._buf
        if mode is None:
            mode = self._plastic_mode(st)
        nn = self.model.n_nodes
        d6 = st.d.reshape(nn, 6)
        vel = (st.v if v is None else v).reshape(nn, 6)
        element_state(self.model.nodes, np.ascontiguousarray(d6[:, :3]), st.R,
                      np.ascontiguousarray(d6[:, 3:]), vel, self.model.elements, self._T0,
                      self._L0, self._D, st.s, st.eps_p, self._sig0, mode, st.broken,
                      self._B0, self._geometric, self._a1, cK, cD, want_K,
                      b["f_int"], b["f_damp"], b["Ke"], b["sigma"], b["eps_p"], b["dlam"],
                      b["eps_gen"], b["dl"], b["frames"])
        return b

    def _plastic_mode(self, st: FrameState) -> np.ndarray:
        """1 (return mapping) at hinges when plasticity is on, else 0 (``section``)."""
        return ((st.hinge != 0) & self._plastic).astype(np.int64)

    def _vector(self, per_element: np.ndarray) -> np.ndarray:
        out = np.zeros(self._asm.n_dof)
        scatter_vectors(self.model.elements, per_element, out)
        return out

    def _mass_damping_data(self, m):
        """The mass matrix that Rayleigh's a0 M term damps: M without the DOFs of free bodies
        (``[[structure.bodies]]``), whose rigid motion a0 M would brake like a drag on the
        absolute velocity; a body has no DOF coupled to the frame, so this is exact."""
        body = m.node_body if m.node_body is not None else np.full(m.n_nodes, -1)
        keep = (body[self._free // 6] < 0).astype(float)
        M = self._M
        rows = np.repeat(np.arange(M.shape[0]), np.diff(M.indptr))
        return self._M_data * keep[rows] * keep[M.indices]

    def _tangent(self, cM: float, cMd: float = 0.0):
        """Effective tangent on the fixed pattern (one CSR object, data refilled in place):
        cM M + cMd M_d (the mass-proportional damping, ``_mass_damping_data``) + K."""
        K = self._K
        K.data[:] = 0.0 if cM == 0.0 else cM * self._M_data
        if cMd != 0.0:
            K.data += cMd * self._Md_data
        scatter_blocks(self._asm.position, self._buf["Ke"], K.data)
        return K

    def _correct(self, st: FrameState, dx: np.ndarray):
        inc = np.zeros(self._asm.n_dof)
        inc[self._free] = dx
        st.d += inc
        rotate_nodes(st.R, np.ascontiguousarray(inc.reshape(-1, 6)[:, 3:]))

    def _finish(self, st: FrameState, *, dynamic: bool):
        """Events after convergence, then the stored forces of the final state."""
        b = self._buf
        st.sigma, st.dl, st.frames = b["sigma"].copy(), b["dl"].copy(), b["frames"].copy()
        m = self.model
        rep = apply_events(state=st, sigma=st.sigma, eps_p=b["eps_p"], dlam=b["dlam"], dl=st.dl,
                           eps_gen=b["eps_gen"], L0=self._L0, D=self._D, sig0=self._sig0,
                           asi_s=self._asi_s, elements=m.elements,
                           rotation_fixed=m.fixed[:, 3:].all(axis=1), plasticity=self._plastic,
                           fracture=self._fracture, fracture_strain=m.fracture_strain,
                           width_y=m.width_y, width_z=m.width_z)
        changed = rep.formed.size + rep.returned.size + rep.fractured.size
        if changed:
            self._evaluate(st, want_K=False)
            st.sigma = b["sigma"].copy()
        st.q = self._vector(b["f_int"])
        st.fd = self._vector(b["f_damp"]) if dynamic else np.zeros_like(st.q)
        return rep

    # ---------------------------------------------------------------- BeamSolver contract
    def step(self, t_next: float, external: np.ndarray) -> StepReport:
        """One structure step (see ``BeamSolver``).  A step whose Newton iteration fails is
        retried as 2, 4, ... ``MAX_SUBSTEPS`` equal sub-steps (events at each sub-step end,
        scene loads at the sub-step times, ``external`` held); only if every split fails
        does ``StructureDivergence`` propagate."""
        s0 = self._state
        t_next = float(t_next)
        if not t_next > s0.t:
            raise ValueError(f"step: t_next {t_next} must be after the current time {s0.t}")
        ext = np.asarray(external, dtype=float).reshape(-1)
        if ext.size != self._asm.n_dof:
            raise ValueError(f"step: external loads must be (n_nodes, 6) = "
                             f"({self.model.n_nodes}, 6), got {np.shape(external)}")
        n = 1
        while True:
            try:
                st, iterations, residual = s0, 0, 0.0
                for k in range(1, n + 1):
                    t_k = t_next if k == n else s0.t + (t_next - s0.t) * k / n
                    st, res = self._advance(st, t_k, ext)
                    iterations += res.iterations
                    residual = max(residual, res.residual)
                break
            except StructureDivergence as e:
                n *= 2
                if n > MAX_SUBSTEPS:
                    raise StructureDivergence(
                        f"structure step {s0.t:.6g} -> {t_next:.6g} s failed, split into up to "
                        f"{MAX_SUBSTEPS} sub-steps; the last: {e}", residuals=e.residuals) from e
        self._state = st
        self._external = ext.copy()
        return StepReport(iterations=iterations, residual=residual)

    def _advance(self, s0: FrameState, t_next: float, ext: np.ndarray):
        """HHT step from state ``s0`` to ``t_next``: Newton (eq 15) on the alpha-weighted
        residual with the effective tangent of eq 16 (eqs 17-23); returns (state, result)."""
        dt = t_next - s0.t
        hht = self._hht if abs(dt - self._hht.dt) <= 1e-12 * dt else HHT(alpha=self._hht.alpha,
                                                                            dt=dt)
        al, f = hht.alpha, self._free
        F1 = self.model.external_loads(float(t_next)).reshape(-1)
        F_eff = (ext + self._weight + (1.0 + al) * F1 - al * s0.F)[f]
        st = s0.copy()
        M, Md, a0c = self._M, self._Md, self._a0
        old = (a0c * (Md @ s0.v[f]) + s0.fd[f] + s0.q[f]) * al
        cK, cD = 1.0 + al, hht.damping_coefficient * self._a1
        cM, cMd = hht.mass_coefficient, a0c * hht.damping_coefficient
        v1 = np.zeros_like(s0.v)
        a1 = np.zeros_like(s0.a)

        v0f, a0f = s0.v[f], s0.a[f]
        # the loads' own size, not only their sum: a body resting on a contact has
        # ext + weight ~ 0 and its residual would be round-off relative to nothing
        ref0 = max(_norm(F_eff), _norm(old), _norm(ext[f]), _norm(self._weight[f]))
        mode = self._plastic_mode(st)

        def evaluate(want_K, it):
            delta = st.d[f] - s0.d[f]
            a1[f] = hht.acceleration(delta, v0f, a0f)
            v1[f] = hht.velocity(a1[f], v0f, a0f)
            b = self._evaluate(st, v=v1, want_K=want_K, cK=cK, cD=cD, mode=mode)
            q = self._vector(b["f_int"])[f]
            fd = self._vector(b["f_damp"])[f]
            Ma = M @ a1[f]
            inner = fd + q if a0c == 0.0 else fd + q + a0c * (Md @ v1[f])
            r = F_eff - Ma - (1.0 + al) * inner + old
            ref = max(ref0, _norm(Ma), _norm(q), _norm(fd))
            return r, ref, (lambda: self._tangent(cM, cMd)) if want_K else None, _norm(delta)

        res = newton(evaluate=evaluate, correct=lambda dx: self._correct(st, dx),
                     tolerance=self.params.newton_tolerance,
                     max_iterations=self.params.newton_max_iterations,
                     what=f"structure step to t = {t_next:.6g}",
                     where=self._free_dof_name)
        st.v, st.a, st.t, st.F = v1, a1, float(t_next), F1
        self._finish(st, dynamic=True)
        return st, res

    def _free_dof_name(self, i: int) -> str:
        """'node 3 uy' of free DOF i (the order of the residual)."""
        return dof_names(self.model, [self._free[i]])[0]

    def displacements(self) -> np.ndarray:
        d = self._state.d.reshape(-1, 6).copy()
        if self._geometric:
            d[:, 3:] = rotation_vectors(self._state.R)
        return d

    def velocities(self) -> np.ndarray:
        return self._state.v.reshape(-1, 6).copy()

    def element_axial_strain(self) -> np.ndarray:
        return self._state.dl[:, 0] / self._L0

    def element_frames(self) -> np.ndarray:
        return self._state.frames.copy()

    def reactions(self) -> np.ndarray:
        """(n_nodes, 6) support reactions (force of the supports on the frame) at the fixed
        DOFs, zero elsewhere: R = q + f_damp - (F_external + weight + F_scene) there; the
        supported nodes do not move, so no inertia term (their lumped mass is not assembled)."""
        st = self._state
        r = st.q + st.fd - (self._external + self._weight + st.F)
        out = np.zeros_like(r)
        fixed = self.model.fixed.reshape(-1)
        out[fixed] = r[fixed]
        return out.reshape(-1, 6)

    def element_broken(self) -> np.ndarray:
        """(ne,) bool: fractured elements of the current state (``hinges.apply_events``)."""
        return self._state.broken.copy()

    def commit(self) -> None:
        self._saved = self._state.copy()

    def revert(self) -> None:
        self._state = self._saved.copy()

    def reset(self) -> None:
        nn, ne, n_dof = self.model.n_nodes, self.model.n_elements, self._asm.n_dof
        z = np.zeros(n_dof)
        st = FrameState(t=0.0, load_factor=0.0, d=z.copy(), R=np.tile(np.eye(3), (nn, 1, 1)),
                        v=z.copy(), a=z.copy(), q=z.copy(), fd=z.copy(),
                        F=self.model.external_loads(0.0).reshape(-1), s=self._asi_s.copy(),
                        eps_p=np.zeros((ne, 6)), hinge=np.zeros(ne, dtype=np.int64),
                        broken=np.zeros(ne, dtype=bool), sigma=np.zeros((ne, 6)),
                        dl=np.zeros((ne, 7)), frames=self._T0.copy())
        self._state = st
        self._external = np.zeros(n_dof)
        self._state.a[self._free] = self._initial_acceleration(st)
        if self._v_start.any():                  # free bodies' rigid motion at t = 0
            st.v[self._free] = self._v_start[self._free]
            self._evaluate(st)
            st.fd = self._vector(self._buf["f_damp"])
            st.a[self._free] = self._initial_acceleration(st) + self._a_rigid[self._free]
        self._saved = st.copy()

    def state(self) -> dict:
        """The committed FrameState as a dict (BeamSolver.state): the HHT history is its
        d, v, a, q, fd and F; hinges, plastic strains and fractures are s, eps_p, hinge, broken."""
        return {k: (v.copy() if isinstance(v, np.ndarray) else v)
                for k, v in self._saved.__dict__.items()}

    def load_state(self, state: dict) -> None:
        """Continue from ``state()`` of a solver of the same model (BeamSolver.load_state)."""
        want = {f.name for f in dataclasses.fields(FrameState)}
        if set(state) != want:
            raise ValueError(f"load_state: expected the FrameState fields {sorted(want)}, got "
                             f"{sorted(state)}")
        ref = self._saved
        for k in want:
            old, new = getattr(ref, k), state[k]
            if isinstance(old, np.ndarray) and (np.shape(new) != old.shape
                                                or np.asarray(new).dtype != old.dtype):
                raise ValueError(f"load_state: {k} is {np.asarray(new).dtype}{np.shape(new)}, "
                                 f"this model has {old.dtype}{old.shape}")
        st = FrameState(**{k: (np.array(v, copy=True) if isinstance(getattr(ref, k), np.ndarray)
                               else float(v)) for k, v in state.items()})
        self._state = st
        self._saved = st.copy()

    def _initial_acceleration(self, st: FrameState) -> np.ndarray:
        """M a0 = F(0) + weight - q - C v (zero when there is no load at t = 0)."""
        f = self._free
        rhs = (st.F + self._weight - st.q - st.fd)[f] - self._a0 * (self._Md @ st.v[f])
        if not np.any(rhs):
            return np.zeros(self._free.size)
        from scipy.sparse.linalg import spsolve
        a = spsolve(self._M.tocsc(), rhs)
        return np.where(np.isfinite(a), a, 0.0)

    def state_fields(self) -> dict[str, np.ndarray]:
        """Per element: hinge, integration point, fractured, section forces, end yield
        function; with fracture on also the fibre strain of the fracture criterion."""
        st = self._state
        fields = {"hinge": st.hinge.copy(), "integration_point": st.s.copy(),
                  "fractured": st.broken.astype(np.int8),
                  "section_forces": st.sigma.copy(),
                  "end_yield_function": end_yield(st.sigma, st.s, self._L0, self._sig0)
                  if self._plastic else np.full((len(st.s), 2), np.nan)}
        if self._fracture:
            fields["fibre_strain"] = self._fibre_strain(st)
        return fields

    def _fibre_strain(self, st: FrameState) -> np.ndarray:
        """(ne,) extreme-fibre strain at the integration point, the measure that fracture
        compares with ``fracture_strain`` (``hinges``): generalised strains D^-1 sigma + eps_p."""
        eps = st.sigma / self._D + st.eps_p
        m = self.model
        return (np.abs(eps[:, 0]) + np.abs(eps[:, 4]) * 0.5 * m.width_z
                + np.abs(eps[:, 5]) * 0.5 * m.width_y)

    # ---------------------------------------------------------------- extras
    def set_initial_velocity(self, velocity: np.ndarray) -> None:
        """Set (n_nodes, 6) velocities of the current state (fixed DOFs stay zero)."""
        v = np.asarray(velocity, dtype=float).reshape(-1)
        if v.size != self._asm.n_dof:
            raise ValueError(f"velocity: expected ({self.model.n_nodes}, 6), got "
                             f"{np.shape(velocity)}")
        st = self._state
        st.v[:] = 0.0
        st.v[self._free] = v[self._free]
        self._evaluate(st)
        st.fd = self._vector(self._buf["f_damp"])
        self.commit()

    def energy(self) -> tuple[float, float]:
        """(kinetic, elastic strain) energy of the current state."""
        st, f = self._state, self._free
        kin = 0.5 * float(st.v[f] @ (self._M @ st.v[f]))
        live = ~st.broken
        strain = 0.5 * float(np.sum((self._L0[:, None] * st.sigma ** 2 / self._D)[live]))
        return kin, strain

    def strain_energy(self) -> float:
        """Elastic strain energy of the current state (the ``strain_energy`` monitor)."""
        return self.energy()[1]

    def natural_frequencies(self, n: int = 6, modes: bool = False):
        """Lowest ``n`` natural frequencies [Hz] of the current tangent (K_T, M); with
        ``modes`` also the mode shapes (n, n_nodes, 6)."""
        return natural_frequencies(self, n, modes)

    def static(self, load_factor: float, *, steps: int = 10, external=None,
               event_tolerance: float = 1e-3, min_fraction: float = 1e-4) -> StaticResult:
        """Load-controlled static path to ``load_factor`` times the ``[[structure.loads]]``
        values (time functions ignored), plus self-weight and ``external`` (n_nodes, 6)."""
        return static_path(self, load_factor, steps=steps, external=external,
                           event_tolerance=event_tolerance, min_fraction=min_fraction)

    @property
    def free_dofs(self) -> np.ndarray:
        """Indices of the free DOFs into the flat (6 n_nodes,) DOF vector (the rows and
        columns of ``tangent_stiffness`` and ``mass_matrix``)."""
        return self._free.copy()

    @property
    def load_factor(self) -> float:
        """Load factor of the current state (``static``; 0 after ``reset``)."""
        return self._state.load_factor

    def self_weight(self) -> np.ndarray:
        """(n_nodes, 6) nodal gravity loads (lumped element masses and point masses)."""
        return self._weight.reshape(-1, 6).copy()

    def mass_matrix(self):
        """Mass matrix on the free DOFs (sparse CSR, a copy)."""
        return self._M.copy()

    def tangent_stiffness(self):
        """Tangent stiffness K_T on the free DOFs at the current state (sparse CSR, a copy;
        no damping or inertia terms)."""
        self._evaluate(self._state, want_K=True, cK=1.0, cD=0.0)
        return self._tangent(0.0).copy()

    def accept(self, state: FrameState) -> None:
        """Make a trial state from ``static_increment`` the current one and commit it."""
        self._state = state
        self.commit()

    def static_increment(self, lam: float, F_const: np.ndarray):
        """One static Newton solve at load factor ``lam`` from the current state under the
        constant loads ``F_const`` (6 n_nodes,); returns (trial state, NewtonResult,
        EventReport) without installing the trial state (``accept`` does)."""
        f = self._free
        st = self._state.copy()
        st.v[:] = 0.0
        st.a[:] = 0.0
        F = (lam * self._F_ref + F_const)[f]

        mode = self._plastic_mode(st)

        def evaluate(want_K, it):
            b = self._evaluate(st, want_K=want_K, cK=1.0, cD=0.0, mode=mode)
            q = self._vector(b["f_int"])[f]
            return F - q, max(_norm(F), _norm(q)), \
                (lambda: self._tangent(0.0)) if want_K else None, \
                _norm(st.d[f] - self._state.d[f])

        res = newton(evaluate=evaluate, correct=lambda dx: self._correct(st, dx),
                     tolerance=self.params.newton_tolerance,
                     max_iterations=self.params.newton_max_iterations,
                     what=f"static increment to load factor {lam:.6g}",
                     where=self._free_dof_name)
        st.load_factor = lam
        rep = self._finish(st, dynamic=False)
        return st, res, rep
