"""First-order SPH operators on a CSR neighbour list (METHOD.md section 1, eqs 5-6).

The pair operators take a :class:`~fluid_solver.neighbours.NeighbourList` ``nl`` and unpack
it for a numba kernel (``_name``, ``@njit(cache=True, parallel=True)`` over query particles i,
reading the pairs ``ptr[i]:ptr[i+1]``); the kernels are importable too.  Per-particle arrays
(``vol``, fields) have one row per particle of ``x`` (ghosts included, length n_total); results
have one row per query particle (n_query).

Row kernels (``_name_row``, ``inline="always"``) receive ``dim`` as a literal 2 or 3 from the
dispatching loop, so their small loops have constant trip counts (measured 1.1-1.5x faster);
one code path serves both dimensions.

Conventions: ``xij = x_j - x_i``, ``V_j = m_j / rho_j``, ``gw_ij = grad_i W(|x_ij|)
= -W'(r) xij / r`` so that ``xij . gw_ij > 0``.

Pair vectors are not stored (neighbours.py): every pass recomputes x_ij from ``nl.x``
(``neighbours.pair_vector``; cell-sorted rows, so the gathers hit the cache) and the kernel
gradient as ``gw_ij = F_ij x_ij`` from the one number per pair that is kept, the radial factor
F_ij = -W'(r_ij)/r_ij (recomputing it too, square root and kernel polynomial, made the
compute-bound full-inverse weights pass 1.6x slower; with F stored it is 0.9x the old time).
The ``gw`` argument of the operators is therefore a :class:`KernelGradients` (F per pair, from
``pair_geometry`` or ``kernel_gradients``), not an (nnz, dim) array; ``np.asarray(gw)`` gives
that array for tests and inspection.  A pass now streams 12 bytes per pair (index, F) where it
read up to 60 (index, x_ij, r, gw in 3D); the pair arrays of a step shrink from 68 to 20 bytes
per pair (index, F, Laplacian weight).

API notes (deviations from / additions to the brief):

* ``correction_matrices(nl, gw, vol, *, min_singular=0.1)``: ``L_i = M_i^{-1}``,
  ``M_i = sum_j V_j gw_ij (x) xij``.  Where ``M_i`` is ill-conditioned (free surface, few
  neighbours: Frobenius norm of ``M_i^{-1}`` above ``1/min_singular``, or det <= 0) the
  clamped pseudo-inverse ``V diag(1/max(s_k, min_singular)) U^T`` (SVD ``M = U S V^T``) is used
  instead: bounded (|L| <= 1/min_singular), equal to the inverse in every well-resolved direction.
  In a full neighbourhood M ~ I; in a half space M = I/2, so the fallback only hits thin sheets,
  splashes and isolated particles.
* ``free_surface(density, *, reference, threshold, min_eigenvalue=None, eigen_threshold=0.65)``:
  detection by particle number density (``number_density / reference < threshold``, METHOD.md;
  ``threshold`` is fluid.surface_threshold), optionally vetoed by the smallest eigenvalue of
  ``sym(L_i^{-1})`` (``moment_min_eigenvalue(nl, gw, vol)``), which is robust to disorder.
  ``reference_number_density(dx, h, dim, kind)`` gives the reference of a full lattice.
  ``near_surface(nl, surface)`` marks particles that are or neighbour a surface particle.
* ``gradient_tensor(nl, gw, vol, L, v)`` -> (n_query, m, dim), ``[i, a, b] = d v_a / d x_b``
  (for the shifting field correction of vector fields).
* ``pair_geometry(nl, vol, h, dim, kind, *, min_singular=0.1)`` -> (gw, L, number density): the
  three fused into one pass over the pairs (same results; faster where memory-bound).

Elsewhere (same brief):

* ``kernel.kernel_code(name)`` / ``laplacian.laplacian_code(name)``: name -> code, ValueError
  naming fluid.kernel / fluid.laplacian and the valid names; ``kernel.kernel_gradient_factor``
  (-W'/r).
* ``neighbours.NeighbourList`` has ``n_query``, ``nnz``, ``dim`` properties; the grid
  ``[lower, upper]`` must enclose the ghosts too.
* ``laplacian.laplacian_weights(..., *, pivot_tol=1e-6, return_fallbacks=False)``.
* ``shifting.ops_shift(nl, gw, vol, L, v, *, dt, h, dx, dim, kind, surface_mask,
  near_surface_mask, A, max_fraction)``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np
from numba import njit, prange

from . import workspace as _ws
from .kernel import (FASTMATH, FASTMATH_GATHER, QUINTIC_SPLINE, WENDLAND_C2,
                     kernel_gradient_factor, kernel_w, specialised)
from .neighbours import NeighbourList, pair_vector


@dataclass(frozen=True, eq=False)
class KernelGradients:
    """The kernel gradients gw_ij = F_ij x_ij of the pairs of ``nl``, kept as the radial factor
    ``f`` (nnz,) F_ij = -W'(r_ij)/r_ij of kernel ``kind`` and smoothing length ``h``; the passes
    recompute x_ij from ``nl.x`` (module notes).

    ``np.asarray(gw)`` and ``gw[key]`` give the (nnz, dim) array (computed on first use, then
    kept: tests, reference checks)."""
    nl: NeighbourList
    h: float
    kind: int
    f: np.ndarray
    _array: list = field(default_factory=list, repr=False)

    @property
    def shape(self):
        return (self.nl.nnz, self.nl.dim)

    def array(self) -> np.ndarray:
        if not self._array:
            nl = self.nl
            self._array.append(_kernel_gradients(nl.ptr, nl.idx, nl.x, nl.box, self.f))
        return self._array[0]

    def __array__(self, dtype=None, copy=None):
        a = self.array()
        return a if dtype is None else a.astype(dtype)

    def __getitem__(self, key):
        return self.array()[key]

    def __len__(self):
        return self.nl.nnz


def _pass_args(nl, gw):
    """(ptr, idx, x, box, F) of a pass over nl's pairs with the kernel gradients gw."""
    if not isinstance(gw, KernelGradients):
        raise TypeError(f"gw: expected the KernelGradients of pair_geometry or "
                        f"kernel_gradients (the pair vectors are recomputed in each pass), "
                        f"got {type(gw).__name__}")
    if gw.nl is not nl:
        raise ValueError("gw: these kernel gradients belong to another neighbour list")
    return nl.ptr, nl.idx, nl.x, nl.box, gw.f


