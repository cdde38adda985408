"""Initial fluid particles: blocks on a lattice of spacing dx, with their checks.

Every ``[[fluid.blocks]]`` entry is filled with particles at the cell centres of a lattice of
spacing ``dx`` (``lower + (k + 1/2) dx``), so a block of size ``n dx`` holds exactly ``n``
particles per axis and adjacent blocks tile without gaps or duplicates.  Bad input is rejected
with the key path: a block whose sizes are not (close to) multiples of dx, overlapping blocks,
fluid outside the tank, a gap between a block and a tank wall below dx.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from .kernel import kernel_code, support_radius

#: a block size may differ from a multiple of dx by this fraction of dx
DX_TOLERANCE = 1e-6
#: memory of a run per fluid particle, bytes = PAIR_BYTES x pairs per particle + PARTICLE_BYTES,
#: pairs = the lattice sites within the kernel support.  Measured peak, full_inverse, h/dx 1.5:
#: 2.5-2.9 kB per particle in 2D (25k, 100k), 6.9 kB in 3D (98k; 95 pairs); these constants
#: give 1.8 and 5.8 kB, so that only runs that cannot fit are refused (check_memory)
PAIR_BYTES = 48
PARTICLE_BYTES = 400


@dataclass(frozen=True)
class FluidLattice:
    """Initial fluid particles: positions, velocities, initial pressure, volume."""
    x: np.ndarray        # (n, dim)
    v: np.ndarray        # (n, dim)
    p: np.ndarray        # (n,)
    volume: float        # dx**dim, the same for every particle
    block: np.ndarray    # (n,) index of the block each particle came from


def _cells(lower, upper, dx, key):
    n = []
    for a, (lo, hi) in enumerate(zip(lower, upper)):
        cells = (hi - lo) / dx
        k = int(round(cells))
        if k < 1 or abs(cells - k) > DX_TOLERANCE * max(1.0, cells):
            raise ValueError(f"{key}: size {hi - lo:g} along axis {a} is {cells:.6g} dx; "
                             f"it must be a positive whole multiple of dx = {dx:g}")
        n.append(k)
    return n


def lattice_size(blocks, dx):
    """Number of particles the blocks hold (before any are removed), without building them."""
    return sum(math.prod(float(max(round((hi - lo) / dx), 0))
                         for lo, hi in zip(b.lower, b.upper)) for b in blocks)


def available_memory():
    """Bytes of memory available to a new run: MemAvailable, or the address-space limit
    (ulimit -v) if lower; None where neither is known."""
    free = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    free = int(line.split()[1]) * 1024
    except OSError:
        try:
            free = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            pass
    try:
        import resource
        limit = resource.getrlimit(resource.RLIMIT_AS)[0]
        if limit != resource.RLIM_INFINITY:
            free = limit if free is None else min(free, limit)
    except (ImportError, OSError, ValueError):
        pass
    return free


def check_memory(params, dimension, available=None):
    """Refuse, before any particle is made, a run whose fluid cannot fit in the memory
    available (a dx typed a few orders too small otherwise ends in a MemoryError or the
    kernel's OOM kill, minutes later).  ``available``: bytes (default: available_memory())."""
    dx = params.dx
    if not params.blocks:
        return
    n = lattice_size(params.blocks, dx)
    radius = support_radius(kernel_code(params.kernel), params.h_over_dx * dx) / dx
    pairs = math.pi * radius ** 2 if dimension == 2 else 4.0 / 3.0 * math.pi * radius ** 3
    each = PAIR_BYTES * pairs + PARTICLE_BYTES
    need = n * each
    available = available_memory() if available is None else available
    if available is not None and need > available:
        raise ValueError(f"fluid.dx: {dx:g} m makes {n:.3g} fluid particles, which need about "
                         f"{need / 2**30:.3g} GiB ({each / 1024:.1f} kB each at h/dx "
                         f"{params.h_over_dx:g}); {available / 2**30:.3g} GiB is available: "
                         f"increase fluid.dx")


def block_positions(lower, upper, dx, key="fluid.blocks"):
    """Cell-centre lattice filling the box [lower, upper] (sizes must be multiples of dx)."""
    n = _cells(lower, upper, dx, key)
    axes = [lower[a] + (np.arange(k) + 0.5) * dx for a, k in enumerate(n)]
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)


def _check_overlap(blocks, dx):
    for i in range(len(blocks)):
        for j in range(i):
            a, b = blocks[i], blocks[j]
            overlap = [min(a.upper[k], b.upper[k]) - max(a.lower[k], b.lower[k])
                       for k in range(len(a.lower))]
            if min(overlap) > DX_TOLERANCE * dx:
                raise ValueError(f"fluid.blocks[{i}]: overlaps fluid.blocks[{j}] "
                                 f"(blocks must not share volume)")


