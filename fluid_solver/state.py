"""The fluid's state between steps: everything the next step reads, and nothing it recomputes.

``FluidSolver.commit()`` keeps a copy of it, ``revert()`` goes back to that copy and ``reset()``
to the initial one (the protocol of the beam solvers, structure_solver/interface.py);
``to_dict()`` / ``FluidState.from_dict()`` write and read it for a checkpoint.  Rows are
the fluid particles, then the solid particles of the PMS coupling (``kind`` 0 / 1); the fluid
rows are re-sorted by neighbour cell (``ids`` follows them).
"""
from __future__ import annotations

import copy
import dataclasses
import pickle
from dataclasses import dataclass

import numpy as np


@dataclass(eq=False)
class FluidState:
    x: np.ndarray            # (n, dim) positions
    v: np.ndarray            # (n, dim) velocities (solids: set by move_solids, eq 28)
    p: np.ndarray            # (n,) pressure of the last step
    vol: np.ndarray          # (n,) particle volumes (solids: eqs 35-39)
    mass: np.ndarray         # (n,) rho0 vol
    rho: np.ndarray          # (n,) rho0 x number density at the last step's start positions
    kind: np.ndarray         # (n,) int8: 0 fluid, 1 solid
    ids: np.ndarray          # (n,) particle id of each row
    kappa: np.ndarray        # (n_solid,) solid volume ratio V / V0 (eqs 35-39)
    solid_force: np.ndarray  # (n_solid, dim) fluid force on each solid particle (eq 30)
    p_prev: np.ndarray | None   # the pressure of the step before (warm_start = extrapolated)
    dt_prev: float           # that step's dt
    time: float
    step_index: int          # (sub-)steps taken
    dt: float                # the last step's dt
    safety_net_events: int   # particles put back behind a wall, so far
    wall_clamp_events: int   # particles moved back to the wall clearance, so far
    precond: object          # the lagged PPE preconditioner (pressure.LaggedPreconditioner)
    volume_pairs: object     # the cached same-member pairs of eq 36 (solids.SameMemberPairs)

    def copy(self) -> FluidState:
        """A copy that later steps cannot change: arrays copied; the preconditioner and the
        pair cache copied shallowly (a step replaces their parts, it never edits them), so
        that a step replayed from the copy repeats bit for bit."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = (v.copy() if isinstance(v, np.ndarray)
                           else copy.copy(v) if f.name in ("precond", "volume_pairs") else v)
        return FluidState(**out)

    def to_dict(self) -> dict:
        """The state as numpy arrays and Python scalars (a checkpoint).  The preconditioner
        and the pair cache are objects of numpy and scipy arrays: they go as pickled bytes,
        so that a restarted step reuses the same lagged AMG hierarchy and repeats bit for bit.
        A one-level hierarchy (a direct solve, rebuilt every step anyway) holds a SuperLU
        factor, which does not pickle: it goes as no hierarchy, which takes the same path."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("precond", "volume_pairs"):
                if f.name == "precond" and getattr(v, "_H", None) is not None and \
                        getattr(v._H, "P0", 1) is None:
                    v = copy.copy(v)
                    v._H = None
                try:
                    v = pickle.dumps(v, protocol=pickle.HIGHEST_PROTOCOL)
                except (TypeError, AttributeError, pickle.PicklingError) as e:
                    raise ValueError(f"checkpoint: the fluid's {f.name} cannot be saved "
                                     f"({type(e).__name__}: {e}); with "
                                     f"fluid.pressure_solver.preconditioner = 'pyamg' a run "
                                     f"cannot be checkpointed, use 'amg'") from None
            elif isinstance(v, np.ndarray):
                v = v.copy()
            elif isinstance(v, np.generic):
                v = v.item()
            out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, d: dict, like: FluidState) -> FluidState:
        """The state of ``to_dict()``; ``like`` (the solver's initial state, built from the
        same scene) gives each array's shape and dtype, which must match but for the rows of
        the fluid particles, whose count a wall may change (none does today)."""
        names = [f.name for f in dataclasses.fields(cls)]
        if sorted(d) != sorted(names):
            raise ValueError(f"fluid checkpoint: expected the FluidState fields {sorted(names)}, "
                             f"got {sorted(d)}")
        out = {}
        for k in names:
            v, ref = d[k], getattr(like, k)
            if k in ("precond", "volume_pairs"):
                v = pickle.loads(bytes(v))
            elif isinstance(ref, np.ndarray) or isinstance(v, np.ndarray):
                v = np.array(v, copy=True)
                if isinstance(ref, np.ndarray) and (v.dtype != ref.dtype
                                                    or v.shape[1:] != ref.shape[1:]):
                    raise ValueError(f"fluid checkpoint: {k} is {v.dtype}{v.shape}, this scene "
                                     f"has {ref.dtype}{ref.shape}")
            out[k] = v
        return cls(**out)