@njit(cache=True, inline="always")
def _apply_weights_row(i, ptr, idx, w, f, out):
    """out[i] = sum_p w[p] (f[idx[p]] - f[i]) over row i, f and out (n, m); a velocity
    (m = 3) in one sweep over the row."""
    m = f.shape[1]
    if m == 3:
        f0 = f[i, 0]
        f1 = f[i, 1]
        f2 = f[i, 2]
        a0 = a1 = a2 = 0.0
        for p in range(np.uint64(ptr[i]), np.uint64(ptr[i + 1])):
            j = np.uint64(idx[p])
            wp = w[p]
            a0 += wp * (f[j, 0] - f0)
            a1 += wp * (f[j, 1] - f1)
            a2 += wp * (f[j, 2] - f2)
        out[i, 0] = a0
        out[i, 1] = a1
        out[i, 2] = a2
        return
    for c in range(m):
        fi = f[i, c]
        acc = 0.0
        for p in range(np.uint64(ptr[i]), np.uint64(ptr[i + 1])):
            acc += w[p] * (f[np.uint64(idx[p]), c] - fi)
        out[i, c] = acc


@njit(cache=True, parallel=True, fastmath=FASTMATH_GATHER)
def apply_weights(ptr, idx, w, f):
    """sum_p w[p] (f[idx[p]] - f[i]) per row, f (n_total, m) -> (n_query, m)
    (laplacian.laplacian_apply).  A pass of its own: done inside the weight passes, right
    after each row's weights, the same sums cost 22 ms per 3D 100k step (their FASTMATH
    vectorised them on gathers), 7 ms here."""
    n = ptr.shape[0] - 1
    out = np.empty((n, f.shape[1]))
    for i in prange(n):
        _apply_weights_row(i, ptr, idx, w, f, out)
    return out


@njit(cache=True, inline="always")
def pair_distance(d):
    """|d| of a pair vector d (a 3-tuple from neighbours.pair_vector)."""
    return np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])


@njit(cache=True, inline="always")
def _kernel_gradients_row(i, ptr, idx, x, box, f, dim, gw):
    for p in range(ptr[i], ptr[i + 1]):
        d = pair_vector(x, box, i, idx[p], dim)
        for a in range(dim):
            gw[p, a] = f[p] * d[a]


@njit(cache=True, parallel=True)
def _kernel_gradients(ptr, idx, x, box, f):
    """gw_ij = grad_i W = -W'(r) xij / r = F_ij x_ij for every pair, (nnz, dim)."""
    n = ptr.shape[0] - 1
    dim = x.shape[1]
    gw = np.empty((idx.shape[0], dim))
    for i in prange(n):
        if dim == 2:
            _kernel_gradients_row(i, ptr, idx, x, box, f, 2, gw)
        else:
            _kernel_gradients_row(i, ptr, idx, x, box, f, 3, gw)
    return gw


@njit(cache=True, inline="always")
def _gradient_factors_row(i, ptr, idx, x, box, h, dim, kind, f):
    for p in range(ptr[i], ptr[i + 1]):
        d = pair_vector(x, box, i, idx[p], dim)
        f[p] = kernel_gradient_factor(pair_distance(d), h, dim, kind)


@njit(cache=True, parallel=True)
def _gradient_factors(ptr, idx, x, box, h, kind):
    """F_ij = -W'(r_ij) / r_ij for every pair, (nnz,)."""
    n = ptr.shape[0] - 1
    dim = x.shape[1]
    f = np.empty(idx.shape[0])
    for i in prange(n):
        if dim == 2:
            _gradient_factors_row(i, ptr, idx, x, box, h, 2, kind, f)
        else:
            _gradient_factors_row(i, ptr, idx, x, box, h, 3, kind, f)
    return f


def kernel_gradients(nl, h, dim, kind):
    """Kernel gradients of every pair: a KernelGradients (``np.asarray`` -> (nnz, dim))."""
    if int(dim) != nl.dim:
        raise ValueError(f"kernel_gradients: dim {dim} does not match the neighbour list "
                         f"({nl.dim})")
    f = _gradient_factors(nl.ptr, nl.idx, nl.x, nl.box, float(h), int(kind))
    return KernelGradients(nl, float(h), int(kind), f)


@njit(cache=True, inline="always")
def _number_density_row(i, ptr, idx, x, box, vol, h, dim, kind, w0, out):
    s = vol[i] * w0
    for p in range(ptr[i], ptr[i + 1]):
        j = idx[p]
        s += vol[j] * kernel_w(pair_distance(pair_vector(x, box, i, j, dim)), h, dim, kind)
    out[i] = s


