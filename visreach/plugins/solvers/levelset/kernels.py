"""The CPU kernel (numba): one fused Runge-Kutta stage over the whole grid, both cores.

For every node it forms L(u) = sum_d c_d * D_d u, where c_d = f_d / dx_d and D_d is the one-sided
derivative (times dx_d) on the side the characteristic comes from (right where f_d > 0, left where
f_d < 0; see docs/solver.md), restricts L to <= 0 for a tube, and writes the stage's blend
a * u0 + b * (u + dt * L) -- no full-size temporaries. Work is split over rows (all indices but the
last), the inner loop runs along the contiguous last axis.

`P` (the stage input), `u0` (the step's initial value) and `out` are padded arrays (see boundary.py),
flattened, of the same shape: the kernel writes the interior of `out`, whose ghost cells are filled
before it serves as the next stage's `P`. `rowoff[r]` is the flat offset of the first interior node of
row r and `pstrides[d]` the flat stride of dimension d; `C` is [ndim, nodes], unpadded.
"""

from __future__ import annotations

import os

# numba's default OpenMP layer spins its idle threads between parallel regions; with the cores shared
# (other solves, other users) the spinning steals the very cores the next stage needs. Sleep instead,
# unless the user chose otherwise. libgomp reads it once, when it is loaded: torch's bundled libgomp
# has the same soname and is shared with numba when torch was imported first, and then this is too late
# (set OMP_WAIT_POLICY=PASSIVE in the environment instead).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
from numba import njit, prange  # noqa: E402

from . import schemes as S

_eno2 = njit(inline="always", cache=True, error_model="numpy")(S.eno2)
_weno3 = njit(inline="always", cache=True, error_model="numpy")(S.weno3)
_weno5 = njit(inline="always", cache=True, error_model="numpy")(S.weno5)


