"""Cell-list neighbour search against a brute-force scipy cKDTree query (open and periodic boxes).

Run ``python tests/fluid_solver/test_neighbours.py`` for the pair-throughput benchmark
(:func:`benchmark_pairs`).
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from numba import njit, prange
from scipy.spatial import cKDTree

from fluid_solver.neighbours import build_neighbours, cell_sort_order


def jittered(n, dim, jitter=0.3, seed=0, length=1.0):
    """Lattice of n^dim particles of spacing dx = length/n with uniform jitter of +-jitter*dx."""
    rng = np.random.default_rng(seed)
    dx = length / n
    axes = [np.arange(n) * dx + 0.5 * dx] * dim
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    return g + rng.uniform(-jitter, jitter, g.shape) * dx, dx


def as_sets(nl):
    return [set(nl.idx[nl.ptr[i]:nl.ptr[i + 1]].tolist()) for i in range(nl.n_query)]


@pytest.mark.parametrize("dim", [2, 3])
def test_matches_kdtree_with_ghost_candidates(dim):
    x, dx = jittered(14 if dim == 2 else 7, dim)
    radius = 3.0 * dx
    n_query = len(x) - len(x) // 5        # the last rows play the wall ghosts: candidates only
    nl = build_neighbours(x, n_query, radius, lower=[-0.1] * dim, upper=[1.1] * dim)
    tree = cKDTree(x)
    ref = tree.query_ball_point(x[:n_query], r=radius)
    got = as_sets(nl)
    for i in range(n_query):
        assert got[i] == set(ref[i]) - {i}, f"particle {i}"
    j = nl.idx
    i = np.repeat(np.arange(n_query), np.diff(nl.ptr))
    np.testing.assert_allclose(nl.xij, x[j] - x[i], rtol=0, atol=1e-15)
    np.testing.assert_allclose(nl.r, np.linalg.norm(x[j] - x[i], axis=1), rtol=1e-14)
    assert np.all(nl.r < radius)


@pytest.mark.parametrize("dim", [2, 3])
def test_neighbours_on_the_faces_of_unreached_cells_are_found(dim):
    """The search skips the cell rows and x cells that a query's support sphere does not
    reach.  Here every candidate lies on cell faces (cells of edge exactly radius / 2) and the
    queries sit 1e-13 off the lattice, so that neighbours at r = radius - 1e-13 lie on the near
    face of a cell two cells away, the first cell the pruning could wrongly skip."""
    c, n = 0.125, 8
    axes = [np.arange(n) * c] * dim
    lattice = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    x = np.concatenate([lattice + 1e-13, lattice])        # queries first
    radius = 2.0 * c
    nl = build_neighbours(x, len(lattice), radius, lower=[0.0] * dim,
                          upper=[(n - 1) * c + 2e-13] * dim)
    d = np.linalg.norm(x[None, :, :] - x[:len(lattice), None, :], axis=2)
    got = as_sets(nl)
    for i in range(len(lattice)):
        ref = set(np.flatnonzero(d[i] < radius).tolist()) - {i}
        assert got[i] == ref, f"particle {i}"
    assert np.any(np.isclose(d[d < radius], radius - 1e-13, rtol=0, atol=1e-15))


@pytest.mark.parametrize("dim", [2, 3])
def test_periodic_matches_kdtree_boxsize(dim):
    length = 1.0
    x, dx = jittered(12 if dim == 2 else 7, dim, length=length, seed=3)
    x = np.mod(x, length)                 # cKDTree with boxsize needs [0, L)
    radius = 2.9 * dx
    periodic = (True, False) if dim == 2 else (True, True, False)
    box = np.where(periodic, length, 0.0)
    nl = build_neighbours(x, len(x), radius, lower=[0.0] * dim, upper=[length] * dim,
                          periodic=periodic)
    if dim == 2:  # cKDTree periodic on all axes; make the open axis effectively non-periodic
        tree = cKDTree(x, boxsize=[length, 10.0])
    else:
        tree = cKDTree(x, boxsize=[length, length, 10.0])
    ref = tree.query_ball_point(x, r=radius)
    got = as_sets(nl)
    for i in range(len(x)):
        assert got[i] == set(ref[i]) - {i}, f"particle {i}"
    i = np.repeat(np.arange(len(x)), np.diff(nl.ptr))
    d = x[nl.idx] - x[i]
    d -= box * np.rint(d / np.where(box > 0, box, 1.0))
    np.testing.assert_allclose(nl.xij, d, rtol=0, atol=1e-14)


def test_periodic_axis_with_fewer_than_three_cells():
    """A period between 2 and 3 radii has 2 cells per axis: no duplicated neighbours."""
    x, dx = jittered(10, 2, seed=5)
    radius = 0.45
    nl = build_neighbours(x, len(x), radius, lower=[0, 0], upper=[1, 1], periodic=(True, True))
    tree = cKDTree(np.mod(x, 1.0), boxsize=[1.0, 1.0])
    ref = tree.query_ball_point(np.mod(x, 1.0), r=radius)
    for i in range(len(x)):
        row = nl.idx[nl.ptr[i]:nl.ptr[i + 1]]
        assert len(row) == len(set(row.tolist())), "duplicate neighbour"
        assert set(row.tolist()) == set(ref[i]) - {i}


def test_outside_particle_is_named():
    x, dx = jittered(6, 2)
    x[17] = [1.5, 0.5]
    with pytest.raises(ValueError, match="particle 17"):
        build_neighbours(x, len(x), 2 * dx, lower=[0, 0], upper=[1, 1])
    x[17] = [np.nan, 0.5]
    with pytest.raises(ValueError, match="particle 17"):
        build_neighbours(x, len(x), 2 * dx, lower=[0, 0], upper=[1, 1])


def test_short_periodic_axis_rejected():
    x, dx = jittered(6, 2)
    with pytest.raises(ValueError, match="fluid.periodic"):
        build_neighbours(x, len(x), 0.6, lower=[0, 0], upper=[1, 1], periodic=(True, False))


@pytest.mark.parametrize("dim", [2, 3])
def test_search_grid_sort_lists_neighbours_in_index_order(dim):
    """Sorted by the search grid (cell_sort_order(..., search_grid=True)), every row of the
    neighbour list comes in increasing index: the PPE assembly's row sort has nothing to do."""
    rng = np.random.default_rng(3)
    x = rng.random((3000 if dim == 2 else 4000, dim))
    radius = 0.06 if dim == 2 else 0.15
    box = dict(lower=[0] * dim, upper=[1] * dim)
    xs = x[cell_sort_order(x, radius, search_grid=True, **box)]
    nl = build_neighbours(xs, len(xs), radius, **box)
    for i in range(len(xs)):
        assert np.all(np.diff(nl.idx[nl.ptr[i]:nl.ptr[i + 1]]) > 0)