@njit(cache=True, parallel=True)
def _number_density(ptr, idx, x, box, vol, h, kind):
    """sum_j V_j W_ij + V_i W(0): the number-density proxy of <rho>_i / rho_0 (eq 4)."""
    n = ptr.shape[0] - 1
    dim = x.shape[1]
    out = np.empty(n)
    w0 = kernel_w(0.0, h, dim, kind)
    for i in prange(n):
        if dim == 2:
            _number_density_row(i, ptr, idx, x, box, vol, h, 2, kind, w0, out)
        else:
            _number_density_row(i, ptr, idx, x, box, vol, h, 3, kind, w0, out)
    return out


def number_density(nl, vol, h, dim, kind):
    """Number density sum_j V_j W_ij including the self term, (n_query,)."""
    return _number_density(nl.ptr, nl.idx, nl.x, nl.box, vol, float(h), int(kind))


@njit(cache=True)
def _inverse_small(m, out):
    """Inverse of a 2x2 / 3x3 matrix by cofactors; returns the determinant."""
    d = m.shape[0]
    if d == 2:
        det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
        if det != 0.0:
            out[0, 0] = m[1, 1] / det
            out[0, 1] = -m[0, 1] / det
            out[1, 0] = -m[1, 0] / det
            out[1, 1] = m[0, 0] / det
        return det
    c00 = m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]
    c01 = m[1, 2] * m[2, 0] - m[1, 0] * m[2, 2]
    c02 = m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]
    det = m[0, 0] * c00 + m[0, 1] * c01 + m[0, 2] * c02
    if det != 0.0:
        out[0, 0] = c00 / det
        out[1, 0] = c01 / det
        out[2, 0] = c02 / det
        out[0, 1] = (m[0, 2] * m[2, 1] - m[0, 1] * m[2, 2]) / det
        out[1, 1] = (m[0, 0] * m[2, 2] - m[0, 2] * m[2, 0]) / det
        out[2, 1] = (m[0, 1] * m[2, 0] - m[0, 0] * m[2, 1]) / det
        out[0, 2] = (m[0, 1] * m[1, 2] - m[0, 2] * m[1, 1]) / det
        out[1, 2] = (m[0, 2] * m[1, 0] - m[0, 0] * m[1, 2]) / det
        out[2, 2] = (m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]) / det
    return det


@njit(cache=True)
def _invert_or_clamp(m, out, limit2, min_singular):
    """out = m^{-1}, or the clamped pseudo-inverse V diag(1/max(s, min_singular)) U^T where
    det(m) <= 0 or |m^{-1}|_F^2 > limit2 (module notes)."""
    dim = m.shape[0]
    det = _inverse_small(m, out)
    if det > 0.0:
        f2 = 0.0
        for a in range(dim):
            for b in range(dim):
                f2 += out[a, b] * out[a, b]
        if f2 <= limit2:
            return
    u, s, vt = np.linalg.svd(m)
    for k in range(dim):
        s[k] = 1.0 / max(s[k], min_singular)
    for a in range(dim):
        for b in range(dim):
            acc = 0.0
            for k in range(dim):
                acc += vt[k, a] * s[k] * u[b, k]
            out[a, b] = acc


@njit(cache=True, inline="always")
def _moment_row(i, ptr, idx, x, box, f, vol, dim):
    """M_i = sum_j V_j gw_ij (x) x_ij (eq 6)."""
    m = np.zeros((dim, dim))
    for p in range(ptr[i], ptr[i + 1]):
        j = idx[p]
        d = pair_vector(x, box, i, j, dim)
        v = vol[j]
        for a in range(dim):
            g = v * (f[p] * d[a])
            for b in range(dim):
                m[a, b] += g * d[b]
    return m


@njit(cache=True, parallel=True)
def _correction_matrices(ptr, idx, x, box, f, vol, min_singular):
    """L_i = (sum_j V_j gw_ij (x) x_ij)^{-1}, clamped pseudo-inverse where ill-conditioned (eq 6)."""
    n = ptr.shape[0] - 1
    dim = x.shape[1]
    out = np.empty((n, dim, dim))
    limit2 = 1.0 / (min_singular * min_singular)
    for i in prange(n):
        if dim == 2:
            m = _moment_row(i, ptr, idx, x, box, f, vol, 2)
        else:
            m = _moment_row(i, ptr, idx, x, box, f, vol, 3)
        _invert_or_clamp(m, out[i], limit2, min_singular)
    return out


def correction_matrices(nl, gw, vol, *, min_singular=0.1):
    """Bonet-Lok correction matrices L_i (eq 6), (n_query, dim, dim); see module notes."""
    return _correction_matrices(*_pass_args(nl, gw), vol, float(min_singular))


@njit(cache=True, inline="always")
def _sym_min_eigenvalue(m, dim):
    """Smallest eigenvalue of (m + m^T) / 2 for a 2x2 / 3x3 m, in closed form (the trigonometric
    solution of the characteristic cubic in 3D: no LAPACK call per particle)."""
    if dim == 2:
        mean = 0.5 * (m[0, 0] + m[1, 1])
        dif = 0.5 * (m[0, 0] - m[1, 1])
        off = 0.5 * (m[0, 1] + m[1, 0])
        return mean - np.sqrt(dif * dif + off * off)
    a01 = 0.5 * (m[0, 1] + m[1, 0])
    a02 = 0.5 * (m[0, 2] + m[2, 0])
    a12 = 0.5 * (m[1, 2] + m[2, 1])
    q = (m[0, 0] + m[1, 1] + m[2, 2]) / 3.0
    b00, b11, b22 = m[0, 0] - q, m[1, 1] - q, m[2, 2] - q
    p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * (a01 * a01 + a02 * a02 + a12 * a12)
    if p2 <= 1e-30 * (q * q + 1e-300):
        return q
    pp = np.sqrt(p2 / 6.0)
    det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
           + a02 * (a01 * a12 - b11 * a02)) / (pp * pp * pp)
    r = min(max(0.5 * det, -1.0), 1.0)
    phi = np.arccos(r) / 3.0
    return q + 2.0 * pp * np.cos(phi + 2.0 * np.pi / 3.0)


