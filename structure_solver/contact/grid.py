"""Broad phase: a hashed cell grid of cell size ``spacing`` filled by a counting sort.

Every particle goes to the cell ``floor(x / spacing)``; the cell's integer coordinates are
hashed into a table of a power of two >= 2 n buckets (no bounding box: bodies may drift
metres apart).  ``starts[h]:starts[h+1]`` of ``order`` are the particles of bucket h; a
particle is a candidate neighbour of cell c only when its own cell is c, so two cells sharing
a bucket never count a pair twice.  Two contact particles touch only within ``spacing``, so
the 3^dim cells around a particle hold every partner.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def cell_hash(c0, c1, c2, mask):
    """Bucket of integer cell (c0, c1, c2) (the primes of Teschner et al. 2003)."""
    return ((c0 * 73856093) ^ (c1 * 19349663) ^ (c2 * 83492791)) & mask


@njit(cache=True)
def bin_particles(x, inv_cell, mask, cell, starts, order):
    """Counting sort of the particles into hashed cells: fills cell (n, 3), starts
    (mask + 2,) and order (n,)."""
    n = x.shape[0]
    nb = mask + 1
    counts = np.zeros(nb + 1, dtype=np.int64)
    bucket = np.empty(n, dtype=np.int64)
    for i in range(n):
        for a in range(3):
            cell[i, a] = np.int64(np.floor(x[i, a] * inv_cell))
        h = cell_hash(cell[i, 0], cell[i, 1], cell[i, 2], mask)
        bucket[i] = h
        counts[h + 1] += 1
    for h in range(nb):
        counts[h + 1] += counts[h]
    starts[:] = counts
    for i in range(n):
        h = bucket[i]
        order[counts[h]] = i
        counts[h] += 1


class CellGrid:
    """Storage for ``bin_particles`` sized for n particles."""

    def __init__(self, n: int, cell: float):
        size = 1
        while size < 2 * max(n, 1):
            size *= 2
        self.mask = size - 1
        self.inv_cell = 1.0 / cell
        self.cell = np.zeros((n, 3), dtype=np.int64)
        self.starts = np.zeros(size + 1, dtype=np.int64)
        self.order = np.zeros(n, dtype=np.int64)

    def fill(self, x: np.ndarray) -> None:
        bin_particles(x, self.inv_cell, self.mask, self.cell, self.starts, self.order)
