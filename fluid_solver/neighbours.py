"""Cell-list neighbour search (numba) producing a CSR neighbour list.

Query particles are the first ``n_query`` rows of ``x``; candidates are *all* rows, so wall ghost
particles appended after the real ones appear as neighbours of real particles but have no rows
of their own.  A particle is never its own neighbour.  Pairs with ``r < radius`` are kept.

Conventions (METHOD.md): ``xij = x_j - x_i`` (minimum image on periodic axes), ``r = |xij|``.
Within a row, neighbours come in cell order (x fastest), then by index: deterministic.

The list stores the neighbour indices and (a copy of) the positions, not the pair vectors:
a pair pass recomputes ``xij`` with ``pair_vector`` from the positions, whose rows the solver
sorts by cell so that the gathers of x_j hit the cache (``NeighbourList.xij`` / ``.r`` still
give the arrays, computed on access, for tests and reference paths).  In 3D the stored xij and
r (and the kernel gradients, operators.KernelGradients) were 56 of the ~70 bytes per pair
that the passes streamed, 10 M pairs at 100k particles.

The grid spans ``[lower, upper]``; it must enclose every row of ``x`` (ghosts included), else
``ValueError`` naming the first offending particle.  On periodic axes the box ``[lower, upper]``
is the period; positions outside it are wrapped for the cell lookup, and the period must be at
least twice the search radius (otherwise the minimum image is ambiguous).

Algorithm: counting sort of the particles into cells of edge >= radius / 2; per query particle,
the number of candidates in its 5^dim cell block (a bound on its neighbours); one branch-free
distance pass over the candidates of the cells that the query's sphere reaches (read
contiguously from cell-sorted positions) that writes the hits of each thread's chunk of rows
one after the other; the chunks are then moved together into the CSR list.  Each distance is
tested once.  Sorting the particle arrays with ``cell_sort_order`` every few steps roughly
halves the build time in 3D (better locality of the query rows).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numba
import numpy as np
from numba import njit, prange, types
from numba.extending import overload

from . import workspace as _ws


_PER_RADIUS = 2   # cells per search radius: a 5^dim cell block scans 1.4x (2D) / 1.7x (3D)
                  # fewer candidates than a 3^dim block of radius-sized cells


@dataclass(frozen=True)
class NeighbourList:
    """CSR neighbour list: neighbours of query i are ``idx[ptr[i]:ptr[i+1]]``.

    The pair vectors are not stored: ``pair_vector(x, box, i, j, dim)`` gives x_ij inside a
    numba pass; ``xij`` / ``r`` compute the (nnz, dim) / (nnz,) arrays on each access (tests,
    reference paths)."""
    ptr: np.ndarray   # (n_query + 1,) int64
    idx: np.ndarray   # (nnz,) int32 (int64 beyond 2^31 rows), index into all rows of x
                      # (ghosts included); int32 halves the index traffic of the pair loops
    x: np.ndarray     # (n_total, dim) float64, the positions of the search (a copy)
    box: tuple | None  # None without periodic axes, else 3 floats: the period of each axis
                       # (0 on open axes and beyond dim); see pair_vector

    @property
    def n_query(self) -> int:
        return self.ptr.shape[0] - 1

    @property
    def nnz(self) -> int:
        return self.idx.shape[0]

    @cached_property
    def max_row(self) -> int:
        """The longest row (the per-thread scratch of the gathering pair passes), computed
        once per list."""
        return int(np.max(np.diff(self.ptr))) if self.n_query else 0

    @property
    def dim(self) -> int:
        return self.x.shape[1]

    @property
    def xij(self) -> np.ndarray:
        """(nnz, dim) x_j - x_i (minimum image on periodic axes), computed on access."""
        return pair_vectors(self)[0]

    @property
    def r(self) -> np.ndarray:
        """(nnz,) |x_ij|, computed on access."""
        return pair_vectors(self)[1]


def _minimum_image(d0, d1, d2, box):
    """(d0, d1, d2) wrapped to the minimum image on the axes of ``box`` with a period > 0;
    numba code only (the overload below)."""
    raise NotImplementedError


@overload(_minimum_image, inline="always")
def _minimum_image_impl(d0, d1, d2, box):
    """Chosen by the type of box when a pass is compiled: without periodic axes (box None) the
    pass has no minimum-image code at all (the branches cost 10-30 % in the heavy passes)."""
    if isinstance(box, types.NoneType):
        return lambda d0, d1, d2, box: (d0, d1, d2)

    def wrap(d0, d1, d2, box):
        return (_wrap_axis(d0, box[0]), _wrap_axis(d1, box[1]), _wrap_axis(d2, box[2]))
    return wrap


@njit(cache=True)
def _wrap_axis(d, period):
    """d on a periodic axis (period > 0): its minimum image; else d.  (A call, not inlined
    into the overload: numba's IR inlining of the branch warned about its SSA form.)"""
    return d - period * np.rint(d / period) if period > 0.0 else d


@njit(cache=True, inline="always")
def pair_vector(x, box, i, j, dim):
    """x_ij = x_j - x_i as a 3-tuple (0 third component in 2D), minimum image on the periodic
    axes (as the search's _min_image; box is NeighbourList.box); dim is a literal 2 or 3.
    i and j index as unsigned integers (kernel.py: no wraparound code)."""
    i = np.uint64(i)
    j = np.uint64(j)
    d0 = x[j, 0] - x[i, 0]
    d1 = x[j, 1] - x[i, 1]
    d2 = x[j, 2] - x[i, 2] if dim == 3 else 0.0
    return _minimum_image(d0, d1, d2, box)


@njit(cache=True, inline="always")
def _pair_vectors_row(i, ptr, idx, x, box, dim, xij, r):
    for p in range(ptr[i], ptr[i + 1]):
        d = pair_vector(x, box, i, idx[p], dim)
        for a in range(dim):
            xij[p, a] = d[a]
        r[p] = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])