@njit(cache=True, inline="always")
def _geometry_row(i, ptr, idx, x, box, vol, h, dim, kind, w0, f, L, dens, lam, limit2,
                  min_singular, morris, eta2, mw, s, m):
    """Row i of _pair_geometry.  Its x_ij and V_j are gathered first into the contiguous
    scratch s (4 x the row length): the kernel, moment and density sums then run over
    contiguous data, which LLVM vectorises (as in laplacian._gather_row; the pass measured
    4.7 -> 2.9 ms for the 2D 25k dam break, 10-15 % less in 3D, where the gathers dominate).
    m: (dim, dim) scratch for the moment matrix M_i = sum_j V_j F_ij x_ij (x) x_ij (eq 6,
    symmetric)."""
    p0 = ptr[i]
    n = ptr[i + 1] - p0
    for k in range(n):      # (unsigned gathers, kernel.py; k signed for the sums below)
        j = np.uint64(idx[np.uint64(p0 + k)])
        d = pair_vector(x, box, i, j, dim)
        s[0, k] = d[0]
        s[1, k] = d[1]
        s[2, k] = d[2]
        s[3, k] = vol[j]
    nd = vol[i] * w0
    m00 = m01 = m02 = m11 = m12 = m22 = 0.0
    for k in range(n):
        d0 = s[0, k]
        d1 = s[1, k]
        d2 = s[2, k]
        v = s[3, k]
        r2 = d0 * d0 + d1 * d1 + d2 * d2
        r = np.sqrt(r2)
        fp = kernel_gradient_factor(r, h, dim, kind)
        f[p0 + k] = fp
        nd += v * kernel_w(r, h, dim, kind)
        vf = v * fp
        m00 += vf * d0 * d0
        m01 += vf * d0 * d1
        m11 += vf * d1 * d1
        if dim == 3:
            m02 += vf * d0 * d2
            m12 += vf * d1 * d2
            m22 += vf * d2 * d2
        if morris:      # laplacian._morris_row, the same arithmetic
            mw[p0 + k] = 2.0 * vf * r2 / (r2 + eta2)
    m[0, 0] = m00
    m[0, 1] = m[1, 0] = m01
    m[1, 1] = m11
    if dim == 3:
        m[0, 2] = m[2, 0] = m02
        m[1, 2] = m[2, 1] = m12
        m[2, 2] = m22
    dens[i] = nd
    lam[i] = _sym_min_eigenvalue(m, dim)
    _invert_or_clamp(m, L[i], limit2, min_singular)


