"""FluidSolver: stabilised ISPH (eqs 2-4) with IERP walls and OPS shifting; with solid
particles, PMS steps 1-4 of the coupling (METHOD.md sections 1 and 3).

``advance()`` runs the stages of scheme.py in order (neighbours, support geometry, viscous
predictor, pressure Poisson, corrector, shifting, member contact), then the safety net and the
blow-up checks.
Solid particles (``SolidParticles``) follow the fluid particles in every array; their velocity
and position are set by ``move_solids`` (PMS step 6 output, eqs 28, 35-39).  The state between
steps is a ``state.FluidState``; ``commit()``, ``revert()`` and ``reset()`` keep, restore and
rewind it, as the beam solvers do.
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numba
import numpy as np

from . import monitors, scheme
from .checks import FluidBlowUp, check_finite, check_new_state
from .free_surface import SPARSE_EIGENVALUE, UMBRELLA_EIGENVALUE  # noqa: F401  (re-exported)
from .geometry import reference_number_density
from .kernel import kernel_code, support_radius
from .laplacian import laplacian_code
from .particles import build_lattice
from .pressure import LaggedPreconditioner
from .solids import (VOLUME_PAIR_SKIN, SameMemberPairs, SolidParticles, overlapping_fluid,
                     renormalise_per_element, volume_ratio_increment)
from .state import FluidState
from .timestep import MAX_COURANT, member_contact_limit
from .validation import check_scene_dt, fluid_height, preflight, validate  # noqa: F401  (preflight: the loader's)
from .walls import WallSet
from .workspace import Workspace

#: splashes may rise at this many times the flow speed scale (see FluidSolver._domain_box;
#: docs/decisions.md "fluid_solver.solver.SPLASH_SPEED_FACTOR")
SPLASH_SPEED_FACTOR = 3.0


@dataclass(frozen=True)
class FluidStepReport:
    """What one ``advance()`` did."""
    dt: float
    ppe_iterations: int
    ppe_residual: float
    n_surface: int
    morris_rows: int = 0                           # Laplacian rows given the Morris weights
    contacts: int = 0                              # fluid-solid contacts resolved (stage 7)
    timings: dict = field(default_factory=dict)   # seconds per stage


def _state_attribute(name):
    """A FluidSolver attribute that is a field of its state (``solver.x`` is ``solver.state.x``)."""
    def get(self):
        return getattr(self.state, name)

    def put(self, value):
        setattr(self.state, name, value)
    return property(get, put, doc=f"``state.{name}`` (state.FluidState)")


class FluidSolver:
    """Stabilised ISPH fluid with IERP walls; see the module docstring for the step."""

    def __init__(self, *, params, dimension, gravity, dt, solids: SolidParticles | None = None):
        validate(params, dimension, gravity, dt)
        if params.threads > 0:
            numba.set_num_threads(min(params.threads, numba.config.NUMBA_NUM_THREADS))
        self.params = params
        self.dimension = dim = int(dimension)
        self.gravity = np.asarray(gravity, dtype=float)
        self.dt_max = float(dt)
        self.dx = params.dx
        self.h = params.h_over_dx * params.dx
        self.kernel_kind = kernel_code(params.kernel)
        self.radius = support_radius(self.kernel_kind, self.h)
        lat = build_lattice(params, dim, self.gravity)
        x, v, p = lat.x, lat.v, lat.p
        self.removed_overlapping = 0
        self.solids = solids
        if solids is not None and solids.n:
            if solids.x0.shape[1] != dim:
                raise ValueError(f"solids.x0: expected {dim} coordinates per particle")
            drop = overlapping_fluid(x, self.dx, solids.x0, solids.volume0)
            self.removed_overlapping = int(drop.sum())
            x, v, p = x[~drop], v[~drop], p[~drop]
        self.n_fluid = nf = len(x)
        self.n_solid = ns = solids.n if solids is not None else 0
        walls = WallSet(params=params, dimension=dim, radius=self.radius, gravity=self.gravity,
                        x_fluid=x)
        walls.check_initial_fluid(x)
        self.walls = walls
        self.periodic = None if params.periodic is None else tuple(bool(b) for b in params.periodic)
        self.setup = scheme.Setup(
            params=params, dim=dim, gravity=self.gravity, dx=self.dx, h=self.h,
            radius=self.radius, kernel=self.kernel_kind, laplacian=laplacian_code(params.laplacian),
            n_ref=reference_number_density(self.dx, self.h, dim, self.kernel_kind), walls=walls,
            periodic=self.periodic, dt_max=self.dt_max,
            dt_members=self._members_dt_limit(x) if ns else math.inf)
        vol = np.concatenate([np.full(nf, lat.volume),
                              solids.volume0 if ns else np.empty(0)]).astype(float)
        self.state = FluidState(
            x=np.concatenate([x, solids.x0 if ns else np.empty((0, dim))]).astype(float),
            v=np.concatenate([v, np.zeros((ns, dim))]), p=np.concatenate([p, np.zeros(ns)]),
            vol=vol, mass=params.rho0 * vol,
            rho=np.full(nf + ns, params.rho0),
            kind=np.concatenate([np.zeros(nf, np.int8), np.ones(ns, np.int8)]),
            ids=np.arange(nf + ns), kappa=np.ones(ns), solid_force=np.zeros((ns, dim)),
            p_prev=None, dt_prev=float(dt), time=0.0, step_index=0, dt=float(dt),
            safety_net_events=0, wall_clamp_events=0,
            precond=LaggedPreconditioner(params.pressure_solver.preconditioner),
            volume_pairs=None)
        self._ws = Workspace()          # pair arrays reused from step to step
        self._domain = self._domain_box(x, v)
        check_scene_dt(params, self.gravity, self.dt_max, x, v, members=ns > 0)
        self._initial = self.state.copy()
        self._committed = self._initial

    x = _state_attribute("x")
    v = _state_attribute("v")
    p = _state_attribute("p")
    vol = _state_attribute("vol")
    mass = _state_attribute("mass")
    rho = _state_attribute("rho")
    kind = _state_attribute("kind")
    ids = _state_attribute("ids")
    time = _state_attribute("time")
    step_index = _state_attribute("step_index")
    dt = _state_attribute("dt")
    safety_net_events = _state_attribute("safety_net_events")
    wall_clamp_events = _state_attribute("wall_clamp_events")

    def _members_dt_limit(self, x_fluid):
        """The members' contact limit on dt from the initial fluid (timestep.py)."""
        if not self.params.member_contact.enabled:
            return math.inf
        return member_contact_limit(dx=self.dx, gravity=self.gravity,
                                    height=fluid_height(self.params, self.gravity, x_fluid),
                                    distance=self.params.member_contact.distance)

    # ------------------------------------------------------------------ state protocol
    def commit(self) -> None:
        """Keep the current state: ``revert()`` comes back to it."""
        self._committed = self.state.copy()

    def revert(self) -> None:
        """Back to the state of the last ``commit()`` (the initial state if none); steps
        taken from there repeat bit for bit."""
        self.state = self._committed.copy()

    def reset(self) -> None:
        """Back to the initial state (the committed state too)."""
        self.state = self._initial.copy()
        self._committed = self._initial

    def load_state(self, state: dict) -> None:
        """Continue from ``state``, a ``FluidState.to_dict()`` of a solver of the same scene
        (a checkpoint): it becomes the current and the committed state."""
        self.state = FluidState.from_dict(state, like=self._initial)
        self._committed = self.state.copy()

    # ------------------------------------------------------------------ geometry
    def _domain_box(self, x_fluid, v_fluid):
        """Box a particle must never leave: tank, or walls + fluid, enlarged by its own size, and
        against gravity by the rise of a splash, (SPLASH_SPEED_FACTOR v)^2 / 2g, v the larger of
        the Ritter front speed 2 sqrt(g H) (H the fluid's height) and the initial speed.

        Above an open top no wall acts, and wall impacts throw thin jets up at about twice the
        incoming speed; docs/decisions.md "fluid_solver.solver.SPLASH_SPEED_FACTOR"."""
        pts = [x_fluid]
        if self.params.tank is not None:
            pts.append(np.array([self.params.tank.lower, self.params.tank.upper], dtype=float))
        for w in self.params.walls:
            pts.append(np.asarray(w.points, dtype=float))
        allp = np.concatenate(pts)
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        size = hi - lo
        lo, hi = lo - size, hi + size
        g = float(np.linalg.norm(self.gravity))
        if g > 0.0 and len(x_fluid):
            up = -self.gravity / g
            height = float(np.ptp(x_fluid @ up)) + self.dx
            v = max(2.0 * np.sqrt(g * height), float(np.sqrt(np.max(np.sum(v_fluid ** 2, axis=1)))))
            top = x_fluid + (SPLASH_SPEED_FACTOR * v) ** 2 / (2.0 * g) * up
            lo, hi = np.minimum(lo, top.min(axis=0)), np.maximum(hi, top.max(axis=0))
        return lo, hi


    # ------------------------------------------------------------------ the step
    def advance(self, on_solid_forces=None, until=None) -> FluidStepReport:
        """One projection step (eqs 2-4) + shifting; PMS steps 1-4 when there are solids.

        ``until``: a time the step must not pass; the step is shortened so that repeated calls
        land on it exactly (timestep.landing_step).  ``on_solid_forces(t_end)``, if given, is
        called as soon as the fluid force on the solid particles (eq 30 and the contact's) is
        known, after the member contact and before the safety net and the checks, which change
        neither the forces nor the solid positions: a coupled run publishes the loads (PMS
        step 5) from there."""
        S, st, ws, nf = self.setup, self.state, self._ws, self.n_fluid
        clock = _Clock()
        self._check_finite("state at the start of the step", st.x, st.v)
        sup = scheme.find_neighbours(S, st, nf, ws)
        dt, t_end = scheme.choose_dt(S, st, until)
        clock.lap("neighbours")
        sg = scheme.support_geometry(S, st, sup, ws)
        pred = scheme.viscous_predictor(S, st, sup, sg, dt)
        clock.lap("operators")
        system = scheme.ppe_system(S, st, sup, sg, pred, dt, ws)
        self._check_finite("PPE source term (eq 4)", system.source[:, None])
        clock.lap("assembly")
        try:
            pres = scheme.pressure_poisson(S, st, system, dt, ws)
        except RuntimeError as e:
            raise FluidBlowUp(f"{self._step_label()}: pressure solve failed: {e}") from e
        clock.lap("solve")
        new = scheme.corrector(S, st, sup, sg, pred, pres, dt)
        clock.lap("operators")
        scheme.shift(S, sup, sg, pres, new, dt)
        clock.lap("shifting")
        contact = scheme.member_contact(S, st, sup, new, dt)
        clock.lap("contact")
        st.solid_force = new.solid_force
        if on_solid_forces is not None:
            self._check_finite("fluid force on the solid particles (eq 30)", new.solid_force,
                               offset=nf)
            on_solid_forces(t_end)
        self._finish_step(new, pres.p, dt, t_end, sg.geo.number_density)
        return FluidStepReport(dt=dt, ppe_iterations=pres.iterations,
                               ppe_residual=pres.residual, n_surface=int(sg.surface[:nf].sum()),
                               morris_rows=sg.laplacian.morris_rows, timings=clock.total(),
                               contacts=0 if contact is None else contact.pairs)

    def _finish_step(self, new, p_new, dt, t_end, number_density):
        """The safety net (particles put back behind a wall are counted), the blow-up checks,
        and the new state."""
        st, nf = self.state, self.n_fluid
        crossed, clamped = self.walls.safety_net(st.x[:nf], new.x[:nf], new.v[:nf])
        st.safety_net_events += crossed
        st.wall_clamp_events += clamped
        per = self.setup.periodic_axes
        check_new_state(new.x, st.x, new.v, p_new, dt=dt, h=self.h, max_courant=MAX_COURANT,
                        domain=self._domain, periodic_axes=per, step=self._step_label(),
                        label=self._particle_label)
        if per.any():
            T = self.params.tank
            low = np.asarray(T.lower)[per]
            new.x[:, per] = low + np.mod(new.x[:, per] - low, (np.asarray(T.upper)[per] - low))
        st.p_prev, st.dt_prev = st.p, dt
        st.x, st.v, st.p = new.x, new.v, p_new
        st.rho = self.params.rho0 * number_density / self.setup.n_ref
        st.time = t_end
        st.step_index += 1
        st.dt = dt

    def _check_finite(self, what, *arrays, offset=0):
        check_finite(what, arrays, step=self._step_label(), label=self._particle_label,
                     x=self.state.x, v=self.state.v, offset=offset)

    def _particle_label(self, i):
        """'particle ID' of storage row i, by its id (the output's ``id``), not its row, which
        the cell sort changes; a solid particle also names its member and element:
        the structure moves it (move_solids), so a blow-up there is the structure's motion."""
        if i < self.n_fluid:
            return f"particle {self.state.ids[i]}"
        k = i - self.n_fluid
        return (f"solid particle {self.state.ids[i]} (member {self.solids.member[k]}, element "
                f"{self.solids.element[k]}: placed by the structure's motion)")

    def _step_label(self):
        """'step N (t = T s)' of the step being taken: N counts the fluid's (sub-)steps from 0,
        T is the time it starts at."""
        return f"step {self.state.step_index} (t = {self.state.time:.6g} s)"

    # ------------------------------------------------------------------ solids (PMS)
    def solid_particle_forces(self):
        """Fluid force on each solid particle, f_i = m_i (<nu lap v>_i - <grad p>_i / rho) (eq 30)."""
        return self.state.solid_force.copy()

    def solid_positions(self):
        return self.state.x[self.n_fluid:].copy()

    def move_solids(self, du, velocity, element_strain=None, volume_correction=True):
        """x += du, v = velocity for solid particles (eq 28); volumes from the incremental
        deformation gradient (eq 35, eq 36), accumulated (eq 37, eq 38) and renormalised per
        element (eq 39)."""
        nf, ns, dim = self.n_fluid, self.n_solid, self.dimension
        du = np.asarray(du, dtype=float).reshape(ns, dim)
        vel = np.asarray(velocity, dtype=float).reshape(ns, dim)
        if ns == 0:
            return
        self._check_solid_motion(du)
        if volume_correction:
            xs = self.x[nf:]
            pairs = self.state.volume_pairs    # eq 36's same-member pair topology, cached
            if pairs is None:
                pairs = self.state.volume_pairs = SameMemberPairs(
                    self.solids.member, self.radius, skin=VOLUME_PAIR_SKIN * self.h)
            det = volume_ratio_increment(xs, du, self.vol[nf:], self.solids.member, h=self.h,
                                         radius=self.radius, kind=self.kernel_kind, pairs=pairs)
            self.state.kappa = self.state.kappa * det          # eq 38
            if element_strain is not None:
                self.state.kappa = renormalise_per_element(self.state.kappa, self.solids.element,
                                                      np.asarray(element_strain, dtype=float))
            self.vol[nf:] = self.state.kappa * self.solids.volume0     # eq 37
            self.mass[nf:] = self.params.rho0 * self.vol[nf:]
        self.x[nf:] += du
        self.v[nf:] = vel

    def _check_solid_motion(self, du):
        """The structure's motion of the solid particles (move_solids) must be finite, keep
        them in the fluid domain and move none by more than MAX_COURANT h per coupling step
        (the fluid's own bound per step): a member flung metres in one step is reported here,
        naming the member, not later as a fluid particle leaving the domain."""
        nf = self.n_fluid
        d = np.sqrt(np.sum(du * du, axis=1))
        x_new = self.x[nf:] + du
        lo, hi = self._domain
        per = self.setup.periodic_axes
        outside = np.any(((x_new < lo) | (x_new > hi)) & ~per, axis=1)
        where = f"{self._step_label()}: the structure's motion"
        if not np.all(np.isfinite(d)):
            k = int(np.flatnonzero(~np.isfinite(d))[0])
            raise FluidBlowUp(f"{where} of {self._particle_label(nf + k)} is not finite")
        if outside.any():
            k = int(np.flatnonzero(outside)[0])
            raise FluidBlowUp(f"{where} takes {self._particle_label(nf + k)} out of the fluid "
                              f"domain [{lo.tolist()}, {hi.tolist()}], to x={x_new[k].tolist()} "
                              f"(displacement {d[k]:.3g} m in one coupling step)")
        k = int(np.argmax(d))
        if d[k] > MAX_COURANT * self.h:
            raise FluidBlowUp(f"{where} moves {self._particle_label(nf + k)} by {d[k]:.3g} m > "
                              f"{MAX_COURANT:g} h = {MAX_COURANT * self.h:.3g} m in one coupling "
                              f"step: lower scene.dt, check the structure's loads, or, for a "
                              f"member much lighter than the fluid, the explicit exchange's "
                              f"added-mass instability (warned before the run)")

    # ------------------------------------------------------------------ output
    @property
    def preconditioner_builds(self) -> int:
        """AMG hierarchies built so far for the PPE (reused over the steps in between,
        pressure.LaggedPreconditioner)."""
        return self.state.precond.builds

    def fields(self):
        """The particle fields of an output frame.  ``rho`` is the number-density estimate
        rho0 n_i / n_ref of the step's start positions (the step needs n_i there, before it
        moves the particles), so it lags ``x`` by one step: a pass of its own over the new
        pairs would cost a neighbour search per frame."""
        st = self.state
        return {"x": st.x.copy(), "v": st.v.copy(), "p": st.p.copy(), "rho": st.rho.copy(),
                "vol": st.vol.copy(), "kind": st.kind.copy(), "id": st.ids.copy()}

    def monitor(self, kind, **options):
        return monitors.evaluate(self, kind, **options)


class _Clock:
    """Seconds per stage of a step (FluidStepReport.timings); a name given twice adds up."""

    def __init__(self):
        self.t0 = self.t = _time.perf_counter()
        self.seconds = {}

    def lap(self, name):
        t = _time.perf_counter()
        self.seconds[name] = self.seconds.get(name, 0.0) + t - self.t
        self.t = t

    def total(self):
        return {**self.seconds, "total": _time.perf_counter() - self.t0}