@njit(cache=True, parallel=True)
def _pair_vectors(ptr, idx, x, box):
    n = ptr.shape[0] - 1
    dim = x.shape[1]
    xij = np.empty((idx.shape[0], dim))
    r = np.empty(idx.shape[0])
    for i in prange(n):
        if dim == 2:
            _pair_vectors_row(i, ptr, idx, x, box, 2, xij, r)
        else:
            _pair_vectors_row(i, ptr, idx, x, box, 3, xij, r)
    return xij, r


def pair_vectors(nl):
    """(xij (nnz, dim), r (nnz,)) of every pair of ``nl``, computed from its positions."""
    return _pair_vectors(nl.ptr, nl.idx, nl.x, nl.box)


def _grid(x, radius, lower, upper, periodic, per_radius=1):
    """Validated arrays describing the cell grid (padded to 3 axes; a 2D grid has nz = 1).

    Cells have an edge of at least radius / per_radius, so the neighbours of a particle lie in
    the (2 per_radius + 1)^dim block of cells around its own.
    """
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] not in (2, 3):
        raise ValueError(f"neighbours: x must have shape (n, 2) or (n, 3), got {x.shape}")
    dim = x.shape[1]
    if not (radius > 0.0 and np.isfinite(radius)):
        raise ValueError(f"neighbours: radius must be a positive finite number, got {radius}")
    lo = np.zeros(3)
    hi = np.ones(3)
    per = np.zeros(3, dtype=np.bool_)
    lo[:dim] = np.asarray(lower, dtype=np.float64).reshape(dim)
    hi[:dim] = np.asarray(upper, dtype=np.float64).reshape(dim)
    if periodic is not None:
        if len(periodic) != dim:
            raise ValueError(f"fluid.periodic: expected {dim} entries, got {len(periodic)}")
        per[:dim] = np.asarray(periodic, dtype=np.bool_)
    length = hi - lo
    if np.any(length[:dim] <= 0.0):
        raise ValueError(f"neighbours: upper {hi[:dim]} must exceed lower {lo[:dim]} on every axis")
    nc = np.maximum(np.floor(length * per_radius / radius).astype(np.int64), 1)
    nc[dim:] = 1
    for a in range(dim):
        if per[a] and length[a] < 2.0 * radius:
            raise ValueError(f"fluid.periodic: periodic axis {a} has length {length[a]:.6g}, "
                             f"which must be at least twice the support radius {radius:.6g}")
    cell = length / nc   # >= radius / per_radius on every axis
    return x, dim, lo, length, cell, nc, per


