"""Fluid forces on member particles -> element nodal forces and torques (METHOD.md eqs 31-34).

The lumping itself lives in ``structure_solver.lumping`` (the contact forces use it too); this
module keeps the coupling's names for it.
"""
from __future__ import annotations

from structure_solver.lumping import assemble_nodal_loads, element_nodal_loads

__all__ = ["assemble_nodal_loads", "element_nodal_loads"]