@njit(cache=True, inline="always")
def _pair_geometry_rows(ptr, idx, x, box, vol, h, min_singular, f, morris, mw, nblock, max_row,
                        dim, kind):
    """Kernel gradient factors F_ij (into f), correction matrices (eq 6), number density and
    lambda_min of the moment matrix in one pass over the pairs; with ``morris`` also the Morris
    Laplacian weights (into mw), which need nothing else (a pass of their own over the pairs
    cost 2.2 ms per 2D 25k step).  The row code is specialised on the kernel as on the
    dimension (literals, _PAIR_GEOMETRY: with a run-time kind the kernel's constants and
    cut-off test stayed in the pair loop, the 3D divergence with F recomputed per pair
    measured 1.4x slower).  The rows run in ``nblock`` blocks, each with its own scratch for
    the longest row ``max_row``."""
    n = ptr.shape[0] - 1
    L = np.empty((n, dim, dim))
    dens = np.empty(n)
    lam = np.empty(n)
    w0 = kernel_w(0.0, h, dim, kind)
    lim = 1.0 / (min_singular * min_singular)
    eta2 = (0.1 * h) ** 2       # laplacian.py's Morris eta = 0.1 h
    for blk in prange(nblock):
        s = np.empty((4, max_row))
        m = np.empty((dim, dim))
        for i in range(blk * n // nblock, (blk + 1) * n // nblock):
            _geometry_row(i, ptr, idx, x, box, vol, h, dim, kind, w0, f, L, dens, lam, lim,
                          min_singular, morris, eta2, mw, s, m)
    return L, dens, lam


def _pair_geometry_variant(dim, kind):
    def pair_geometry_pass(ptr, idx, x, box, vol, h, min_singular, f, morris, mw, nblock,
                           max_row):
        return _pair_geometry_rows(ptr, idx, x, box, vol, h, min_singular, f, morris, mw,
                                   nblock, max_row, dim, kind)
    return specialised(pair_geometry_pass, "_pair_geometry", FASTMATH, dim=dim, kind=kind)


#: the geometry pass per (dim, kernel), compiled on first use (kernel.specialised)
_PAIR_GEOMETRY = {(d, k): _pair_geometry_variant(d, k) for d in (2, 3)
                  for k in (WENDLAND_C2, QUINTIC_SPLINE)}


def pair_geometry(nl, vol, h, dim, kind, *, min_singular=0.1, return_eigenvalue=False,
                  morris_weights=False, apply_to=None, workspace=None):
    """(gw, L, number density) = kernel_gradients, correction_matrices, number_density fused
    into one pass over the pairs; with ``return_eigenvalue`` also moment_min_eigenvalue, with
    ``morris_weights`` also the Morris Laplacian weights (laplacian.laplacian_weights with
    model morris), and with ``apply_to`` (a field (n_total, m), with ``morris_weights``) also
    their Laplacian of it (``apply_weights``), last.  With a ``workspace`` the factors
    F of gw (and the weights) are views of its buffers (valid until the next step)."""
    if int(dim) != nl.dim:
        raise ValueError(f"pair_geometry: dim {dim} does not match the neighbour list "
                         f"({nl.dim})")
    f = _ws.get(workspace, "geometry.f", nl.nnz)
    mw = _ws.get(workspace, "laplacian.w", nl.nnz if morris_weights else 0)
    if apply_to is not None and not morris_weights:
        raise ValueError("pair_geometry: apply_to needs morris_weights=True")
    n = nl.n_query
    fa = None if apply_to is None else field_rows(nl, apply_to, "pair_geometry")
    if int(kind) not in (WENDLAND_C2, QUINTIC_SPLINE):
        raise ValueError(f"fluid.kernel: unknown kernel code {kind}")
    L, dens, lam = _PAIR_GEOMETRY[nl.dim, int(kind)](
        nl.ptr, nl.idx, nl.x, nl.box, vol, float(h), float(min_singular), f,
        bool(morris_weights), mw, min(n, 16 * numba.get_num_threads()), nl.max_row)
    gw = KernelGradients(nl, float(h), int(kind), f)
    out = (gw, L, dens, lam) if return_eigenvalue else (gw, L, dens)
    if morris_weights:
        out += (mw,)
    return out + (apply_weights(nl.ptr, nl.idx, mw, fa),) if apply_to is not None else out


def field_rows(nl, f, who):
    """f as a contiguous float (n_total, m) array over nl's points, for apply_weights."""
    f = np.ascontiguousarray(f, dtype=np.float64)
    if f.ndim != 2 or f.shape[0] != nl.x.shape[0]:
        raise ValueError(f"{who}: apply_to must have shape ({nl.x.shape[0]}, m)")
    return f


@njit(cache=True, inline="always")
def _gradient_row(i, ptr, idx, x, box, gf, vol, L, f, dim, out):
    """Row i of _gradient; scalar sums (no array per row; pair_vector pads d[2] = 0 in 2D)."""
    fi = f[i]
    a0 = a1 = a2 = 0.0
    for p in range(np.uint64(ptr[i]), np.uint64(ptr[i + 1])):
        j = np.uint64(idx[p])
        d = pair_vector(x, box, i, j, dim)
        c = vol[j] * (f[j] - fi) * gf[p]
        a0 += c * d[0]
        a1 += c * d[1]
        a2 += c * d[2]
    for a in range(dim):
        out[i, a] = L[i, a, 0] * a0 + L[i, a, 1] * a1 + (L[i, a, 2] * a2 if dim == 3 else 0.0)


@njit(cache=True, parallel=True, fastmath=FASTMATH_GATHER)
def _gradient(ptr, idx, x, box, gf, vol, L, f):
    """<grad f>_i = L_i sum_j V_j (f_j - f_i) gw_ij (eq 5), gw_ij = F_ij x_ij (gf = F)."""
    n = ptr.shape[0] - 1
    dim = x.shape[1]
    out = np.empty((n, dim))
    for i in prange(n):
        if dim == 2:
            _gradient_row(i, ptr, idx, x, box, gf, vol, L, f, 2, out)
        else:
            _gradient_row(i, ptr, idx, x, box, gf, vol, L, f, 3, out)
    return out


def gradient(nl, gw, vol, L, f):
    """Corrected gradient of a scalar field f (n_total,), (n_query, dim) (eq 5)."""
    return _gradient(*_pass_args(nl, gw), vol, L, np.ascontiguousarray(f, dtype=np.float64))


@njit(cache=True, inline="always")
def _pressure_gradient_row(i, ptr, idx, x, box, gf, vol, L, p, rg, peak, image_of, dim, out):
    """_gradient_row for the pressure, with the reference of a peak (see pressure_gradient);
    rg = rho0 g (3 entries)."""
    a0 = a1 = a2 = 0.0          # sum_j V_j (p_j - p_i) gw_ij
    s0 = s1 = s2 = 0.0          # sum_j V_j gw_ij
    top = -np.inf               # max of p*_j - p*_i, p* = p - rho0 g . x, own images left out
    pi = p[i]
    for q in range(np.uint64(ptr[i]), np.uint64(ptr[i + 1])):
        j = np.uint64(idx[q])
        d = pair_vector(x, box, i, j, dim)
        vf = vol[j] * gf[q]
        dp = p[j] - pi
        c = vf * dp
        a0 += c * d[0]
        a1 += c * d[1]
        s0 += vf * d[0]
        s1 += vf * d[1]
        ds = dp - (rg[0] * d[0] + rg[1] * d[1])
        if dim == 3:
            a2 += c * d[2]
            s2 += vf * d[2]
            ds -= rg[2] * d[2]
        if image_of[j] != i:
            top = max(top, ds)
    if peak[i] and top < 0.0:       # p*_i above every neighbour: the highest is the reference
        a0 -= top * s0
        a1 -= top * s1
        a2 -= top * s2
    for a in range(dim):
        out[i, a] = L[i, a, 0] * a0 + L[i, a, 1] * a1 + (L[i, a, 2] * a2 if dim == 3 else 0.0)


@njit(cache=True, parallel=True, fastmath=FASTMATH_GATHER)
def _pressure_gradient(ptr, idx, x, box, gf, vol, L, p, rg, peak, image_of):
    n = ptr.shape[0] - 1
    dim = x.shape[1]
    out = np.empty((n, dim))
    for i in prange(n):
        if dim == 2:
            _pressure_gradient_row(i, ptr, idx, x, box, gf, vol, L, p, rg, peak, image_of, 2,
                                   out)
        else:
            _pressure_gradient_row(i, ptr, idx, x, box, gf, vol, L, p, rg, peak, image_of, 3,
                                   out)
    return out


def pressure_gradient(nl, gw, vol, L, p, *, rho_g, peak_rows, image_of=None):
    """The corrected pressure gradient of the corrector (eq 5 with eq 3), measured at a
    pressure peak from its highest neighbour: at a row of ``peak_rows`` whose dynamic pressure
    p* = p - rho0 g . x exceeds that of every neighbour but its own wall images (which carry
    its p*, eqs 13-14), the sum takes p*_j - max_k p*_k for p*_j - p*_i, k over those
    neighbours.  Then the particle's excess over its highest neighbour pushes it off its own
    images, which the difference form leaves without effect.

    Why: the difference form at a peak follows the asymmetry of the support.  In the traces of
    the coarse beach, PPE unknowns in the run-up film, pressed against the slope by their own
    images (eq 4's density term), took 9-19 kPa; the own image exerted nothing, the
    free-surface (p = 0) particles of the film lay between the unknown and the wall, and the
    difference form drove it into the wall at up to 3 m/s, faster each step as its image came
    closer.  The added term,
    (p*_i - max_k p*_k) L_i sum_j V_j gw_ij, goes to 0 as the peak flattens (the gradient is
    continuous in p; elsewhere nothing changes: exact for linear fields, and a hydrostatic p*
    is uniform).  ``rho_g``: rho0 g (dim,); ``peak_rows``: (n_query,) mask of the rows allowed
    the reference (the PPE unknowns: a p = 0 splash particle above its neighbours would be
    pushed off them); ``image_of``: (n_total,) the real particle each row mirrors (-1 for the
    real rows; None: no images).  The solver uses it with fluid.peak_gradient (off by default:
    its description gives the measured gain and cost; in 3D the neighbours of a film particle
    across the film share its p*, so few rows are peaks)."""
    rg = np.zeros(3)
    rg[:nl.dim] = np.asarray(rho_g, dtype=np.float64)
    peak = np.ascontiguousarray(peak_rows, dtype=np.bool_)
    if peak.shape != (nl.n_query,):
        raise ValueError(f"pressure_gradient: peak_rows must have shape ({nl.n_query},)")
    n_total = nl.x.shape[0]
    image_of = (np.full(n_total, -1, dtype=np.int64) if image_of is None
                else np.ascontiguousarray(image_of, dtype=np.int64))
    if image_of.shape != (n_total,):
        raise ValueError(f"pressure_gradient: image_of must have shape ({n_total},)")
    return _pressure_gradient(*_pass_args(nl, gw), vol, L,
                              np.ascontiguousarray(p, dtype=np.float64), rg, peak, image_of)


@njit(cache=True, inline="always")
def _gradient_tensor_row(i, ptr, idx, x, box, gf, vol, L, v, dim, out):
    m = v.shape[1]
    acc = np.zeros((m, dim))
    for p in range(ptr[i], ptr[i + 1]):
        j = idx[p]
        d = pair_vector(x, box, i, j, dim)
        vf = vol[j] * gf[p]
        for c in range(m):
            dv = vf * (v[j, c] - v[i, c])
            for a in range(dim):
                acc[c, a] += dv * d[a]
    for c in range(m):
        for a in range(dim):
            s = 0.0
            for b in range(dim):
                s += L[i, a, b] * acc[c, b]
            out[i, c, a] = s


@njit(cache=True, parallel=True, fastmath=FASTMATH_GATHER)
def _gradient_tensor(ptr, idx, x, box, gf, vol, L, v):
    """[i, a, b] = L_i sum_j V_j (v_ja - v_ia) gw_ij (eq 5 per component)."""
    n = ptr.shape[0] - 1
    dim = x.shape[1]
    out = np.empty((n, v.shape[1], dim))
    for i in prange(n):
        if dim == 2:
            _gradient_tensor_row(i, ptr, idx, x, box, gf, vol, L, v, 2, out)
        else:
            _gradient_tensor_row(i, ptr, idx, x, box, gf, vol, L, v, 3, out)
    return out


def gradient_tensor(nl, gw, vol, L, v):
    """Corrected gradient of a vector field v (n_total, m): (n_query, m, dim), [i,a,b] = dv_a/dx_b."""
    return _gradient_tensor(*_pass_args(nl, gw), vol, L,
                            np.ascontiguousarray(v, dtype=np.float64))


@njit(cache=True, inline="always")
def _divergence_row(i, ptr, idx, x, box, gf, vol, L, v, dim, out):
    """Row i of _divergence: sum_ab L_i[a, b] acc[b, a], acc[c, e] = sum_j V_j gw_c (v_j -
    v_i)_e, in scalar sums a_ce (an array per row: the 2D 25k pass 1.31-1.34 against 0.74-0.88
    ms)."""
    vi0 = v[i, 0]
    vi1 = v[i, 1]
    vi2 = v[i, 2] if dim == 3 else 0.0
    a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
    for p in range(np.uint64(ptr[i]), np.uint64(ptr[i + 1])):
        j = np.uint64(idx[p])
        d = pair_vector(x, box, i, j, dim)
        vf = vol[j] * gf[p]
        u0 = v[j, 0] - vi0
        u1 = v[j, 1] - vi1
        g0 = vf * d[0]
        g1 = vf * d[1]
        a00 += g0 * u0
        a01 += g0 * u1
        a10 += g1 * u0
        a11 += g1 * u1
        if dim == 3:
            u2 = v[j, 2] - vi2
            g2 = vf * d[2]
            a02 += g0 * u2
            a12 += g1 * u2
            a20 += g2 * u0
            a21 += g2 * u1
            a22 += g2 * u2
    s = L[i, 0, 0] * a00 + L[i, 0, 1] * a10 + L[i, 1, 0] * a01 + L[i, 1, 1] * a11
    if dim == 3:
        s += (L[i, 0, 2] * a20 + L[i, 1, 2] * a21 + L[i, 2, 0] * a02 + L[i, 2, 1] * a12
              + L[i, 2, 2] * a22)
    out[i] = s


@njit(cache=True, parallel=True, fastmath=FASTMATH_GATHER)
def _divergence(ptr, idx, x, box, gf, vol, L, v):
    """<div v>_i = sum_j V_j (v_j - v_i) . (L_i gw_ij) (eq 5, trace of the gradient)."""
    n = ptr.shape[0] - 1
    dim = x.shape[1]
    out = np.empty(n)
    for i in prange(n):
        if dim == 2:
            _divergence_row(i, ptr, idx, x, box, gf, vol, L, v, 2, out)
        else:
            _divergence_row(i, ptr, idx, x, box, gf, vol, L, v, 3, out)
    return out


def divergence(nl, gw, vol, L, v):
    """Corrected divergence of a vector field v (n_total, dim), (n_query,)."""
    return _divergence(*_pass_args(nl, gw), vol, L, np.ascontiguousarray(v, dtype=np.float64))


def reference_number_density(dx, h, dim, kind):
    """Number density of a particle inside a full square/cubic lattice of spacing dx (V = dx^dim)."""
    from .kernel import support_radius
    n = int(np.ceil(support_radius(kind, h) / dx)) + 1
    axis = np.arange(-n, n + 1) * dx
    grid = np.stack(np.meshgrid(*([axis] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
    r = np.sqrt(np.sum(grid * grid, axis=1))
    w = np.array([kernel_w(float(q), float(h), int(dim), int(kind)) for q in r])
    return float(np.sum(w) * dx ** dim)


@njit(cache=True, parallel=True)
def _moment_min_eigenvalue(ptr, idx, x, box, f, vol):
    """Smallest eigenvalue of the symmetric part of M_i = L_i^{-1} = sum_j V_j gw_ij (x) x_ij."""
    n = ptr.shape[0] - 1
    dim = x.shape[1]
    out = np.empty(n)
    for i in prange(n):
        if dim == 2:
            out[i] = _sym_min_eigenvalue(_moment_row(i, ptr, idx, x, box, f, vol, 2), 2)
        else:
            out[i] = _sym_min_eigenvalue(_moment_row(i, ptr, idx, x, box, f, vol, 3), 3)
    return out


def moment_min_eigenvalue(nl, gw, vol):
    """lambda_min of sym(L_i^{-1}) per query particle: ~1 inside the fluid, ~0.5 at a flat free
    surface, ~0 for isolated particles (METHOD.md's eigenvalue criterion)."""
    return _moment_min_eigenvalue(*_pass_args(nl, gw), vol)


def free_surface(density, *, reference, threshold, min_eigenvalue=None, eigen_threshold=0.65,
                 sparse_eigenvalue=None, sparse_threshold=0.4):
    """Free-surface mask: number density / reference < threshold (fluid.surface_threshold),
    and, when ``min_eigenvalue`` (from :func:`moment_min_eigenvalue`) is given, also
    lambda_min < eigen_threshold.

    The eigenvalue veto keeps disordered interior particles from being flagged: on particles
    jittered by +-0.25 dx the interior number density dips to 0.88 of the lattice value (it stays
    above 0.95 only for jitter <~ 0.1 dx), while lambda_min stays above 0.8 there and is ~0.52 in
    the top layer (measured, Wendland C2, h = 1.5 dx).

    ``sparse_eigenvalue`` (lambda_min again) adds the particles whose support is mostly empty,
    lambda_min < ``sparse_threshold``, whatever their number density.  Near a wall the number
    density counts the mirror images, the particle's own image included (at 2 d for a particle
    d in front of the wall): a lone particle in a corner has 0.81 of the lattice value, with two
    real neighbours more than 0.95, and a one-layer film on the floor 0.73-0.90, so such
    particles were taken as interior and got PPE rows that answer an impact with 50-230 kPa
    (measured in the dam breaks).  lambda_min sees through the images (a close image adds little
    to the moment matrix): lone particle 0, lone in a corner 0.08, one-layer floor film 0.16-0.34,
    three particles in a corner 0.38-0.65, while a full lattice gives 1, a flat free surface 0.5
    and the wall layer of a bulk (even one particle pushed to the wall clearance) 0.93-1.  The
    solver takes 0.55 (solver.SPARSE_EIGENVALUE): one-sided supports at a wall, lambda_min
    0.47-0.53 with the images lifting the number density to 0.97-1.01, took 40-180 kPa at 0.4.
    """
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"fluid.surface_threshold: {threshold} must lie in (0, 1)")
    mask = np.asarray(density) < threshold * reference
    if min_eigenvalue is not None:
        mask &= np.asarray(min_eigenvalue) < eigen_threshold
    if sparse_eigenvalue is not None:
        mask |= np.asarray(sparse_eigenvalue) < sparse_threshold
    return mask


@njit(cache=True, parallel=True)
def _near_surface(ptr, idx, surface):
    n = ptr.shape[0] - 1
    out = np.zeros(n, dtype=np.bool_)
    ns = surface.shape[0]
    for i in prange(n):
        hit = surface[i]
        for p in range(ptr[i], ptr[i + 1]):
            j = idx[p]
            if j < ns and surface[j]:
                hit = True
                break
        out[i] = hit
    return out


@njit(cache=True)
def _near_surface_scatter(ptr, idx, surface):
    """near_surface from the surface rows' own neighbours: j is a neighbour of i exactly when i
    is one of j (the same distance test, |x_j - x_i| < radius, both ways), so marking the
    neighbours of the few surface particles gives the same mask for a fraction of the pairs."""
    n = surface.shape[0]
    out = surface.copy()
    for i in range(n):
        if surface[i]:
            for p in range(ptr[i], ptr[i + 1]):
                j = idx[p]
                if j < n:
                    out[j] = True
    return out


@njit(cache=True, parallel=True)
def _film_rows(ptr, idx, surface, near):
    n = near.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    for i in prange(n):
        if near[i] and not surface[i]:
            alone = True
            for p in range(ptr[i], ptr[i + 1]):
                j = idx[p]
                if j < n and not surface[j]:
                    alone = False
                    break
            out[i] = alone
    return out


def film_particles(nl, surface, near):
    """Particles that are not free surface but whose real neighbours all are, (n_query,):
    a particle riding a film of surface particles (on the wall-clearance layer of a beach
    after the run-up; a regular two-layer film is not one: its bottom layer is a chain of
    unknowns).  Their PPE row has no unknown but their own: p_i = -b_i / sum_j w_ij, which
    answered the converging
    flow of a film particle moving onto the wall-clearance layer with 10-43 kPa, and their
    one-sided corrected gradient then pulled them into the wall (a dam break on a beach:
    5.3 m/s, 5 % of the mechanical energy in one particle).  Only the rows of ``near``
    (near_surface) are read: every other particle has no surface neighbour."""
    return _film_rows(nl.ptr, nl.idx, np.ascontiguousarray(surface, dtype=np.bool_),
                      np.ascontiguousarray(near, dtype=np.bool_))


def near_surface(nl, surface):
    """Particles that are surface particles or have one within the support radius, (n_query,)."""
    surface = np.ascontiguousarray(surface, dtype=np.bool_)
    if surface.shape[0] == nl.n_query:     # every particle is a query row: symmetric pairs
        return _near_surface_scatter(nl.ptr, nl.idx, surface)
    return _near_surface(nl.ptr, nl.idx, surface)


@njit(cache=True, inline="always")
def _umbrella_row(i, ptr, idx, x, box, gf, vol, L, hm, dim):
    """The scan of Marrone et al. 2010 for row i: True when no neighbour (ghosts included)
    lies in the umbrella above i, the region around T = x_i + hm n_i, n_i = -L_i sum_j V_j gw_ij
    / |...| (the normal out of the fluid): a far neighbour (|x_ij| >= sqrt(2) hm) within hm of
    T, or a near one with |n . (x_j - T)| + |(x_j - T) across n| < hm.  A particle whose support
    is symmetric (|n| undefined) is not surface."""
    c0 = c1 = c2 = 0.0
    for p in range(ptr[i], ptr[i + 1]):
        d = pair_vector(x, box, i, idx[p], dim)
        vf = vol[idx[p]] * gf[p]
        c0 += vf * d[0]
        c1 += vf * d[1]
        c2 += vf * d[2]
    n0 = -(L[i, 0, 0] * c0 + L[i, 0, 1] * c1 + (L[i, 0, 2] * c2 if dim == 3 else 0.0))
    n1 = -(L[i, 1, 0] * c0 + L[i, 1, 1] * c1 + (L[i, 1, 2] * c2 if dim == 3 else 0.0))
    n2 = -(L[i, 2, 0] * c0 + L[i, 2, 1] * c1 + L[i, 2, 2] * c2) if dim == 3 else 0.0
    norm = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    if not norm > 0.0:
        return False
    n0 /= norm
    n1 /= norm
    n2 /= norm
    far2 = 2.0 * hm * hm
    for p in range(ptr[i], ptr[i + 1]):
        d = pair_vector(x, box, i, idx[p], dim)
        t0 = d[0] - hm * n0          # x_j - T
        t1 = d[1] - hm * n1
        t2 = d[2] - hm * n2
        along = t0 * n0 + t1 * n1 + t2 * n2
        across2 = max(t0 * t0 + t1 * t1 + t2 * t2 - along * along, 0.0)
        if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] >= far2:
            if t0 * t0 + t1 * t1 + t2 * t2 < hm * hm:
                return False
        elif abs(along) + np.sqrt(across2) < hm:
            return False
    return True


@njit(cache=True, parallel=True)
def _umbrella_rows(ptr, idx, x, box, gf, vol, L, hm, candidates):
    n = candidates.shape[0]
    dim = x.shape[1]
    out = np.zeros(n, dtype=np.bool_)
    for i in prange(n):
        if candidates[i]:
            if dim == 2:
                out[i] = _umbrella_row(i, ptr, idx, x, box, gf, vol, L, hm, 2)
            else:
                out[i] = _umbrella_row(i, ptr, idx, x, box, gf, vol, L, hm, 3)
    return out


def umbrella_surface(nl, gw, vol, L, candidates, hm):
    """Free-surface particles among ``candidates`` by the umbrella scan of Marrone et al. 2010
    (Fast free-surface detection and level-set function definition in SPH solvers, J. Comput.
    Phys. 229): the region of radius ``hm`` beyond the particle along its normal holds no
    neighbour, ghosts included (so a wall is no void).  It catches the top particle of a jet
    falling into a corner, whose number density and lambda_min (0.57-0.68) the wall images
    lift above the thresholds: as an interior particle it took the impact pressure and its
    one-sided gradient drove it on into the corner, 17 -> 184 kPa in 10 steps (the coarse dam
    break's late impacts; see solver.UMBRELLA_EIGENVALUE).  Only the candidate rows are read."""
    return _umbrella_rows(*_pass_args(nl, gw), vol, L, float(hm),
                          np.ascontiguousarray(candidates, dtype=np.bool_))