@njit(cache=True, parallel=True)
def _cell_of(x, lo, length, cell, nc, per, clip):
    """Cell coordinates (n, 3) of every row; returns (coords, first bad index or -1)."""
    n, dim = x.shape
    c = np.zeros((n, 3), dtype=np.int64)
    badrow = np.zeros(n, dtype=np.bool_)
    for i in prange(n):
        for a in range(dim):
            s = x[i, a] - lo[a]
            if per[a]:
                s -= length[a] * np.floor(s / length[a])
            elif not (s >= 0.0 and s <= length[a]):   # also catches NaN
                if clip and np.isfinite(s):
                    s = min(max(s, 0.0), length[a])
                else:
                    badrow[i] = True
                    s = 0.0
            k = np.int64(s / cell[a])
            if k >= nc[a]:
                k = nc[a] - 1
            c[i, a] = k
    for i in range(n):
        if badrow[i]:
            return c, i
    return c, -1


@njit(cache=True)
def _bin(c, nc):
    """Counting sort of particles by linear cell index: (cell_start, order)."""
    n = c.shape[0]
    ncell = nc[0] * nc[1] * nc[2]
    start = np.zeros(ncell + 1, dtype=np.int64)
    lin = (c[:, 2] * nc[1] + c[:, 1]) * nc[0] + c[:, 0]
    for i in range(n):
        start[lin[i] + 1] += 1
    for k in range(ncell):
        start[k + 1] += start[k]
    fill = start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        order[fill[lin[i]]] = i
        fill[lin[i]] += 1
    return start, order


@njit(cache=True, parallel=True)
def _cell_ordered(x, order, xs, rank):
    """xs: the rows of x in cell order (order[s] is the row at position s), padded to 3
    columns; rank: the position of each row."""
    dim = x.shape[1]
    for s in prange(order.shape[0]):
        i = order[s]
        rank[i] = s
        xs[s, 0] = x[i, 0]
        xs[s, 1] = x[i, 1]
        xs[s, 2] = x[i, 2] if dim == 3 else 0.0


@njit(cache=True)
def _axis_range(c, n, periodic, m):
    """First cell and count of the cells within m cells of cell c along one axis."""
    if periodic:
        if n < 2 * m + 1:
            return 0, n
        return c - m, 2 * m + 1
    lo = max(c - m, 0)
    hi = min(c + m, n - 1)
    return lo, hi - lo + 1


@njit(cache=True)
def _x_runs(c, n, periodic, m):
    """The cells within m of c along x as at most two contiguous runs (lo_a, hi_a, lo_b, hi_b)."""
    lo, cnt = _axis_range(c, n, periodic, m)
    hi = lo + cnt - 1
    if lo < 0:
        return 0, hi, n + lo, n - 1
    if hi >= n:
        return lo, n - 1, 0, hi - n
    return lo, hi, 0, -1


@njit(cache=True)
def _stencil(ci, nc, per, m):
    """Adjacent-cell block of a cell: x runs (la, ha, lb, hb) and y/z ranges (l1, n1, l2, n2)."""
    la, ha, lb, hb = _x_runs(ci[0], nc[0], per[0], m)
    l1, n1 = _axis_range(ci[1], nc[1], per[1], m)
    l2, n2 = _axis_range(ci[2], nc[2], per[2], m)
    return la, ha, lb, hb, l1, n1, l2, n2


