"""The vectorised backend (torch): the same scheme as kernels.py, as whole-array operations.

Used on a GPU (torch sees CUDA), and on the CPU where numba is not installed. It builds a handful of
full-size temporaries per dimension, which a GPU has room for.
"""

from __future__ import annotations

from . import schemes as S
from .boundary import interior


def _shifted(P, shape, g, d, off):
    """The interior block of P moved by `off` cells along dimension d."""
    idx = list(interior(shape, g))
    idx[d] = slice(g + off, g + off + shape[d])
    return P[tuple(idx)]


def rhs(P, C, shape, g, code, torch):
    """L(u) = sum_d c_d * D_d u on the grid's nodes (P: padded stage input; C: [ndim, *shape], f_d/dx_d)."""
    acc = torch.zeros(shape, dtype=P.dtype, device=P.device)
    lo, hi = {1: (-1, 0), 2: (-2, 1), 3: (-2, 1), 5: (-3, 2)}[code]
    for d in range(len(shape)):
        c = C[d]
        right = c > 0
        # diff[m] = u(i+m+1) - u(i+m)
        diff = {m: _shifted(P, shape, g, d, m + 1) - _shifted(P, shape, g, d, m) for m in range(lo, hi + 1)}
        # w_k in upwind-to-downwind order (schemes.py): right w_k = diff[3-k], left w_k = diff[k-4]
        w = []
        for k in range(1, 6):
            mr, ml = 3 - k, k - 4
            if mr in diff and ml in diff:
                w.append(torch.where(right, diff[mr], diff[ml]))
            else:
                w.append(None)
        acc += c * S.one_sided_v(code, w, torch)
        del diff, w
    return acc


def rhs_choice(P, C, shape, g, code, least, torch):
    """An optimal-control problem's L(u) = min_k (least) or max_k of sum_d c_kd D_kd u; C: [K, ndim, *shape]."""
    acc = torch.zeros((C.shape[0],) + tuple(shape), dtype=P.dtype, device=P.device)
    lo, hi = {1: (-1, 0), 2: (-2, 1), 3: (-2, 1), 5: (-3, 2)}[code]
    for d in range(len(shape)):
        diff = {m: _shifted(P, shape, g, d, m + 1) - _shifted(P, shape, g, d, m) for m in range(lo, hi + 1)}
        right = S.one_sided_v(code, [diff.get(3 - k) for k in range(1, 6)], torch)
        left = S.one_sided_v(code, [diff.get(k - 4) for k in range(1, 6)], torch)
        c = C[:, d]
        acc += c * torch.where(c > 0, right, left)
        del diff
    return acc.amin(dim=0) if least else acc.amax(dim=0)