def _check_inside_tank(blocks, tank, periodic):
    if tank is None:
        return
    for i, b in enumerate(blocks):
        for k in range(len(b.lower)):
            if periodic is not None and periodic[k]:
                ok = b.lower[k] >= tank.lower[k] - 1e-12 and b.upper[k] <= tank.upper[k] + 1e-12
            else:
                ok = b.lower[k] >= tank.lower[k] - 1e-12 and (
                    b.upper[k] <= tank.upper[k] + 1e-12 or (tank.open_top and k == len(b.lower) - 1))
            if not ok:
                raise ValueError(f"fluid.blocks[{i}]: block [{b.lower}, {b.upper}] lies outside "
                                 f"fluid.tank [{tank.lower}, {tank.upper}] along axis {k}")


def _check_wall_gaps(blocks, tank, periodic, dx):
    """A block face parallel to a tank wall either touches it or stands at least dx off it: a
    gap below dx is not resolved by the lattice (the first particle should stand dx/2 from the
    wall), and the water falls into it (a tank 0.205 m wide with a 0.2 m block at dx 0.02 m:
    0.3 m/s in still water, against 0.8 mm/s)."""
    if tank is None:
        return
    dim = len(tank.lower)
    for i, b in enumerate(blocks):
        for k in range(dim):
            if periodic is not None and periodic[k]:
                continue
            gaps = [("lower", b.lower[k] - tank.lower[k])]
            if not (tank.open_top and k == dim - 1):
                gaps.append(("upper", tank.upper[k] - b.upper[k]))
            for side, gap in gaps:
                if DX_TOLERANCE * dx < gap < (1.0 - DX_TOLERANCE) * dx:
                    raise ValueError(
                        f"fluid.blocks[{i}].{side}: the block stands {gap:.6g} m = "
                        f"{gap / dx:.3g} dx off the tank wall {side}[{k}] = "
                        f"{getattr(tank, side)[k]:g}; a gap to a wall must be 0 (touching) or "
                        f"at least dx = {dx:g}")


def hydrostatic_pressure(x, top, rho0, gravity):
    """p = rho0 g . (x - x_top) for the block's own column: zero at its top particles."""
    g = np.asarray(gravity, dtype=float)
    gmag = np.linalg.norm(g)
    if gmag == 0.0:
        return np.zeros(len(x))
    up = -g / gmag
    height = x @ up
    return np.maximum(rho0 * gmag * (top - height), 0.0)


def taylor_green_velocity(x, U, lower, upper):
    """u = -U cos 2pi x sin 2pi y, v = U sin 2pi x cos 2pi y (METHOD.md section 5), scaled to the box."""
    L = np.asarray(upper[:2]) - np.asarray(lower[:2])
    s = 2.0 * np.pi * (x[:, 0] - lower[0]) / L[0]
    t = 2.0 * np.pi * (x[:, 1] - lower[1]) / L[1]
    v = np.zeros_like(x)
    v[:, 0] = -U * np.cos(s) * np.sin(t)
    v[:, 1] = U * np.sin(s) * np.cos(t)
    return v


def build_lattice(params, dimension, gravity) -> FluidLattice:
    """All fluid particles of ``params.blocks`` with initial velocity and pressure."""
    dx = params.dx
    blocks = params.blocks
    if not blocks:
        raise ValueError("fluid.blocks: a fluid scene needs at least one block")
    for i, b in enumerate(blocks):
        if len(b.lower) != dimension or len(b.upper) != dimension:
            raise ValueError(f"fluid.blocks[{i}].lower: expected {dimension} coordinates")
    _check_overlap(blocks, dx)
    _check_inside_tank(blocks, params.tank, params.periodic)
    _check_wall_gaps(blocks, params.tank, params.periodic, dx)
    check_memory(params, dimension)
    xs, vs, ps, ids = [], [], [], []
    g = np.asarray(gravity, dtype=float)
    gmag = np.linalg.norm(g)
    up = -g / gmag if gmag > 0 else np.zeros(dimension)
    for i, b in enumerate(blocks):
        x = block_positions(b.lower, b.upper, dx, key=f"fluid.blocks[{i}].upper")
        v = np.zeros_like(x)
        if b.velocity is not None:
            v[:] = np.asarray(b.velocity, dtype=float)
        p = np.zeros(len(x))
        if b.hydrostatic and gmag > 0:
            p = hydrostatic_pressure(x, np.max(x @ up), params.rho0, g)
        xs.append(x), vs.append(v), ps.append(p), ids.append(np.full(len(x), i))
    x = np.concatenate(xs)
    v = np.concatenate(vs)
    if params.initial is not None:
        if params.tank is None:
            raise ValueError("fluid.initial: an analytic initial flow needs [fluid.tank] for its box")
        v = taylor_green_velocity(x, params.initial.U, params.tank.lower, params.tank.upper)
    return FluidLattice(x=x, v=v, p=np.concatenate(ps), volume=dx ** dimension,
                        block=np.concatenate(ids))
