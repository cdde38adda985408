"""The pressure Poisson solve (eq 4): preconditioners, Krylov loops and the lagged AMG hierarchy.

``solve_ppe`` solves A p = b for the CSR matrix of ``ppe.assemble_ppe`` (negative diagonal,
rows ``sum_j w_ij (p_j - p_i) = b_i``), warm-started from the last pressure; a solve that misses
its tolerance raises ``PressureSolveError`` with the relative residual reached.

Measured on 25k (2D) and 94k (3D) dam-break systems (/tmp/ppe_study/REPORT.md), the default path is

* ``amg``: a classical (Ruge-Stueben) hierarchy from pyamg, but the V-cycle is run here in numba:
  one hybrid Gauss-Seidel sweep before (forward) and after (backward) the coarse correction, the
  sweep parallel over ``numba.get_num_threads()`` contiguous row blocks (Gauss-Seidel inside a
  block, Jacobi across blocks; particles are cell-sorted, so blocks are spatially compact), a
  dense inverse on the coarsest level.  The cycle is symmetric (R = P^T, backward = adjoint of
  forward), so it preconditions CG on the symmetric Morris matrix.  GMRES and BiCGSTAB,
  which need no symmetry, get the V(0,1)-cycle (the post-smoothing only; not in the retry
  after a failed solve): more iterations, each cheaper (3D 100k: 9 of 3 ms V-cycles against 7
  of 9 ms; the solves of the benchmark dam breaks take 19 % less time in 3D, 9 % in 2D, see
  _krylov).
* the Krylov loops (CG, BiCGSTAB, GMRES) are numba loops with fused vector updates: scipy's
  loops cost Python overhead and a BLAS call per vector operation, which on 2 shared cores was
  a large part of a 25k-unknown solve.  ``auto_method`` picks CG for the symmetric Morris
  matrix, else restarted GMRES (fewer V-cycles than BiCGSTAB in 3D, and no breakdown).
* the hierarchy is reused over steps by ``LaggedPreconditioner``: the fine level always smooths
  with the *current* matrix, only the transfer P (rows mapped through particle ids) and the
  coarse operators are lagged.

Other choices: ``pyamg`` (the former path: pyamg's own V-cycle through scipy's Krylov loops),
``ilu`` (scipy spilu, through scipy's Krylov loops; ``auto`` uses it below ``AUTO_AMG_SIZE``
unknowns), ``jacobi`` and ``none`` (numba loops).  With ILU and pyamg every method runs
through scipy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit, prange

from . import workspace as _ws
from .kernel import FASTMATH, FASTMATH_GATHER


class PressureSolveError(RuntimeError):
    """The PPE solve did not reach its tolerance; ``residual`` is the relative residual reached."""

    def __init__(self, message, residual):
        super().__init__(message)
        self.residual = residual


@dataclass(frozen=True)
class PPESolution:
    p: np.ndarray         # (n_unknown,) pressure of the unknowns
    iterations: int
    residual: float       # relative residual ||b - A p|| / ||b||


#: preconditioner "auto" switches from ILU to AMG at this many unknowns (measured, setup + solve
#: from zero, nonsymmetric lattice test matrix: ILU wins at 1225 unknowns, AMG from 2500 on)
AUTO_AMG_SIZE = 2000
#: AMG levels with fewer unknowns than this run serial kernels (a parallel region costs ~10 us)
PARALLEL_MIN_ROWS = 3000
#: the hierarchy stops coarsening at this many unknowns; the coarsest level is solved densely
AMG_MAX_COARSE = 300
#: Ruge-Stueben strength threshold (pyamg's default)
AMG_THETA = 0.25
#: Ruge-Stueben interpolation (pyamg's ``interpolation``).  "direct", not pyamg's default
#: "classical", whose second pass (strong F-F connections, serial C++) took 1.6 of the 2.2 s of a
#: 3D 100k setup.  Fresh hierarchies on captured systems (7 3D, 13 2D): setup 8.5 -> 2.1 s (3D)
#: and 0.66 -> 0.42 s (2D) in all, with 8 % (3D) and 3 % (2D) more GMRES iterations.  With the
#: lagged rebuilds, 3D dam break, 250 steps from rest, twice: solve 114 / 105 -> 96 / 92 ms per
#: step, the whole step 450 / 430 -> 424 / 409 ms; 2D 25k to t* = 4: the same within the noise
#: (solve 12.0-13.1 against 13.2 ms per step, 9.47 iterations in both; morris with CG 10.9 /
#: 11.5 against 10.9 / 11.4)
AMG_INTERPOLATION = "direct"
#: the lagged hierarchy's rebuild threshold: a build's cost in BiCGSTAB (V(1,1)) iterations.
#: Measured with direct interpolation: 3D 100k 390-430 ms per build, 24.3 ms per iteration (16-18);
#: 2D 25k 33-40 ms and 2.49 ms (13-16).  (Classical interpolation: 1.2-1.7 s in 3D, 50-60 ms in
#: 2D, and 26 here.)  The 3D runs above with 12 and 26: 5 and 4 builds, the same solve time.
AMG_BUILD_ITERATIONS = 15.0
#: the AMG hierarchy and the fine-level smoother use A with the off-diagonals below this
#: fraction of sqrt(|a_ii a_jj|) lumped onto the diagonal (``filtered``); the Krylov loop keeps
#: the exact A.  Measured: 2D (28 entries per row) 0.02 -> 11.7 per row, same iteration count,
#: 0.05 breaks the hierarchy (5x the iterations); 3D (100 per row) 0.005 -> 31.5 per row, same
#: iterations, while 0.02 (18 per row) doubles the coarse-level complexity.  The 3D value is used
#: above AMG_FILTER_DENSE entries per row.
AMG_FILTER = 0.02
AMG_FILTER_3D = 0.005
AMG_FILTER_DENSE = 50.0

PRECONDITIONERS = ("auto", "amg", "pyamg", "ilu", "jacobi", "none")
METHODS = ("bicgstab", "cg", "gmres")


# ----------------------------------------------------------------------------- numba kernels
# Each kernel body is compiled twice: parallel (fine levels) and serial (small coarse levels).
# The loops over the entries index with unsigned integers (np.uint64; why: kernel.py).

def _spmv_body(ptr, idx, dat, x, y):
    """y = A x."""
    for i in prange(y.shape[0]):
        s = 0.0
        for k in range(np.uint64(ptr[i]), np.uint64(ptr[i + 1])):
            s += dat[k] * x[np.uint64(idx[k])]
        y[i] = s


def _spmv_add_body(ptr, idx, dat, x, y):
    """y += A x."""
    for i in prange(y.shape[0]):
        s = 0.0
        for k in range(np.uint64(ptr[i]), np.uint64(ptr[i + 1])):
            s += dat[k] * x[np.uint64(idx[k])]
        y[i] += s


def _residual_body(ptr, idx, dat, x, b, r):
    """r = b - A x."""
    for i in prange(r.shape[0]):
        s = b[i]
        for k in range(np.uint64(ptr[i]), np.uint64(ptr[i + 1])):
            s -= dat[k] * x[np.uint64(idx[k])]
        r[i] = s


@njit(cache=True, inline="always")
def _gauss_seidel_row(i, ptr, idx, dat, dinv, x, b, xold, lo, hi, backward):
    """Row i of a sweep in the block [lo, hi).  A backward sweep also reads the row backward,
    so that it walks the matrix in descending address order: with rows backward but entries
    forward it took 16-18 ms against 4-6 ms forward (3D 100k fine level, 34 entries per row)."""
    s = b[i]
    first, step = (ptr[i + 1] - 1, -1) if backward else (ptr[i], 1)
    ulo, uhi = np.uint64(lo), np.uint64(hi)
    for t in range(ptr[i + 1] - ptr[i]):
        k = np.uint64(first + step * t)
        j = np.uint64(idx[k])
        if j >= ulo and j < uhi:
            s -= dat[k] * x[j]
        else:
            s -= dat[k] * xold[j]
    x[i] += s * dinv[i]


def _gauss_seidel_body(ptr, idx, dat, dinv, x, b, xold, nblock, backward):
    """One hybrid Gauss-Seidel sweep: Gauss-Seidel inside ``nblock`` contiguous row blocks,
    Jacobi (values at the start of the sweep) across blocks; deterministic for a given nblock."""
    n = x.shape[0]
    for i in prange(n):
        xold[i] = x[i]
    for c in prange(nblock):
        lo = c * n // nblock
        hi = (c + 1) * n // nblock
        for t in range(hi - lo):
            i = hi - 1 - t if backward else lo + t
            _gauss_seidel_row(i, ptr, idx, dat, dinv, x, b, xold, lo, hi, backward)


def _gauss_seidel_zero_body(ptr, idx, dat, dinv, x, b, nblock):
    """The forward sweep of _gauss_seidel_body from x = 0 (a V-cycle's pre-smoothing): only
    the entries left of the diagonal inside the row's block see a value that is not zero yet,
    and the columns are sorted (``_csr_parts`` sorts every level), so each row stops at its
    diagonal: half the entries read, no copy of x, the same result."""
    n = x.shape[0]
    for c in prange(nblock):
        lo = c * n // nblock
        hi = (c + 1) * n // nblock
        ulo = np.uint64(lo)
        for i in range(lo, hi):
            s = b[i]
            ui = np.uint64(i)
            for k in range(np.uint64(ptr[i]), np.uint64(ptr[i + 1])):
                j = np.uint64(idx[k])
                if j >= ui:
                    break
                if j >= ulo:
                    s -= dat[k] * x[j]
            x[i] = s * dinv[i]


def _jacobi_body(ptr, idx, dat, dinv, x, b, xold, omega):
    """One damped Jacobi sweep x += omega D^-1 (b - A x)."""
    n = x.shape[0]
    for i in prange(n):
        xold[i] = x[i]
    for i in prange(n):
        s = b[i]
        for k in range(np.uint64(ptr[i]), np.uint64(ptr[i + 1])):
            s -= dat[k] * xold[np.uint64(idx[k])]
        x[i] = xold[i] + omega * s * dinv[i]


def _dot_body(x, y):
    s = 0.0
    for i in prange(x.shape[0]):
        s += x[i] * y[i]
    return s


def _scale_body(x, d, y):
    """y = d * x (elementwise)."""
    for i in prange(x.shape[0]):
        y[i] = d[i] * x[i]


def _parallel_and_serial(body):
    """The kernel compiled twice: parallel (fine levels) and serial (small coarse levels)."""
    return (njit(cache=True, parallel=True, fastmath=FASTMATH_GATHER)(body),
            njit(cache=True, fastmath=FASTMATH_GATHER)(body))


_spmv_par, _spmv_ser = _parallel_and_serial(_spmv_body)
_spmv_add_par, _spmv_add_ser = _parallel_and_serial(_spmv_add_body)
_residual_par, _residual_ser = _parallel_and_serial(_residual_body)
_gs_par, _gs_ser = _parallel_and_serial(_gauss_seidel_body)
_gs0_par, _gs0_ser = _parallel_and_serial(_gauss_seidel_zero_body)
_jacobi_par, _jacobi_ser = _parallel_and_serial(_jacobi_body)
_dot = njit(cache=True, parallel=True, fastmath=FASTMATH)(_dot_body)
_scale = njit(cache=True, parallel=True)(_scale_body)


@njit(cache=True, parallel=True)
def _inverse_diagonal(ptr, idx, dat):
    n = ptr.shape[0] - 1
    out = np.ones(n)
    for i in prange(n):
        for k in range(ptr[i], ptr[i + 1]):
            if idx[k] == i and dat[k] != 0.0:
                out[i] = 1.0 / dat[k]
    return out


@njit(cache=True, parallel=True)
def _filter_lumped(ptr, idx, dat, theta):
    """Drop the off-diagonals with |a_ij| <= theta sqrt(|a_ii a_jj|) and add them to the
    diagonal (row sums, hence the coupling to the Dirichlet particles, are kept; a symmetric
    matrix stays symmetric).  Returns the CSR parts and the inverse of the new diagonal."""
    n = ptr.shape[0] - 1
    sd = np.zeros(n)
    for i in prange(n):
        for k in range(ptr[i], ptr[i + 1]):
            if idx[k] == i:
                sd[i] = np.sqrt(theta * abs(dat[k]))
    keep = np.empty(dat.shape[0], dtype=np.bool_)
    cnt = np.zeros(n + 1, dtype=np.int64)
    for i in prange(n):
        c = 0
        si = sd[i]
        for k in range(ptr[i], ptr[i + 1]):
            j = idx[k]
            kk = j == i or abs(dat[k]) > si * sd[j]
            keep[k] = kk
            c += kk
        cnt[i + 1] = c
    optr = np.cumsum(cnt)
    oidx = np.empty(optr[n], dtype=np.int32)
    odat = np.empty(optr[n])
    dinv = np.ones(n)
    for i in prange(n):
        m = optr[i]
        lump = 0.0
        di = -1
        for k in range(ptr[i], ptr[i + 1]):
            if keep[k]:
                oidx[m] = idx[k]
                odat[m] = dat[k]
                if idx[k] == i:
                    di = m
                m += 1
            else:
                lump += dat[k]
        if di >= 0:
            odat[di] += lump
            if odat[di] != 0.0:
                dinv[i] = 1.0 / odat[di]
    return optr, oidx, odat, dinv


@njit(cache=True)
def _spmv(ptr, idx, dat, x, y):
    if y.shape[0] >= PARALLEL_MIN_ROWS:
        _spmv_par(ptr, idx, dat, x, y)
    else:
        _spmv_ser(ptr, idx, dat, x, y)


@njit(cache=True)
def _spmv_add(ptr, idx, dat, x, y):
    if y.shape[0] >= PARALLEL_MIN_ROWS:
        _spmv_add_par(ptr, idx, dat, x, y)
    else:
        _spmv_add_ser(ptr, idx, dat, x, y)


@njit(cache=True)
def _residual(ptr, idx, dat, x, b, r):
    if r.shape[0] >= PARALLEL_MIN_ROWS:
        _residual_par(ptr, idx, dat, x, b, r)
    else:
        _residual_ser(ptr, idx, dat, x, b, r)


@njit(cache=True)
def _smooth(ptr, idx, dat, dinv, x, b, xold, smoother, nblock, backward):
    """smoother 0: hybrid Gauss-Seidel (forward, or backward for the post-smoothing);
    1: damped Jacobi (omega 0.8), twice before / after to match the Gauss-Seidel cost per cycle
    roughly."""
    par = x.shape[0] >= PARALLEL_MIN_ROWS
    if smoother == 0:
        if par:
            _gs_par(ptr, idx, dat, dinv, x, b, xold, nblock, backward)
        else:
            _gs_ser(ptr, idx, dat, dinv, x, b, xold, 1, backward)
    else:
        if par:
            _jacobi_par(ptr, idx, dat, dinv, x, b, xold, 0.8)
        else:
            _jacobi_ser(ptr, idx, dat, dinv, x, b, xold, 0.8)


@njit(cache=True)
def _smooth_from_zero(ptr, idx, dat, dinv, x, b, xold, smoother, nblock):
    """x = the pre-smoothing of _smooth from x = 0."""
    if smoother == 0:
        if x.shape[0] >= PARALLEL_MIN_ROWS:
            _gs0_par(ptr, idx, dat, dinv, x, b, nblock)
        else:
            _gs0_ser(ptr, idx, dat, dinv, x, b, 1)
    else:
        x[:] = 0.0
        _smooth(ptr, idx, dat, dinv, x, b, xold, smoother, nblock, False)


@njit(cache=True)
def _dense_apply(C, x, y):
    m = C.shape[0]
    for i in range(m):
        s = 0.0
        for j in range(m):
            s += C[i, j] * x[j]
        y[i] = s


@njit(cache=True)
def _vcycle(fine, trans, coarse, r, z, nblock, presmooth):
    """z = V-cycle applied to r (zero initial guess): V(1,1), or V(0,1) without ``presmooth``
    (see _precondition).

    fine = (ptr, idx, dat, dinv, xold, res) of the current matrix; trans = (P ptr, idx, dat,
    R ptr, idx, dat) between the fine and the first coarse level; coarse = packed levels 1.."""
    ptr, idx, dat, dinv, xold, res = fine
    pp, pi, pd, rp, ri, rd = trans
    (sizes, voff, a_po, a_ptr, a_no, a_idx, a_dat, dinvc,
     p_po, p_ptr, p_no, p_idx, p_dat, r_po, r_ptr, r_no, r_idx, r_dat,
     cinv, xs, bs, rs, xoldc, smoother) = coarse
    nl = sizes.shape[0]             # coarse levels
    b1 = bs[voff[0]:voff[1]]
    if presmooth:
        _smooth_from_zero(ptr, idx, dat, dinv, z, r, xold, smoother, nblock)
        _residual(ptr, idx, dat, z, r, res)
        _spmv(rp, ri, rd, res, b1)
    else:                           # z = 0: the residual is r itself
        z[:] = 0.0
        _spmv(rp, ri, rd, r, b1)
    for c in range(nl - 1):
        n = sizes[c]
        lo = voff[c]
        x = xs[lo:lo + n]
        b = bs[lo:lo + n]
        rr = rs[lo:lo + n]
        Ap = a_ptr[a_po[c]:a_po[c + 1]]
        Ai = a_idx[a_no[c]:a_no[c + 1]]
        Ad = a_dat[a_no[c]:a_no[c + 1]]
        dv = dinvc[lo:lo + n]
        Rp = r_ptr[r_po[c]:r_po[c + 1]]
        Ri = r_idx[r_no[c]:r_no[c + 1]]
        Rd = r_dat[r_no[c]:r_no[c + 1]]
        if presmooth:
            _smooth_from_zero(Ap, Ai, Ad, dv, x, b, xoldc[:n], smoother, nblock)
            _residual(Ap, Ai, Ad, x, b, rr)
            _spmv(Rp, Ri, Rd, rr, bs[voff[c + 1]:voff[c + 2]])
        else:
            x[:] = 0.0
            _spmv(Rp, Ri, Rd, b, bs[voff[c + 1]:voff[c + 2]])
    last = nl - 1
    _dense_apply(cinv, bs[voff[last]:voff[last + 1]], xs[voff[last]:voff[last + 1]])
    for c in range(nl - 2, -1, -1):
        n = sizes[c]
        lo = voff[c]
        x = xs[lo:lo + n]
        b = bs[lo:lo + n]
        Pp = p_ptr[p_po[c]:p_po[c + 1]]
        Pi = p_idx[p_no[c]:p_no[c + 1]]
        Pd = p_dat[p_no[c]:p_no[c + 1]]
        _spmv_add(Pp, Pi, Pd, xs[voff[c + 1]:voff[c + 2]], x)
        Ap = a_ptr[a_po[c]:a_po[c + 1]]
        Ai = a_idx[a_no[c]:a_no[c + 1]]
        Ad = a_dat[a_no[c]:a_no[c + 1]]
        _smooth(Ap, Ai, Ad, dinvc[lo:lo + n], x, b, xoldc[:n], smoother, nblock, True)
    _spmv_add(pp, pi, pd, xs[voff[0]:voff[1]], z)
    _smooth(ptr, idx, dat, dinv, z, r, xold, smoother, nblock, True)


@njit(cache=True)
def _precondition(kind, fine, trans, coarse, r, z, nblock):
    """kind 0: none; 1: Jacobi; 2: AMG V(1,1)-cycle, symmetric (CG, a fallback solve); 3: AMG
    V(0,1)-cycle, the same without the pre-smoothing sweeps and their residuals (GMRES,
    BiCGSTAB; see _krylov)."""
    if kind >= 2:
        _vcycle(fine, trans, coarse, r, z, nblock, kind == 2)
    elif kind == 1:
        _scale(r, fine[3], z)
    else:
        z[:] = r


@njit(cache=True, parallel=True)
def _cg_update(x, r, p, q, alpha):
    """x += alpha p; r -= alpha q; returns r.r"""
    s = 0.0
    for i in prange(x.shape[0]):
        x[i] += alpha * p[i]
        ri = r[i] - alpha * q[i]
        r[i] = ri
        s += ri * ri
    return s


@njit(cache=True, parallel=True)
def _xpby(z, beta, p):
    """p = z + beta p"""
    for i in prange(p.shape[0]):
        p[i] = z[i] + beta * p[i]


@njit(cache=True)
def _pcg(amat, fine, trans, coarse, kind, b, x, tol_abs, maxit, nblock):
    """Preconditioned CG on amat = (ptr, idx, dat), preconditioner (kind, fine, trans, coarse);
    returns (iterations, status, ||b - A x||): status 0 converged, 1 iteration cap,
    2 breakdown.  Convergence is confirmed on the true residual."""
    ptr, idx, dat = amat
    n = b.shape[0]
    r = np.empty(n)
    z = np.empty(n)
    p = np.empty(n)
    q = np.empty(n)
    it = 0
    while True:                      # restarts only when the recursive residual lied
        _residual(ptr, idx, dat, x, b, r)
        rnorm = np.sqrt(_dot(r, r))
        if rnorm <= tol_abs:
            return it, 0, rnorm
        if it >= maxit:
            return it, 1, rnorm
        _precondition(kind, fine, trans, coarse, r, z, nblock)
        rz = _dot(r, z)
        p[:] = z
        while it < maxit:
            it += 1
            _spmv(ptr, idx, dat, p, q)
            pq = _dot(p, q)
            if pq == 0.0 or not np.isfinite(pq) or not np.isfinite(rz):
                _residual(ptr, idx, dat, x, b, r)
                return it, 2, np.sqrt(_dot(r, r))
            alpha = rz / pq
            rr = _cg_update(x, r, p, q, alpha)
            if np.sqrt(rr) <= tol_abs:
                break
            _precondition(kind, fine, trans, coarse, r, z, nblock)
            rz_new = _dot(r, z)
            _xpby(z, rz_new / rz, p)
            rz = rz_new
        if it >= maxit:
            _residual(ptr, idx, dat, x, b, r)
            rnorm = np.sqrt(_dot(r, r))
            return it, 0 if rnorm <= tol_abs else 1, rnorm


@njit(cache=True, parallel=True)
def _bicg_p(r, beta, omega, v, p):
    """p = r + beta (p - omega v)"""
    for i in prange(p.shape[0]):
        p[i] = r[i] + beta * (p[i] - omega * v[i])


@njit(cache=True, parallel=True)
def _bicg_s(r, alpha, v):
    """s = r - alpha v (in place in r); returns s.s"""
    s = 0.0
    for i in prange(r.shape[0]):
        ri = r[i] - alpha * v[i]
        r[i] = ri
        s += ri * ri
    return s


@njit(cache=True, parallel=True)
def _dot2(t, s):
    """(t.s, t.t)"""
    a = 0.0
    c = 0.0
    for i in prange(t.shape[0]):
        a += t[i] * s[i]
        c += t[i] * t[i]
    return a, c


@njit(cache=True, parallel=True)
def _bicg_x(x, r, phat, shat, t, rhat, alpha, omega):
    """x += alpha phat + omega shat; r = s - omega t (s in r); returns (r.r, rhat.r)"""
    a = 0.0
    c = 0.0
    for i in prange(x.shape[0]):
        x[i] += alpha * phat[i] + omega * shat[i]
        ri = r[i] - omega * t[i]
        r[i] = ri
        a += ri * ri
        c += rhat[i] * ri
    return a, c


@njit(cache=True, parallel=True)
def _axpy(x, alpha, p):
    for i in prange(x.shape[0]):
        x[i] += alpha * p[i]


@njit(cache=True)
def _bicgstab(amat, fine, trans, coarse, kind, b, x, tol_abs, maxit, nblock):
    """Preconditioned BiCGSTAB (the scipy / van der Vorst form); arguments and result like
    ``_pcg``."""
    ptr, idx, dat = amat
    n = b.shape[0]
    r = np.empty(n)
    rhat = np.empty(n)
    p = np.zeros(n)
    v = np.zeros(n)
    phat = np.empty(n)
    shat = np.empty(n)
    t = np.empty(n)
    it = 0
    restarts = 0
    while True:
        _residual(ptr, idx, dat, x, b, r)
        rnorm = np.sqrt(_dot(r, r))
        if rnorm <= tol_abs:
            return it, 0, rnorm
        if it >= maxit or restarts > 10:
            return it, 1, rnorm
        restarts += 1
        rhat[:] = r
        rho = rnorm * rnorm
        rho_old = 1.0
        alpha = 1.0
        omega = 1.0
        first = True
        while it < maxit:
            it += 1
            if rho == 0.0 or not np.isfinite(rho):
                break                            # breakdown: restart from the true residual
            if first:
                p[:] = r
                first = False
            else:
                _bicg_p(r, (rho / rho_old) * (alpha / omega), omega, v, p)
            _precondition(kind, fine, trans, coarse, p, phat, nblock)
            _spmv(ptr, idx, dat, phat, v)
            rv = _dot(rhat, v)
            if rv == 0.0 or not np.isfinite(rv):
                break
            alpha = rho / rv
            ss = _bicg_s(r, alpha, v)
            if np.sqrt(ss) <= tol_abs:
                _axpy(x, alpha, phat)
                break
            _precondition(kind, fine, trans, coarse, r, shat, nblock)
            _spmv(ptr, idx, dat, shat, t)
            ts, tt = _dot2(t, r)
            if tt == 0.0 or not np.isfinite(tt):
                _axpy(x, alpha, phat)
                break
            omega = ts / tt
            rr, rho_new = _bicg_x(x, r, phat, shat, t, rhat, alpha, omega)
            if np.sqrt(rr) <= tol_abs or omega == 0.0:
                break
            rho_old = rho
            rho = rho_new
        if not np.all(np.isfinite(x)):
            return it, 2, np.inf


#: restart length of GMRES(m): PETSc's default (scipy's is 20); the dam-break solves converge in
#: 4-8 iterations, so the basis of m + 1 vectors (and m preconditioned ones) is rarely filled
GMRES_RESTART = 30


@njit(cache=True, parallel=True)
def _basis_dots(V, k, w, h, nchunk):
    """h[a] = V[a] . w for a < k, one pass over w (chunked partial sums: prange reduces only
    scalars)."""
    n = w.shape[0]
    part = np.zeros((nchunk, k))
    for c in prange(nchunk):
        lo = c * n // nchunk
        hi = (c + 1) * n // nchunk
        for a in range(k):
            s = 0.0
            for i in range(lo, hi):
                s += V[a, i] * w[i]
            part[c, a] = s
    for a in range(k):
        t = 0.0
        for c in range(nchunk):
            t += part[c, a]
        h[a] = t


@njit(cache=True, parallel=True)
def _basis_subtract(V, k, h, w):
    """w -= sum_{a<k} h[a] V[a]; returns w . w."""
    s2 = 0.0
    for i in prange(w.shape[0]):
        t = w[i]
        for a in range(k):
            t -= h[a] * V[a, i]
        w[i] = t
        s2 += t * t
    return s2


@njit(cache=True, parallel=True)
def _basis_combine(x, Z, y, k):
    """x += sum_{a<k} y[a] Z[a]."""
    for i in prange(x.shape[0]):
        t = 0.0
        for a in range(k):
            t += y[a] * Z[a, i]
        x[i] += t


@njit(cache=True, parallel=True)
def _scaled_copy(r, alpha, v):
    """v = alpha r"""
    for i in prange(r.shape[0]):
        v[i] = alpha * r[i]


@njit(cache=True)
def _gmres(amat, fine, trans, coarse, kind, b, x, tol_abs, maxit, nblock, V, Z):
    """Right-preconditioned restarted GMRES(m) (Saad 2003, algorithm 9.5, with the
    preconditioned vectors z_k = M v_k kept as in FGMRES, so that x needs no extra
    preconditioner application); arguments and result like ``_pcg``, V ((m + 1) x n) and Z
    (m x n) are the caller's basis storage.  Each iteration costs one V-cycle (V(0,1) from
    _krylov) and one matrix product, a third of a BiCGSTAB iteration with V(1,1).  The basis is
    orthogonalised by classical Gram-Schmidt twice (CGS2: as accurate as modified
    Gram-Schmidt, with 4 passes per iteration instead of 2k).  With right preconditioning the
    least-squares residual |g_k| is the residual of A x itself; convergence is still confirmed
    on the true residual, and a cycle that misses it restarts from there."""
    ptr, idx, dat = amat
    m = Z.shape[0]
    H = np.zeros((m + 1, m))
    g = np.zeros(m + 1)
    cs = np.zeros(m)
    sn = np.zeros(m)
    h = np.zeros(m + 1)
    h2 = np.zeros(m + 1)
    y = np.zeros(m)
    r = V[0]
    it = 0
    while True:
        _residual(ptr, idx, dat, x, b, r)
        beta = np.sqrt(_dot(r, r))
        if not np.isfinite(beta):
            return it, 2, np.inf
        if beta <= tol_abs:
            return it, 0, beta
        if it >= maxit:
            return it, 1, beta
        _scaled_copy(r, 1.0 / beta, r)
        g[:] = 0.0
        g[0] = beta
        k = 0
        while k < m and it < maxit:
            _precondition(kind, fine, trans, coarse, V[k], Z[k], nblock)
            w = V[k + 1]
            _spmv(ptr, idx, dat, Z[k], w)
            _basis_dots(V, k + 1, w, h, nblock)
            _basis_subtract(V, k + 1, h, w)
            _basis_dots(V, k + 1, w, h2, nblock)
            hn = np.sqrt(_basis_subtract(V, k + 1, h2, w))
            for a in range(k + 1):
                H[a, k] = h[a] + h2[a]
            H[k + 1, k] = hn
            for a in range(k):          # the rotations so far, then this column's own
                t = cs[a] * H[a, k] + sn[a] * H[a + 1, k]
                H[a + 1, k] = -sn[a] * H[a, k] + cs[a] * H[a + 1, k]
                H[a, k] = t
            d = np.hypot(H[k, k], hn)
            it += 1
            if not (np.isfinite(d) and d > 0.0):
                return it, 2, np.inf
            cs[k] = H[k, k] / d
            sn[k] = hn / d
            H[k, k] = d
            H[k + 1, k] = 0.0
            g[k + 1] = -sn[k] * g[k]
            g[k] = cs[k] * g[k]
            k += 1
            if abs(g[k]) <= tol_abs or hn == 0.0:   # converged, or the exact solution
                break
            _scaled_copy(w, 1.0 / hn, w)
        for a in range(k - 1, -1, -1):    # H[:k, :k] y = g[:k], upper triangular
            t = g[a]
            for c in range(a + 1, k):
                t -= H[a, c] * y[c]
            y[a] = t / H[a, a]
        _basis_combine(x, Z, y, k)
        if not np.all(np.isfinite(x)):
            return it, 2, np.inf


# ----------------------------------------------------------------------------- AMG hierarchy
def _csr_parts(M):
    if not isinstance(M, sp.csr_matrix):
        M = sp.csr_matrix(M)
    M.sort_indices()    # a no-op where M knows its indices sorted (solve_ppe's sorted_indices);
                        # a fresh csr_matrix view would check them again (6 ms per 3D call)
    return (np.ascontiguousarray(M.indptr, dtype=np.int64),
            np.ascontiguousarray(M.indices, dtype=np.int32),
            np.ascontiguousarray(M.data, dtype=np.float64))


def _pack(mats):
    """Concatenate CSR matrices: (ptr offsets, ptrs, nnz offsets, indices, data)."""
    parts = [_csr_parts(M) for M in mats]
    po = np.zeros(len(parts) + 1, dtype=np.int64)
    no = np.zeros(len(parts) + 1, dtype=np.int64)
    for k, (p, i, _) in enumerate(parts):
        po[k + 1] = po[k] + len(p)
        no[k + 1] = no[k] + len(i)
    if parts:
        ptr = np.concatenate([p for p, _, _ in parts])
        idx = np.concatenate([i for _, i, _ in parts])
        dat = np.concatenate([d for _, _, d in parts])
    else:
        ptr = np.zeros(0, np.int64)
        idx = np.zeros(0, np.int32)
        dat = np.zeros(0)
    return po, ptr, no, idx, dat


class AMGHierarchy:
    """A Ruge-Stueben hierarchy (pyamg setup) packed for the numba V-cycle.

    ``P0`` (fine -> level 1) is kept as a scipy matrix so that a lagged reuse can map its rows
    to a new set of unknowns; the coarse levels are packed once."""

    def __init__(self, A, *, smoother="gs", max_coarse=AMG_MAX_COARSE, theta=AMG_THETA):
        import pyamg
        ml = pyamg.ruge_stuben_solver(A, strength=("classical", {"theta": theta}),
                                      interpolation=AMG_INTERPOLATION,
                                      max_coarse=max_coarse, keep=False)
        levels = ml.levels
        self.levels = len(levels)
        self.n = A.shape[0]
        self.operator_complexity = ml.operator_complexity()
        if len(levels) < 2:          # too small to coarsen: one "coarse" level = a direct solve
            self.P0 = None
            self._lu = spla.splu(sp.csc_matrix(A))
            return
        self.P0 = sp.csr_matrix(levels[0].P)
        self._P0_parts = _csr_parts(self.P0)
        self._R0_parts = _csr_transpose(*self._P0_parts, self.P0.shape[1])   # R = P^T
        coarse_A = [sp.csr_matrix(levels[k].A) for k in range(1, len(levels))]
        Ps = [sp.csr_matrix(levels[k].P) for k in range(1, len(levels) - 1)]
        Rs = [sp.csr_matrix(levels[k].R) for k in range(1, len(levels) - 1)]
        sizes = np.array([M.shape[0] for M in coarse_A], dtype=np.int64)
        voff = np.zeros(len(sizes) + 1, dtype=np.int64)
        np.cumsum(sizes, out=voff[1:])
        a_po, a_ptr, a_no, a_idx, a_dat = _pack(coarse_A[:-1])
        dinvc = np.ones(int(voff[-1]))
        for k, M in enumerate(coarse_A[:-1]):
            d = M.diagonal()
            dinvc[voff[k]:voff[k + 1]] = 1.0 / np.where(d != 0.0, d, 1.0)
        Ac = coarse_A[-1].toarray()
        try:
            cinv = np.linalg.inv(Ac)
        except np.linalg.LinAlgError:
            cinv = np.linalg.pinv(Ac)
        tot = int(voff[-1])
        self._coarse = (sizes, voff, a_po, a_ptr, a_no, a_idx, a_dat, dinvc,
                        *_pack(Ps), *_pack(Rs), np.ascontiguousarray(cinv),
                        np.zeros(tot), np.zeros(tot), np.zeros(tot),
                        np.zeros(int(sizes.max())), 0 if smoother == "gs" else 1)

    def operator(self, A, transfer=None):
        """Preconditioner closure data for the current matrix ``A`` (same size as P0's rows);
        ``transfer``: the CSR parts ((ptr, idx, data) of P, of R) of a mapped transfer
        (``mapped_transfer``)."""
        if self.P0 is None:
            return None
        (pp, pi, pd), (rp, ri, rd) = ((self._P0_parts, self._R0_parts) if transfer is None
                                      else transfer)
        return (pp, pi, pd, rp, ri, rd), self._coarse

    def mapped_transfer(self, old_of_new):
        """CSR parts of P0 and R0 = P0^T re-indexed to a new set of unknowns: row u of P (column
        u of R) is row (column) ``old_of_new[u]`` of P0 (R0), or empty where
        ``old_of_new[u] < 0`` (unknowns new since the build are left to the smoother).  R keeps
        R0's pattern, with the entries of unknowns gone since the build zeroed: a pass over its
        entries, where transposing the mapped P cost 2.7 ms per 3D 100k step."""
        sel = np.ascontiguousarray(old_of_new, np.int64)
        return (_csr_gather_rows(*self._P0_parts, sel),
                _csr_renumber_columns(*self._R0_parts, sel, self.n))


@njit(cache=True, parallel=True)
def _csr_renumber_columns(ptr, idx, dat, old_of_new, n_old):
    """CSR parts with column ``old_of_new[u]`` renamed u; columns of no new unknown become
    explicit zeros in column 0 (the pattern, hence ``ptr``, stays)."""
    new_of_old = np.full(n_old, -1, dtype=np.int64)
    for u in range(old_of_new.shape[0]):
        if old_of_new[u] >= 0:
            new_of_old[old_of_new[u]] = u
    oidx = np.empty(idx.shape[0], dtype=idx.dtype)
    odat = np.empty(idx.shape[0])
    for k in prange(idx.shape[0]):
        c = new_of_old[idx[k]]
        oidx[k] = c if c >= 0 else 0
        odat[k] = dat[k] if c >= 0 else 0.0
    return ptr, oidx, odat


@njit(cache=True, parallel=True)
def _csr_gather_rows(ptr, idx, dat, sel):
    """CSR parts of the rows ``sel`` of a CSR matrix (an empty row where sel < 0).  In numba,
    as is _csr_transpose: scipy's vstack + fancy row indexing + tocsc took 2.3 ms per 2D 25k
    step and 9 ms per 3D 100k step, mostly in checks and temporaries."""
    m = sel.shape[0]
    optr = np.zeros(m + 1, dtype=np.int64)
    for u in range(m):
        s = sel[u]
        optr[u + 1] = optr[u] + (ptr[s + 1] - ptr[s] if s >= 0 else 0)
    oidx = np.empty(optr[m], dtype=idx.dtype)
    odat = np.empty(optr[m])
    for u in prange(m):
        s = sel[u]
        if s >= 0:
            o = optr[u]
            for k in range(ptr[s], ptr[s + 1]):
                oidx[o] = idx[k]
                odat[o] = dat[k]
                o += 1
    return optr, oidx, odat


@njit(cache=True)
def _csr_transpose(ptr, idx, dat, ncol):
    """CSR parts of the transpose (columns sorted within each row: a counting sort)."""
    n = ptr.shape[0] - 1
    tptr = np.zeros(ncol + 1, dtype=np.int64)
    for k in range(ptr[n]):
        tptr[idx[k] + 1] += 1
    for c in range(ncol):
        tptr[c + 1] += tptr[c]
    fill = tptr[:-1].copy()
    tidx = np.empty(ptr[n], dtype=np.int32)
    tdat = np.empty(ptr[n])
    for i in range(n):
        for k in range(ptr[i], ptr[i + 1]):
            c = idx[k]
            q = fill[c]
            tidx[q] = i
            tdat[q] = dat[k]
            fill[c] = q + 1
    return tptr, tidx, tdat


class _Operator:
    """What the numba Krylov loops need: the kind code and the packed data."""

    def __init__(self, A, kind, hierarchy=None, transfer=None, fine=None):
        self.A = A
        self.amat = _csr_parts(A)
        n = A.shape[0]
        # the V-cycle's fine level: A itself, or its filtered copy (``filtered``)
        if fine is None:
            ptr, idx, dat = self.amat
            self.dinv = _inverse_diagonal(ptr, idx, dat)
        else:
            ptr, idx, dat, self.dinv = fine
        self.fine = (ptr, idx, dat, self.dinv, np.empty(n), np.empty(n))
        self.code = {"none": 0, "jacobi": 1, "amg": 2}[kind]
        self.lu = None
        trans_coarse = hierarchy.operator(A, transfer) if hierarchy is not None else None
        if self.code == 2 and trans_coarse is None:
            if hierarchy is not None and hierarchy.P0 is None:
                self.lu = hierarchy._lu           # tiny system: exact solve as preconditioner
            self.code = 1
        if trans_coarse is None:
            trans_coarse = _DUMMY
        self.trans, self.coarse = trans_coarse

    def matvec(self, r):
        r = np.ascontiguousarray(np.ravel(r), dtype=np.float64)
        if self.lu is not None:
            return self.lu.solve(r)
        z = np.empty_like(r)
        _precondition(self.code, self.fine, self.trans, self.coarse, r, z, _nblock())
        return z

    def linear_operator(self):
        n = self.A.shape[0]
        return spla.LinearOperator((n, n), matvec=self.matvec, dtype=float)


def _make_dummy():
    e64 = np.zeros(1, np.int64)
    ei = np.zeros(0, np.int32)
    ef = np.zeros(0)
    trans = (e64, ei, ef, e64, ei, ef)
    coarse = (np.ones(1, np.int64), np.array([0, 1], np.int64), np.zeros(1, np.int64), e64,
              np.zeros(1, np.int64), ei, ef, np.ones(1),
              np.zeros(1, np.int64), e64, np.zeros(1, np.int64), ei, ef,
              np.zeros(1, np.int64), e64, np.zeros(1, np.int64), ei, ef,
              np.zeros((1, 1)), np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), 0)
    return trans, coarse


_DUMMY = _make_dummy()


def filtered(A, theta=None):
    """(ptr, idx, dat, 1/diagonal) of A with its weak off-diagonals lumped onto the diagonal
    (``_filter_lumped``); theta = 0 keeps A, None picks AMG_FILTER / AMG_FILTER_3D by density."""
    ptr, idx, dat = _csr_parts(A)
    if theta is None:
        dense = A.nnz > AMG_FILTER_DENSE * max(A.shape[0], 1)
        theta = AMG_FILTER_3D if dense else AMG_FILTER
    if theta <= 0.0:
        return ptr, idx, dat, _inverse_diagonal(ptr, idx, dat)
    return _filter_lumped(ptr, idx, dat, theta)


def _parts_matrix(parts, n):
    return sp.csr_matrix((parts[2], parts[1], parts[0]), shape=(n, n), copy=False)


def _nblock():
    return max(int(numba.get_num_threads()), 1)


# ----------------------------------------------------------------------------- factory
def _resolve(kind, n, method=None):
    """'auto': ILU below AUTO_AMG_SIZE unknowns, else AMG; always AMG for CG, which needs a
    symmetric preconditioner (ILU is not: CG with it ran into the 2000-iteration cap on every
    step of a small Morris dam break, and only the GMRES fallback solved it)."""
    if kind == "auto":
        return "amg" if n >= AUTO_AMG_SIZE or method == "cg" else "ilu"
    return kind


def auto_method(preconditioner, n, symmetric):
    """The Krylov method of ``method = 'auto'`` for n unknowns: CG on a symmetric matrix
    (Morris) with a symmetric preconditioner (not ILU); else GMRES where the preconditioner
    is a numba one (amg, jacobi, none), BiCGSTAB through scipy (ilu, pyamg).  Measured on the
    full_inverse dam breaks of benchmarks/fluid_step.py with the lagged AMG (same warm start
    and tolerance): GMRES took 4 V-cycles per 3D 100k solve at steps 20-35, where BiCGSTAB
    took 2.9 iterations of two (solve 145-162 against 160-188 ms; at steps 2-42, 2.5
    iterations, the two were equal), and 7.4 per 2D 25k solve against 4.9 iterations (solve
    22-27 against 24-35 ms, steps 100-300)."""
    kind = _resolve(preconditioner, n, "cg" if symmetric else None)
    if symmetric and kind != "ilu":
        return "cg"
    return "gmres" if kind in ("amg", "jacobi", "none") else "bicgstab"


def make_preconditioner(A, kind, method=None):
    """A preconditioner for ``A``: an ``_Operator`` (numba paths: amg, jacobi, none), or a scipy
    LinearOperator (ilu, pyamg); ``method``: the Krylov method it is for (see ``_resolve``)."""
    n = A.shape[0]
    kind = _resolve(kind, n, method)
    if kind in ("none", "jacobi"):
        return _Operator(A, kind)
    if kind == "amg":
        fine = filtered(A)
        return _Operator(A, "amg", AMGHierarchy(_parts_matrix(fine, n)), fine=fine)
    if kind == "ilu":
        ilu = spla.spilu(A.tocsc(), drop_tol=1e-4, fill_factor=4.0)
        return spla.LinearOperator((n, n), matvec=ilu.solve, dtype=float)
    if kind == "pyamg":
        import pyamg
        ml = pyamg.ruge_stuben_solver(A, max_coarse=100, coarse_solver="splu")
        return ml.aspreconditioner(cycle="V")
    raise ValueError(f"fluid.pressure_solver.preconditioner: unknown {kind!r}; "
                     f"choose one of {list(PRECONDITIONERS)}")


class LaggedPreconditioner:
    """A preconditioner reused over steps.  The PPE matrix changes little from one step to the
    next while an AMG setup costs several solves, so the hierarchy built for an earlier matrix
    preconditions the current one.

    The fine level of the V-cycle always uses the current matrix (its smoother and residual);
    only the interpolation P0 and the coarse operators are lagged.  Unknowns are matched through
    their particle ids: row u of P0 becomes the row of the unknown that carried the same particle
    at the build, and unknowns new since then get an empty row (the smoother alone treats them).
    Rebuilt when the iterations lost to its staleness pay for a new build: the iterations above
    the fewest of any solve since the build, summed over the solves since, exceed
    ``build_iterations``, the measured cost of a build in iterations (``AMG_BUILD_ITERATIONS``,
    about the same in 2D and 3D).  Counted in iterations, not seconds, so that
    a run repeats exactly (a timed rule rebuilt at steps that depended on the machine's load).
    Against the former fixed rebuild every 25 steps: 2D, 200 steps, 4 builds instead of 8, with
    2 % (morris) and 9 % (full_inverse) more iterations; 3D, 58 steps, 2 builds and 170
    iterations instead of 3 and 190.  Also rebuilt when the iteration count grows past
    ``growth`` times that of the first solve (+2), when fewer than ``min_overlap`` of the
    unknowns are shared, after ``max_age`` steps, or when a solve fails.  Non-AMG
    preconditioners (ILU below ``AUTO_AMG_SIZE`` unknowns, Jacobi, none) are rebuilt each step;
    ``pyamg`` keeps the former mapped reuse of pyamg's own V-cycle.
    """

    def __init__(self, kind: str, *, max_age: int = 200, growth: float = 2.0,
                 min_overlap: float = 0.95, build_iterations: float | None = None):
        self.kind, self.max_age, self.growth, self.min_overlap = kind, max_age, growth, min_overlap
        self.build_iterations = (AMG_BUILD_ITERATIONS if build_iterations is None
                                 else build_iterations)
        self._H = None
        self.builds = 0
        self.reused = False

    def operator(self, A, rows, n_particles, fine=None, method=None):
        """The preconditioner for ``A``; ``fine``: ``filtered(A)`` when the caller has it
        already (``ppe.assemble_ppe(..., extras=True)``); ``method``: see ``_resolve``."""
        n = A.shape[0]
        kind = _resolve(self.kind, n, method)
        self.reused = False
        if kind not in ("amg", "pyamg"):
            return make_preconditioner(A, kind)
        one_level = isinstance(self._H, AMGHierarchy) and self._H.P0 is None
        # a one-level hierarchy (a direct solve of a tiny system) has no transfer to map: it is
        # rebuilt every step
        if (self._H is not None and not one_level and self._age < self.max_age
                and len(self._pos) == n_particles):
            pos = self._pos[rows]
            shared = pos >= 0
            if shared.mean() >= self.min_overlap:
                self._age += 1
                self.reused = True
                if kind == "amg":
                    return _Operator(A, "amg", self._H, self._H.mapped_transfer(pos),
                                     fine=filtered(A) if fine is None else fine)
                return self._mapped_pyamg(A, pos, shared)
        if kind == "amg":
            fine = filtered(A) if fine is None else fine
            self._H = AMGHierarchy(_parts_matrix(fine, n))
            M = _Operator(A, "amg", self._H, fine=fine)
        else:
            self._H = make_preconditioner(A, "pyamg")
            M = self._H
        self._lost = 0
        self._pos = np.full(n_particles, -1, dtype=np.int64)
        self._pos[rows] = np.arange(n)
        self._n0 = n
        self._age = 0
        self._first_iterations = None
        self.builds += 1
        return M

    def _mapped_pyamg(self, A, pos, shared):
        n = A.shape[0]
        d = A.diagonal()
        inv_d = 1.0 / np.where(d != 0.0, d, 1.0)
        src = np.flatnonzero(shared)
        dst = pos[shared]
        M0, n0 = self._H, self._n0

        def apply(r):
            r = np.ravel(r)
            r0 = np.zeros(n0)
            r0[dst] = r[src]
            z = r * inv_d
            z[src] = np.ravel(M0.matvec(r0))[dst]
            return z
        return spla.LinearOperator((n, n), matvec=apply, dtype=float)

    def report(self, iterations: float, ok: bool = True):
        """Feed back the iteration count of the solve just done, in CG / BiCGSTAB iterations
        (``solve_ppe`` counts a GMRES iteration as a third, a BiCGSTAB one with the V(0,1)-
        cycle as two thirds)."""
        if self._H is None:
            return
        if not ok:
            self._H = None
        elif self._first_iterations is None:
            self._first_iterations = self._fewest = max(iterations, 1)
        elif iterations > self.growth * self._first_iterations + 2:
            self._H = None  # rebuild at the next step
        else:
            # staleness: the iterations above the fewest since the build (the first solve, from
            # a cold start, may take more than later ones)
            self._fewest = min(self._fewest, iterations)
            self._lost += iterations - self._fewest
            if self._lost > self.build_iterations:
                self._H = None


# ----------------------------------------------------------------------------- the solve
def solve_ppe(indptr, indices, data, b, x0, *, method, preconditioner, tolerance,
              max_iterations, lagged: LaggedPreconditioner | None = None, rows=None,
              n_particles: int = 0, sorted_indices: bool = False, fine=None,
              workspace=None) -> PPESolution:
    """Solve A p = b; raises PressureSolveError with the residual when not converged.

    With ``lagged`` (and ``rows``, the particle ids of the unknowns) the preconditioner comes
    from it and may be reused across steps; a failed solve is retried with a fresh one.
    ``sorted_indices``: the caller guarantees sorted, duplicate-free columns in every row (as
    ppe.assemble_ppe writes them), so scipy's check, a pass over the matrix (30 ms per step
    in the 3D 100k benchmark), is skipped.  ``fine``: ``filtered(A)``, where the caller has it
    (``ppe.assemble_ppe(..., extras=True)``), for the lagged AMG's fine level.  ``workspace``:
    scratch kept from solve to solve (GMRES's basis; see ``_krylov``)."""
    n = b.shape[0]
    if n == 0:
        return PPESolution(np.zeros(0), 0, 0.0)
    if method not in METHODS:
        raise ValueError(f"fluid.pressure_solver.method: unknown {method!r}; "
                         f"choose one of {sorted(METHODS)}")
    if preconditioner not in PRECONDITIONERS:
        raise ValueError(f"fluid.pressure_solver.preconditioner: unknown {preconditioner!r}; "
                         f"choose one of {list(PRECONDITIONERS)}")
    if method == "cg" and preconditioner == "ilu":
        raise ValueError("fluid.pressure_solver.preconditioner: 'ilu' is not symmetric, so "
                         "CG cannot use it; choose 'amg', 'pyamg', 'jacobi' or 'none'")
    A = sp.csr_matrix((data, indices, indptr), shape=(n, n))
    if sorted_indices:
        A.has_sorted_indices = True
        A.has_canonical_format = True
    b = np.ascontiguousarray(b, dtype=np.float64)
    bnorm = float(np.linalg.norm(b))
    if bnorm == 0.0:
        return PPESolution(np.zeros(n), 0, 0.0)
    x0 = np.zeros(n) if x0 is None else np.array(x0, dtype=np.float64)
    def krylov(how, M, fallback=False):
        return _krylov(A, b, x0, bnorm, how, M, tolerance, max_iterations, workspace, fallback)

    # the lagged hierarchy's rebuild rule counts iterations of CG / BiCGSTAB with the V(1,1)-
    # cycle (build_iterations; two cycles and two products each).  Measured on the captured
    # systems (ms per iteration, 3D 100k / 2D 25k): that 24.3 / 2.49, a GMRES one (one V(0,1)-
    # cycle, one product) 9.0 / 1.07, a BiCGSTAB one with V(0,1) 15.8 / 1.76
    unit = {"gmres": 1.0 / 3.0, "bicgstab": 2.0 / 3.0}.get(method, 1.0)
    if lagged is not None:
        M = lagged.operator(A, rows, n_particles, fine, method)
        x, iters, residual, ok = krylov(method, M)
        lagged.report(unit * iters, ok)
        if not ok and lagged.reused:  # the lagged hierarchy was too stale: rebuild and retry
            M = lagged.operator(A, rows, n_particles, fine, method)
            x, iters2, residual, ok = krylov(method, M)
            iters += iters2
            lagged.report(unit * iters2, ok)
    else:
        M = make_preconditioner(A, preconditioner, method)
        x, iters, residual, ok = krylov(method, M)
    tried = f"{method} + {preconditioner}"
    if not ok:
        # BiCGSTAB can break down on the nonsymmetric matrix, GMRES cannot (it may stagnate);
        # CG needs a symmetric matrix: the other method gets a try
        other = "bicgstab" if method == "gmres" else "gmres"
        x2, it2, res2, ok = krylov(other, M, fallback=True)
        iters += it2
        tried += f", then {other}"
        if res2 < residual:
            x, residual = x2, res2
    if not ok:
        raise PressureSolveError(
            f"pressure Poisson solve ({tried}) did not converge: relative "
            f"residual {residual:.3e} after {iters} iterations (tolerance {tolerance:g}, "
            f"fluid.pressure_solver.max_iterations = {max_iterations})", residual)
    return PPESolution(x, iters, residual)


def _krylov(A, b, x0, bnorm, method, M, tolerance, max_iterations, workspace=None,
            fallback=False):
    """One Krylov solve from x0; returns (x, iterations, relative residual, converged).
    GMRES keeps its basis in ``workspace`` (fluid_solver.workspace) when given: 2m + 1
    vectors, 46 MB for a 3D 100k system, whose first-touch page faults would cost every
    solve several ms.  ``fallback``: the retry after a failed solve of the other method,
    which gets the stronger V(1,1)-cycle."""
    if isinstance(M, _Operator) and M.lu is None:
        x = x0.copy()
        n = b.shape[0]
        # GMRES and BiCGSTAB do not need a symmetric preconditioner: V(0,1) (code 3), CG and
        # a fallback V(1,1) (code 2).  Captured systems of the benchmark dam breaks, min of 3-5
        # timings each, summed, V(1,1) -> V(0,1): 3D 100k (every 30th step to 180) GMRES 682
        # -> 550 ms (50 -> 63 iterations), BiCGSTAB 730 -> 633 (30 -> 40); 2D 25k (every 250th
        # to t* = 4) GMRES 146 -> 133, BiCGSTAB 149 -> 125 (60 -> 71).  (V(0,1) on the fine
        # level only: between the two.)
        code = 3 if M.code == 2 and method != "cg" and not fallback else M.code
        if method == "gmres":
            m = min(GMRES_RESTART, max(n, 1))
            basis = _ws.get(workspace, "ppe.gmres_basis", (2 * m + 1, n))
            iters, status, rnorm = _gmres(M.amat, M.fine, M.trans, M.coarse, code, b, x,
                                          tolerance * bnorm, max_iterations, _nblock(),
                                          basis[:m + 1], basis[m + 1:])
        else:
            loop = _pcg if method == "cg" else _bicgstab
            iters, status, rnorm = loop(M.amat, M.fine, M.trans, M.coarse, code, b, x,
                                        tolerance * bnorm, max_iterations, _nblock())
        residual = float(rnorm / bnorm)
        ok = status == 0 and np.isfinite(residual) and residual <= tolerance
        return x, int(iters), residual, ok
    if isinstance(M, _Operator):
        M = M.linear_operator()
    iters = [0]

    def count(_):
        iters[0] += 1

    kw = dict(rtol=tolerance, atol=0.0, maxiter=max_iterations, M=M, callback=count)
    if method == "gmres":   # maxiter counts restart cycles: keep inner iterations <= the cap
        restart = min(50, max_iterations)
        kw.update(restart=restart, maxiter=-(-max_iterations // restart), callback_type="pr_norm")
    solver = {"bicgstab": spla.bicgstab, "gmres": spla.gmres, "cg": spla.cg}[method]
    x, info = solver(A, b, x0=x0, **kw)
    residual = float(np.linalg.norm(b - A @ x) / bnorm) if np.all(np.isfinite(x)) else np.inf
    ok = info == 0 and residual <= 10.0 * tolerance
    return x, iters[0], residual, ok