@njit(parallel=True, fastmath=True, cache=True, nogil=True, error_model="numpy")
def stage(P, rowoff, pstrides, C, u0, out, a, b, dt, code, restrict, rowmax, K, nblocks):  # pragma: no cover
    """One stage, all rows; rows are dealt out in `nblocks` contiguous blocks (a few per thread)."""
    nrows = rowoff.shape[0]
    n = C.shape[1] // nrows
    for blk in prange(nblocks):
        acc = np.empty(n, dtype=P.dtype)
        for r in range(blk * nrows // nblocks, (blk + 1) * nrows // nblocks):
            _row(P, rowoff[r], r * n, n, pstrides, C, u0, out, a, b, dt, code, restrict, rowmax, K, acc, r)


@njit(fastmath=True, cache=True, nogil=True, error_model="numpy")
def _row(P, pb, ob, n, pstrides, C, u0, out, a, b, dt, code, restrict, rowmax, K, acc, r):  # pragma: no cover
    ndim = pstrides.shape[0]
    zero = K[S.K_ZERO]
    acc[:] = zero
    # Unsigned indices: numba then skips its negative-index wraparound, and LLVM vectorises the loops.
    pb = np.uint64(pb)
    ob = np.uint64(ob)
    for d in range(ndim):
        s = np.uint64(pstrides[d])
        s2 = s + s
        s3 = s2 + s
        c = C[d]
        if code == 1:
            for k in range(np.uint64(n)):
                p = pb + k
                ck = c[ob + k]
                dm1 = P[p] - P[p - s]
                d0 = P[p + s] - P[p]
                acc[k] += ck * (d0 if ck > zero else dm1)
        elif code == 2:
            for k in range(np.uint64(n)):
                p = pb + k
                ck = c[ob + k]
                dm2 = P[p - s] - P[p - s2]
                dm1 = P[p] - P[p - s]
                d0 = P[p + s] - P[p]
                dp1 = P[p + s2] - P[p + s]
                right = ck > zero
                w2 = dp1 if right else dm2
                w3 = d0 if right else dm1
                w4 = dm1 if right else d0
                acc[k] += ck * _eno2(w2, w3, w4, K)
        elif code == 3:
            for k in range(np.uint64(n)):
                p = pb + k
                ck = c[ob + k]
                dm2 = P[p - s] - P[p - s2]
                dm1 = P[p] - P[p - s]
                d0 = P[p + s] - P[p]
                dp1 = P[p + s2] - P[p + s]
                right = ck > zero
                w2 = dp1 if right else dm2
                w3 = d0 if right else dm1
                w4 = dm1 if right else d0
                acc[k] += ck * _weno3(w2, w3, w4, K)
        else:
            for k in range(np.uint64(n)):
                p = pb + k
                ck = c[ob + k]
                dm3 = P[p - s2] - P[p - s3]
                dm2 = P[p - s] - P[p - s2]
                dm1 = P[p] - P[p - s]
                d0 = P[p + s] - P[p]
                dp1 = P[p + s2] - P[p + s]
                dp2 = P[p + s3] - P[p + s2]
                right = ck > zero
                w1 = dp2 if right else dm3
                w2 = dp1 if right else dm2
                w3 = d0 if right else dm1
                w4 = dm1 if right else d0
                w5 = dm2 if right else dp1
                acc[k] += ck * _weno5(w1, w2, w3, w4, w5, K)
    m = zero
    for k in range(np.uint64(n)):
        L = acc[k]
        if restrict and L > zero:
            L = zero
        v = a * u0[pb + k] + b * (P[pb + k] + dt * L)
        out[pb + k] = v
        m = max(m, abs(v - u0[pb + k]))
    rowmax[r] = m



@njit(inline="always", cache=True, error_model="numpy")
def _sides(P, p, s, code, K):  # pragma: no cover
    """(left, right) one-sided derivatives (times dx) at flat index p along the dimension of stride s."""
    s2 = s + s
    s3 = s2 + s
    dm1 = P[p] - P[p - s]
    d0 = P[p + s] - P[p]
    if code == 1:
        return dm1, d0
    dm2 = P[p - s] - P[p - s2]
    dp1 = P[p + s2] - P[p + s]
    if code == 2:
        return _eno2(dm2, dm1, d0, K), _eno2(dp1, d0, dm1, K)
    if code == 3:
        return _weno3(dm2, dm1, d0, K), _weno3(dp1, d0, dm1, K)
    dm3 = P[p - s2] - P[p - s3]
    dp2 = P[p + s3] - P[p + s2]
    return _weno5(dm3, dm2, dm1, d0, dp1, K), _weno5(dp2, dp1, d0, dm1, dm2, K)


@njit(parallel=True, fastmath=True, cache=True, nogil=True, error_model="numpy")
def stage_choice(P, rowoff, pstrides, C, u0, out, a, b, dt, code, restrict, least, rowmax, K, nblocks):  # pragma: no cover
    """One stage of an optimal-control problem: C is [choices, ndim, nodes], and each node takes the
    smallest (least) or largest of the choices' upwind sums sum_d c_kd D_kd u. Both one-sided
    derivatives are formed once per node and dimension and shared by the choices."""
    nrows = rowoff.shape[0]
    nk = C.shape[0]
    n = C.shape[2] // nrows
    for blk in prange(nblocks):
        acc = np.empty((nk, n), dtype=P.dtype)
        for r in range(blk * nrows // nblocks, (blk + 1) * nrows // nblocks):
            _row_choice(P, rowoff[r], r * n, n, pstrides, C, u0, out, a, b, dt, code, restrict, least, rowmax, K,
                        acc, r)


@njit(fastmath=True, cache=True, nogil=True, error_model="numpy")
def _row_choice(P, pb, ob, n, pstrides, C, u0, out, a, b, dt, code, restrict, least, rowmax, K, acc, r):  # pragma: no cover
    ndim = pstrides.shape[0]
    nk = C.shape[0]
    zero = K[S.K_ZERO]
    acc[:, :] = zero
    pb = np.uint64(pb)
    ob = np.uint64(ob)
    for d in range(ndim):
        s = np.uint64(pstrides[d])
        for k in range(np.uint64(n)):
            left, right = _sides(P, pb + k, s, code, K)
            for j in range(nk):
                c = C[j, d, ob + k]
                acc[j, k] += c * (right if c > zero else left)
    m = zero
    for k in range(np.uint64(n)):
        L = acc[0, k]
        for j in range(1, nk):
            L = min(L, acc[j, k]) if least else max(L, acc[j, k])
        if restrict and L > zero:
            L = zero
        v = a * u0[pb + k] + b * (P[pb + k] + dt * L)
        out[pb + k] = v
        m = max(m, abs(v - u0[pb + k]))
    rowmax[r] = m


def set_threads(n: int | None) -> int:
    import numba

    numba.set_num_threads(min(n or numba.config.NUMBA_NUM_THREADS, numba.config.NUMBA_NUM_THREADS))
    return numba.get_num_threads()
