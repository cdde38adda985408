"""Contact input checks run before any process starts (``coupling.config``'s preflight).

The parameter ranges are the table's metadata and the stiffness against the structure dt is
checked by ``ContactModel``; here: no free body (a group of joined members none of whose
nodes has a fixed translation) may start overlapping another member or a wall.  A supported
frame may (a column standing on the floor it is fixed to).
"""
from __future__ import annotations

import numpy as np

from .model import ContactModel
from .particles import joined_members


def free_members(model) -> np.ndarray:
    """(n_members,) bool: the member belongs to a group of joined members with no node whose
    translation is fixed (a free body)."""
    joined = joined_members(model)
    n = joined.shape[0]
    group = np.arange(n)
    for i in range(n):                      # components of the 'joined' graph
        for j in np.flatnonzero(joined[i]):
            a, b = group[i], group[j]
            if a != b:
                group[group == b] = a
    trans = model.fixed[:, :model.dimension].any(axis=1)
    supported_member = np.zeros(n, dtype=bool)
    for k, mid in enumerate(model.member_ids):
        rows = model.elements[model.member_elements(mid)].ravel()
        supported_member[k] = trans[rows].any()
    supported_group = {int(group[k]) for k in np.flatnonzero(supported_member)}
    return np.array([int(group[k]) not in supported_group for k in range(n)], dtype=bool)


#: an initial overlap below this fraction of the spacing counts as touching (coordinates
#: like 0.03 - 0.025 leave 1e-16 of rounding)
TOUCHING = 1e-9


def check_initial_overlap(contact: ContactModel) -> None:
    """Raise ``ValueError("structure.contact: ...")`` if a free body starts in contact."""
    p = contact.particles
    x = np.ascontiguousarray(p.particles.x0, dtype=float)
    v = np.zeros_like(x)
    contact.grid.fill(x)
    contact._pass(0, x, v, contact.member_mass)
    free = free_members(contact.model)
    # touching is allowed (a block set on the floor): overlaps of rounding size are not
    bad = np.flatnonzero((contact._pen > TOUCHING) & free[p.member_index])
    if bad.size == 0:
        return
    i = int(bad[np.argmax(contact._pen[bad])])
    mid = int(p.particles.member[i])
    d = np.linalg.norm(x - x[i], axis=1)
    near = (d < contact.spacing) & ~contact.joined[p.member_index[i], p.member_index]
    others = sorted({int(m) for m in p.particles.member[near]})
    what = (f"member(s) {others}" if others else "a wall or plane")
    raise ValueError(
        f"structure.contact: free member {mid} starts overlapping {what} by "
        f"{contact._pen[i]:.3g} of the contact spacing {contact.spacing:g} m (at "
        f"{[round(float(c), 6) for c in x[i, :contact.dim]]}); move it at least "
        f"{contact._pen[i] * contact.spacing:.3g} m apart")