@njit(cache=True, parallel=True)
def _candidate_counts(c, nc, per, start, m, n_query, out, bounds):
    """out[i + 1] = number of particles in the adjacent-cell block of query particle i.  The
    queries run in the contiguous chunks bounds[q]:bounds[q + 1]; a query in the cell of the
    one before it (sorted particles: 3-4 per cell in 3D) takes its count."""
    for q in prange(bounds.shape[0] - 1):
        k = 0
        for i in range(bounds[q], bounds[q + 1]):
            if i == bounds[q] or c[i, 0] != c[i - 1, 0] or c[i, 1] != c[i - 1, 1] or \
                    c[i, 2] != c[i - 1, 2]:
                la, ha, lb, hb, l1, n1, l2, n2 = _stencil(c[i], nc, per, m)
                k = 0
                for a2 in range(n2):
                    c2 = (l2 + a2) % nc[2]
                    for a1 in range(n1):
                        row = (c2 * nc[1] + (l1 + a1) % nc[1]) * nc[0]
                        k += start[row + ha + 1] - start[row + la]
                        if hb >= lb:
                            k += start[row + hb + 1] - start[row + lb]
            out[i + 1] = k


@njit(cache=True)
def _min_image(d, periodic, length):
    return d - length * np.rint(d / length) if periodic else d


@njit(cache=True, parallel=True)
def _scan(xs, rank, c, nc, per, lo, length, cell, start, m, n_query, radius, cand_ptr, order,
          buf, count, bounds):
    """One distance test per candidate: the rows order[s] of the neighbours of the query
    particles go to buf, their number per query i to count[i + 1]; order[s] is read in the
    candidates' contiguous order here, where a gather pass would read it at random (3D 100k:
    1-2 ms less per search).

    The queries come in the contiguous chunks bounds[q]:bounds[q + 1], one per thread; a
    chunk's rows are written one after the other from buf[cand_ptr[bounds[q]]] on (the
    candidates of the chunk's rows bound its hits), so that each chunk is a piece of the
    final CSR list and build_neighbours only moves the chunks together (a pass copying
    every row from a per-row slot took 15-17 ms per 3D 100k search, the move 2-4).

    xs: the positions padded to 3 columns, in cell order (_cell_ordered), so the candidates
    of a run of cells along x are read contiguously; rank[i]: the position of row i in xs.
    The loop body is branch-free (buf[k] is always written, k advances on a hit).  Rows of
    cells that the support sphere of the query cannot reach are skipped, and each row's run of
    cells is cut to the sphere's x extent over that row (_scan_row): 3D 100k, 42.5 M
    candidates became 27.6 M (the same pairs, in the same order).  The candidate loop indexes
    with unsigned integers: numba then emits no negative-index wraparound, and the loop body
    shrank from ~25 to ~15 instructions.  The scan of that search went from 58-60 to 40-43 ms
    (2 threads; 112 -> 80 ms on one).
    """
    r2max = radius * radius
    anyper = per[0] or per[1] or per[2]
    for q in prange(bounds.shape[0] - 1):
        k = cand_ptr[bounds[q]]
        cut = np.empty(2 * (2 * m + 1) ** 2, dtype=np.int64)
        for i in range(bounds[q], bounds[q + 1]):
            k = _scan_row(i, xs, rank, c, nc, per, lo, length, cell, start, m, r2max, anyper,
                          order, buf, count, k, cut)


@njit(cache=True, inline="always")
def _gap(s, k, cell):
    """Distance from coordinate s (from the grid origin) to cell k's interval [k, k + 1) cell,
    0 inside, less a margin of 1e-9 cell for the round-off of the cell lookup."""
    return max(k * cell - s, s - (k + 1) * cell, 0.0) - 1e-9 * cell


