"""The beam-solver interface: what the structure process (and nothing else) calls.

A beam solver owns a frame model built from ``StructureParams`` and advances it in time.
The structure process drives any solver through these methods only, so a different solver
(``opensees``, a user's class) plugs in by ``[structure] solver = ...`` without any change
on the fluid side.

Contract (SI units, global axes; 2D scenes are plane frames in x-y, DOFs uz, rx, ry fixed):

* ``model`` : the ``FrameModel`` the solver runs (``model.build_frame_model(params,
  dimension)``); the structure process generates and moves the member particles on it.
* ``nodes`` : ``(n_nodes, 3)`` reference coordinates, rows in ``StructureParams.nodes`` order.
* ``elements`` : ``(n_elem, 2)`` int node rows (indices into ``nodes``) of every element,
  ordered member by member; ``element_member`` gives each element's member id.
* ``step(t_next, external)`` advances one structure step ``dt`` to ``t_next`` under the
  external nodal loads ``(n_nodes, 6)`` [Fx Fy Fz Mx My Mz] (fluid forces; the scene's own
  ``[[structure.loads]]`` are added by the solver itself).  The loads are held constant over
  the step.  Raises ``StructureDivergence`` if Newton does not converge.  The step is
  provisional until ``commit()``; ``revert()`` returns to the last committed state.
* ``displacements()`` : ``(n_nodes, 6)`` total displacements and rotation vectors.
* ``velocities()`` : ``(n_nodes, 6)``.
* ``element_axial_strain()`` : ``(n_elem,)`` engineering axial strain of each element's
  chord, used by the member particles' volume renormalisation (eq 39).
* ``element_frames()`` : ``(n_elem, 3, 3)`` current element triads, rows = local x, y, z.
* ``element_broken()`` (optional) : ``(n_elem,)`` bool, the elements fractured so far (for
  good).  The structure process then moves each side of a broken element's member particles
  with its end node, reassigns their fluid loads to an intact element at that node and sends
  the element's strain as 0.  Default: none broken, so a solver without fracture needs nothing.
* ``reset()`` : back to the initial state.
* ``reactions()`` (optional): ``(n_nodes, 6)`` support reactions at the fixed DOFs (force of
  the supports on the frame), zero elsewhere; the ``support_reaction`` and ``base_shear``
  monitors need it.
* ``state()`` / ``load_state(state)`` (optional; needed for ``[output] checkpoint_interval``):
  the committed state as a dict of numpy arrays, Python scalars (float, int, bool, str, None)
  and nested such dicts, and back: after ``load_state(s.state())`` on a solver built from the
  same input, later steps repeat bit for bit.  Everything ``revert()`` would restore goes in
  (displacements, velocities, accelerations, integrator history, hinge, fracture and contact
  state).  ``supports_state()`` says whether a class implements them.
* ``check_input(params=, dimension=, gravity=, dt=)`` (classmethod, optional): the solver's own
  input checks, run by the scene loader before any process starts; raises
  ``ValueError("structure.<key>: ...")``.  It must be cheap (no time stepping, no long
  compilation).  The default runs the checks shared by all solvers: the frame model builds,
  and has no node on no member and no mechanism (``stability.check_mechanism``); a solver
  that overrides it calls it too (``super().check_input(...)``) or runs those checks itself.
* Free bodies (``[[structure.bodies]]``, groups of members without supports): a solver that
  runs them sets ``free_bodies = True`` and starts from ``initial_velocities()`` (a rigid
  motion per body; zero elsewhere), also after ``reset()``; the default ``check_input``
  refuses bodies for a solver that does not.
"""
from __future__ import annotations

import abc
import importlib
from dataclasses import dataclass

import numpy as np

from .bodies import initial_body_velocities
from .model import FrameModel, build_frame_model
from .stability import check_mechanism


class StructureDivergence(RuntimeError):
    """A structure step that did not converge; carries the residual history."""

    def __init__(self, message: str, residuals=()):
        super().__init__(message)
        self.residuals = list(residuals)


@dataclass(frozen=True)
class StepReport:
    """What one ``step`` did: Newton iterations and final relative residual."""
    iterations: int
    residual: float


