"""The numba kernels: multilinear interpolation at a point, tracing characteristics, one value step.

Positions are in index units (node i of an axis at i), so that an axis is [0, n - 1], or [0, n) when
it is periodic. Grid arrays are flat (C order) with `strides[d]` the flat stride of dimension d. Off
a non-periodic axis a position is clamped to it, as `Grid.interpolate` does.
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as the levelset kernels: don't spin on shared cores

import numpy as np  # noqa: E402
from numba import njit, prange  # noqa: E402

BRS, BRT, BRAT = 0, 1, 2


@njit(inline="always", cache=True, nogil=True)
def _corners(p, shape, strides, periodic, lo, hi, frac):  # pragma: no cover
    """Fill the flat offsets of the lower and upper nodes and the fractions of position p, per axis."""
    for d in range(shape.shape[0]):
        n = shape[d]
        t = p[d]
        if periodic[d]:
            t = t - n * math.floor(t / n)
            i0 = int(math.floor(t))
            if i0 >= n:  # t rounded up to n
                i0 = n - 1
            i1 = i0 + 1
            if i1 == n:
                i1 = 0
            f = t - i0
        elif n == 1:
            i0, i1, f = 0, 0, 0.0
        else:
            t = min(max(t, 0.0), n - 1.0)
            i0 = min(int(math.floor(t)), n - 2)
            i1 = i0 + 1
            f = t - i0
        lo[d] = i0 * strides[d]
        hi[d] = i1 * strides[d]
        frac[d] = f


@njit(inline="always", cache=True, nogil=True)
def _interp(values, p, shape, strides, periodic, lo, hi, frac, out):  # pragma: no cover
    """Multilinear interpolation of values [nodes, C] at position p into out [C]."""
    _corners(p, shape, strides, periodic, lo, hi, frac)
    ndim = shape.shape[0]
    out[:] = 0.0
    for corner in range(1 << ndim):
        w = 1.0
        off = 0
        for d in range(ndim):
            if (corner >> d) & 1:
                w *= frac[d]
                off += hi[d]
            else:
                w *= 1.0 - frac[d]
                off += lo[d]
        if w != 0.0:
            for c in range(values.shape[1]):
                out[c] += w * values[off, c]


@njit(inline="always", cache=True, nogil=True)
def _wrap(p, shape, periodic):  # pragma: no cover
    for d in range(shape.shape[0]):
        n = shape[d]
        if periodic[d]:
            p[d] = p[d] - n * math.floor(p[d] / n)
        else:
            p[d] = min(max(p[d], 0.0), n - 1.0)


@njit(parallel=True, cache=True, nogil=True)
def trace(velocity, levels, shape, strides, periodic, dt, substeps, mode, nblocks, end, lmin, gmax):  # pragma: no cover
    """Follow the characteristic from every node for substeps x dt (midpoint rule on the interpolated
    field, `velocity` [nodes, ndim] in index units per second) and record along it, at every substep:

    end [nodes, ndim]  where it ends;
    lmin [nodes]       brt: the least target level met; brat: the least over the path of
                       max(target level there, the largest obstacle depth met so far);
    gmax [nodes]       brat: the largest obstacle depth (-obstacle level) met on the whole path.

    `levels` [nodes, 2] holds the target level and, for brat, the obstacle level.
    """
    ndim = shape.shape[0]
    nodes = velocity.shape[0]
    for blk in prange(nblocks):
        lo = np.empty(ndim, np.int64)
        hi = np.empty(ndim, np.int64)
        frac = np.empty(ndim)
        p = np.empty(ndim)
        q = np.empty(ndim)
        k = np.empty(ndim)
        lv = np.empty(levels.shape[1])
        for i in range(blk * nodes // nblocks, (blk + 1) * nodes // nblocks):
            for d in range(ndim):
                p[d] = (i // strides[d]) % shape[d]
            g = -levels[i, 1] if mode == BRAT else 0.0
            best = max(levels[i, 0], g) if mode == BRAT else levels[i, 0]
            for _ in range(substeps):
                _interp(velocity, p, shape, strides, periodic, lo, hi, frac, k)
                for d in range(ndim):
                    q[d] = p[d] + 0.5 * dt * k[d]
                _wrap(q, shape, periodic)
                _interp(velocity, q, shape, strides, periodic, lo, hi, frac, k)
                for d in range(ndim):
                    p[d] = p[d] + dt * k[d]
                _wrap(p, shape, periodic)
                if mode != BRS:
                    _interp(levels, p, shape, strides, periodic, lo, hi, frac, lv)
                    if mode == BRAT:
                        g = max(g, -lv[1])
                        best = min(best, max(lv[0], g))
                    else:
                        best = min(best, lv[0])
            for d in range(ndim):
                end[i, d] = p[d]
            lmin[i] = best
            gmax[i] = g


@njit(parallel=True, cache=True, nogil=True)
def step(value, end, lmin, gmax, shape, strides, periodic, mode, choose_min, nblocks, out):  # pragma: no cover
    """out = the value after one step: per candidate k, the value carried back from where its
    characteristic ends, combined with what the path met (lmin, gmax); then the best candidate
    (least if choose_min, else greatest); for brt and brat never above the value before the step.
    `end` is [K, nodes, ndim], `lmin` and `gmax` [K, nodes]."""
    ndim = shape.shape[0]
    K = end.shape[0]
    nodes = end.shape[1]
    v2 = value.reshape((nodes, 1))
    for blk in prange(nblocks):
        lo = np.empty(ndim, np.int64)
        hi = np.empty(ndim, np.int64)
        frac = np.empty(ndim)
        vi = np.empty(1)
        for i in range(blk * nodes // nblocks, (blk + 1) * nodes // nblocks):
            best = 0.0
            for c in range(K):
                _interp(v2, end[c, i], shape, strides, periodic, lo, hi, frac, vi)
                v = vi[0]
                if mode == BRAT:
                    v = min(lmin[c, i], max(gmax[c, i], v))
                elif mode == BRT:
                    v = min(lmin[c, i], v)
                if c == 0 or (v < best if choose_min else v > best):
                    best = v
            # the exact brt and brat values only fall as the horizon grows; steps of another length
            # (to land on an output time) interpolate elsewhere and could lift a node by a hair
            out[i] = min(best, value[i]) if mode != BRS else best


def set_threads(threads):
    import numba

    if threads is not None:
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    return numba.get_num_threads()