def test_cell_sort_order_groups_cells():
    x, dx = jittered(16, 2, seed=2)
    rng = np.random.default_rng(1)
    x = x[rng.permutation(len(x))]
    radius = 3 * dx
    order = cell_sort_order(x, radius, [0, 0], [1, 1])
    assert np.array_equal(np.sort(order), np.arange(len(x)))
    nc = int(np.floor(1.0 / radius))
    cells = np.minimum((x[order] / (1.0 / nc)).astype(int), nc - 1)
    lin = cells[:, 1] * nc + cells[:, 0]
    assert np.all(np.diff(lin) >= 0)
    # same neighbour sets after reordering (as index-mapped sets)
    nl_a = build_neighbours(x, len(x), radius, lower=[0, 0], upper=[1, 1])
    nl_b = build_neighbours(x[order], len(x), radius, lower=[0, 0], upper=[1, 1])
    a = as_sets(nl_a)
    b = as_sets(nl_b)
    for k, i in enumerate(order[:50]):
        assert {int(order[j]) for j in b[k]} == a[i]


@njit(cache=True, parallel=True)
def _pair_loop(ptr, idx, xij, r, f, out):
    """A representative pair loop: a kernel-weighted sum over neighbours."""
    for i in prange(ptr.shape[0] - 1):
        s = 0.0
        for p in range(ptr[i], ptr[i + 1]):
            q = r[p]
            s += f[idx[p]] * (1.0 - q) * (1.0 - q) * xij[p, 0]
        out[i] = s


def _timed(fn, repeats):
    """Best (wall, CPU) seconds of `repeats` calls; CPU time is less disturbed by other
    processes sharing the cores, the best of several calls less by transient load."""
    wall = cpu = np.inf
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        wall = min(wall, time.perf_counter() - w)
        cpu = min(cpu, time.process_time() - c)
    return wall, cpu, out


def benchmark_pairs(n=160, dim=2, repeats=5):
    """Pair interactions per second of the neighbour build and of a simple pair loop.

    Target (issue): 70-80 M pair interactions/s with cell-sorted particles on 2 threads.
    Prints wall-clock rates and CPU-time rates scaled by the thread count (what the rate would be
    on otherwise idle cores; the CI machine is shared, so wall-clock rates vary).
    """
    from numba import get_num_threads
    threads = get_num_threads()
    x, dx = jittered(n, dim, jitter=0.25)
    rng = np.random.default_rng(0)
    radius = 3.0 * dx                     # Wendland C2 support with h = 1.5 dx
    box = dict(lower=[0] * dim, upper=[1] * dim)
    for label, xs in (("shuffled", x[rng.permutation(len(x))]),
                      ("cell-sorted", x[cell_sort_order(x, radius, [0] * dim, [1] * dim)])):
        nl = build_neighbours(xs, len(xs), radius, **box)
        f = np.ones(len(xs))
        out = np.empty(len(xs))
        _pair_loop(nl.ptr, nl.idx, nl.xij, nl.r, f, out)
        tb, cb, nl = _timed(lambda: build_neighbours(xs, len(xs), radius, **box), repeats)
        tl, cl, _ = _timed(lambda: _pair_loop(nl.ptr, nl.idx, nl.xij, nl.r, f, out), 4 * repeats)
        m = nl.nnz / 1e6
        print(f"{dim}D {len(xs)} particles, {nl.nnz} pairs, {threads} threads, {label}: "
              f"build {tb * 1e3:.1f} ms = {m / tb:.1f} M pairs/s (CPU-time rate "
              f"{m * threads / cb:.1f}); pair loop {tl * 1e3:.2f} ms = {m / tl:.1f} M pairs/s "
              f"(CPU-time rate {m * threads / cl:.1f})")


if __name__ == "__main__":
    benchmark_pairs(dim=2)
    benchmark_pairs(n=40, dim=3)