class BeamSolver(abc.ABC):
    """Base class of every beam solver; see the module docstring for the contract."""

    #: registry name, e.g. "asi_gauss"
    name: str = ""
    #: runs ``[[structure.bodies]]`` (starts them from ``initial_velocities()``)
    free_bodies: bool = False

    def __init__(self, *, params, dimension: int, gravity, dt: float):
        self.params = params
        self.dimension = dimension
        self.gravity = np.asarray(gravity, dtype=float)
        self.dt = dt

    @classmethod
    def check_input(cls, *, params, dimension: int, gravity, dt: float) -> None:
        """Reject input this solver cannot run (see the module docstring); default: the
        shared model checks, since a mechanism is a property of the frame, not of a solver."""
        if params.bodies and not cls.free_bodies:
            raise ValueError(f"structure.bodies: free bodies are not supported by the "
                             f"{cls.name or cls.__name__!r} solver; use solver = 'asi_gauss'")
        check_mechanism(build_frame_model(params, dimension))

    def initial_velocities(self) -> np.ndarray:
        """(n_nodes, 6) velocities at t = 0: each free body's rigid motion
        v0 + omega x (x - x_cm) and omega (``bodies.initial_body_velocities``), zero elsewhere."""
        return initial_body_velocities(self.params, self.model)

    @property
    def model(self) -> FrameModel:
        """The frame model this solver runs.  A solver sets it in its constructor
        (``self.model = build_frame_model(params, dimension)``); one that does not gets that
        model, built on first use."""
        model = getattr(self, "_model", None)
        if model is None:
            model = self._model = build_frame_model(self.params, self.dimension)
        return model

    @model.setter
    def model(self, model: FrameModel) -> None:
        self._model = model

    nodes: np.ndarray
    elements: np.ndarray
    element_member: np.ndarray

    @abc.abstractmethod
    def step(self, t_next: float, external: np.ndarray) -> StepReport: ...

    @abc.abstractmethod
    def displacements(self) -> np.ndarray: ...

    @abc.abstractmethod
    def velocities(self) -> np.ndarray: ...

    @abc.abstractmethod
    def element_axial_strain(self) -> np.ndarray: ...

    @abc.abstractmethod
    def element_frames(self) -> np.ndarray: ...

    @abc.abstractmethod
    def commit(self) -> None: ...

    @abc.abstractmethod
    def revert(self) -> None: ...

    @abc.abstractmethod
    def reset(self) -> None: ...

    def state_fields(self) -> dict[str, np.ndarray]:
        """Extra per-element fields for output (e.g. hinge states); optional."""
        return {}

    def element_broken(self) -> np.ndarray:
        """(n_elem,) bool: the elements fractured so far; optional, default none."""
        return np.zeros(self.model.n_elements, dtype=bool)

    def state(self) -> dict:
        """The committed state for a checkpoint (module docstring); optional."""
        raise NotImplementedError(f"beam solver {type(self).__name__!r} does not implement "
                                  f"state()/load_state()")

    def load_state(self, state: dict) -> None:
        """Continue from ``state`` (a ``state()`` of a solver built from the same input); it
        becomes the committed state too."""
        raise NotImplementedError(f"beam solver {type(self).__name__!r} does not implement "
                                  f"state()/load_state()")

    @classmethod
    def supports_state(cls) -> bool:
        """True when the class overrides both ``state`` and ``load_state`` (checkpoints)."""
        return cls.state is not BeamSolver.state and cls.load_state is not BeamSolver.load_state


_REGISTRY: dict[str, str] = {
    "asi_gauss": "structure_solver.asi_gauss.solver:AsiGaussSolver",
    "opensees": "structure_solver.opensees.solver:OpenSeesSolver",
}


def register(name: str, target: str) -> None:
    """Register a solver class under ``name`` as ``'package.module:ClassName'``."""
    _REGISTRY[name] = target


def solver_class(name: str) -> type[BeamSolver]:
    """Resolve ``[structure] solver``: a registered name or ``'package.module:ClassName'``."""
    target = _REGISTRY.get(name)
    if target is None:
        if ":" not in name:
            raise ValueError(f"solver: unknown beam solver {name!r}; valid choices: "
                             f"{sorted(_REGISTRY)} or an import path 'package.module:ClassName'")
        target = name
    module_name, _, cls_name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        hint = " (install the extra: pip install '.[opensees]')" if name == "opensees" else ""
        raise ValueError(f"solver: cannot import {module_name!r} for beam solver {name!r}: "
                         f"{e}{hint}") from None
    cls = getattr(module, cls_name, None)
    if cls is None or not (isinstance(cls, type) and issubclass(cls, BeamSolver)):
        raise ValueError(f"solver: {target!r} is not a BeamSolver subclass")
    return cls