@njit(cache=True, inline="always")
def _sphere_x_cells(s, rem, cell):
    """The cells along x that the sphere's chord of half-length sqrt(rem) around coordinate s
    reaches (first, last), with the margin of _gap."""
    rx = np.sqrt(rem) + 1e-9 * cell
    return np.int64(np.floor((s - rx) / cell)), np.int64(np.floor((s + rx) / cell))


@njit(cache=True, inline="always")
def _scan_row(i, xs, rank, c, nc, per, lo, length, cell, start, m, r2max, anyper, order, buf,
              count, k, cut):
    """The neighbours of query i into buf[k:] (see _scan); returns the position after them.
    A row of cells (y, z) is skipped when its distance from the query in y and z reaches the
    radius; on open x the row's run is cut to the cells that the sphere's chord over the row
    reaches.  (Periodic axes are not pruned: their distance is a minimum image.)  The cuts of
    all rows are computed first, into ``cut`` (scratch, 2 (2 m + 1)^2): computed row by row,
    the chain gap -> sqrt -> run bounds stalled each row behind the previous row's mispredicted
    loop exit, and the scan took longer with 35 % fewer candidates."""
    si = rank[i]
    xi0 = xs[si, 0]
    xi1 = xs[si, 1]
    xi2 = xs[si, 2]
    la, ha, lb, hb, l1, n1, l2, n2 = _stencil(c[i], nc, per, m)
    for a2 in range(n2):
        g2 = 0.0 if per[2] else max(_gap(xi2 - lo[2], (l2 + a2) % nc[2], cell[2]), 0.0)
        for a1 in range(n1):
            g1 = 0.0 if per[1] else max(_gap(xi1 - lo[1], (l1 + a1) % nc[1], cell[1]), 0.0)
            rem = r2max - g1 * g1 - g2 * g2
            ra, rb = la, ha
            if not per[0]:
                fa, fb = _sphere_x_cells(xi0 - lo[0], max(rem, 0.0), cell[0])
                ra, rb = max(ra, fa), min(rb, fb)
            if rem <= 0.0:
                ra, rb = 0, -1
            cut[2 * (a2 * n1 + a1)] = ra
            cut[2 * (a2 * n1 + a1) + 1] = rb
    k0 = k
    ku = np.uint64(k)
    siu = np.uint64(si)
    for a2 in range(n2):
        c2 = (l2 + a2) % nc[2]
        for a1 in range(n1):
            row = (c2 * nc[1] + (l1 + a1) % nc[1]) * nc[0]
            ra = cut[2 * (a2 * n1 + a1)]
            rb = cut[2 * (a2 * n1 + a1) + 1]
            for run in range(2):
                if run == 0:
                    s0, s1 = start[row + ra], start[row + rb + 1]
                    if rb < ra:
                        s1 = s0
                elif hb >= lb:
                    s0, s1 = start[row + lb], start[row + hb + 1]
                else:
                    break
                for s in range(np.uint64(s0), np.uint64(s1)):
                    d0 = xs[s, 0] - xi0
                    d1 = xs[s, 1] - xi1
                    d2 = xs[s, 2] - xi2
                    if anyper:
                        d0 = _min_image(d0, per[0], length[0])
                        d1 = _min_image(d1, per[1], length[1])
                        d2 = _min_image(d2, per[2], length[2])
                    hit = (d0 * d0 + d1 * d1 + d2 * d2 < r2max) & (s != siu)
                    buf[ku] = order[s]
                    ku += np.uint64(1) if hit else np.uint64(0)
    k = np.int64(ku)
    count[i + 1] = k - k0
    return k


@njit(cache=True, parallel=True)
def _close_gaps(buf, ptr, cand_ptr, bounds):
    """Move the chunks of _scan together: chunk q's rows go from buf[cand_ptr[bounds[q]]:] to
    their CSR place buf[ptr[bounds[q]]:], which is never after it: a forward copy is safe,
    and a parallel one where the two ranges do not overlap (the usual case: the candidates
    outnumber the hits 3-4 times)."""
    for q in range(1, bounds.shape[0] - 1):
        dst = ptr[bounds[q]]
        src = cand_ptr[bounds[q]]
        n = ptr[bounds[q + 1]] - dst
        if src >= dst + n:
            for k in prange(n):
                buf[dst + k] = buf[src + k]
        else:
            for k in range(n):
                buf[dst + k] = buf[src + k]


def build_neighbours(x, n_query, radius, *, lower, upper, periodic=None,
                     workspace=None) -> NeighbourList:
    """All pairs (i < n_query, j any row, j != i) with |x_j - x_i| < radius, as a CSR list.

    The list keeps a copy of ``x`` (its pair vectors are computed from it).  With a
    ``workspace`` (fluid_solver.workspace) the arrays are views of its buffers, valid until the
    next call with the same workspace."""
    x, dim, lo, length, cell, nc, per = _grid(x, radius, lower, upper, periodic, _PER_RADIUS)
    n_query = int(n_query)
    if not 0 <= n_query <= x.shape[0]:
        raise ValueError(f"neighbours: n_query = {n_query} must lie in [0, {x.shape[0]}]")
    c, bad = _cell_of(x, lo, length, cell, nc, per, False)
    if bad >= 0:
        raise ValueError(f"neighbours: particle {bad} at {x[bad].tolist()} lies outside the "
                         f"neighbour grid [{lo[:dim].tolist()}, {(lo + length)[:dim].tolist()}]")
    start, order = _bin(c, nc)
    xs = _ws.get(workspace, "nl.xs", (x.shape[0], 3))
    rank = _ws.get(workspace, "nl.rank", x.shape[0], np.int64)
    _cell_ordered(x, order, xs, rank)
    cand_ptr = np.zeros(n_query + 1, dtype=np.int64)
    nchunk = max(min(numba.get_num_threads(), n_query), 1)
    bounds = (np.arange(nchunk + 1) * n_query) // nchunk
    _candidate_counts(c, nc, per, start, _PER_RADIUS, n_query, cand_ptr, bounds)
    np.cumsum(cand_ptr, out=cand_ptr)
    buf = _ws.get(workspace, "nl.candidates", int(cand_ptr[-1]),
                  np.int32 if len(x) < 2 ** 31 else np.int64)
    ptr = np.zeros(n_query + 1, dtype=np.int64)
    _scan(xs, rank, c, nc, per, lo, length, cell, start, _PER_RADIUS, n_query, float(radius),
          cand_ptr, order, buf, ptr, bounds)
    np.cumsum(ptr, out=ptr)
    _close_gaps(buf, ptr, cand_ptr, bounds)
    # without a workspace the list must not pin the candidate buffer (3-4x its pairs)
    idx = buf[:int(ptr[-1])] if workspace is not None else buf[:int(ptr[-1])].copy()
    xc = _ws.get(workspace, "nl.x", x.shape)
    xc[...] = x
    box = tuple(float(length[a]) if per[a] else 0.0 for a in range(3)) if per.any() else None
    return NeighbourList(ptr=ptr, idx=idx, x=xc, box=box)


def cell_sort_order(x, radius, lower, upper, *, search_grid=False) -> np.ndarray:
    """Permutation that sorts particles by cell (x fastest), stable within a cell.

    Reordering particle arrays by it every few steps keeps neighbours close in memory; rows
    outside ``[lower, upper]`` are clipped onto the grid's border cells (no error here).
    With ``search_grid`` the cells are those of ``build_neighbours`` for the same radius and
    box (edge radius / 2): a search over the sorted particles then lists each row's neighbours
    in increasing index (cell order, then index), until the particles move across cells, so
    the PPE assembly's row sort has little to do.
    """
    x, dim, lo, length, cell, nc, per = _grid(x, radius, lower, upper, None,
                                              _PER_RADIUS if search_grid else 1)
    c, _ = _cell_of(x, lo, length, cell, nc, per, True)
    _, order = _bin(c, nc)
    return order
