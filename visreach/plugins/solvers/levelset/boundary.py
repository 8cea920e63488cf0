"""Ghost cells: each dimension is padded by `g` cells on both sides, periodic or extrapolated.

Extrapolation is the Level Set Toolbox's default `addGhostExtrapolate` (and hj_reachability's
`extrapolate_away_from_zero`): linear extrapolation whose slope is the magnitude of the edge slope,
directed away from zero, so that a ghost cell keeps the sign of the edge value. Outside the grid the
value is thus never pulled towards the zero level set, which keeps the boundary from creating or
destroying parts of the tube; inside the tube (V <= 0) it makes the outside look "more inside".

The functions work on numpy arrays and on torch tensors alike (`xp` is the module).
"""

from __future__ import annotations


def _index(ndim: int, d: int, sl: slice) -> tuple:
    return (slice(None),) * d + (sl,) + (slice(None),) * (ndim - d - 1)


def interior(shape: tuple[int, ...], g: int) -> tuple:
    return tuple(slice(g, g + n) for n in shape)


def fill_ghosts(P, shape: tuple[int, ...], g: int, periodic: tuple[bool, ...], xp) -> None:
    """Fill, in place, the ghost slabs of the padded array P (interior already set) along every dimension.

    Corners (ghost in two dimensions at once) are left as they are: the stencils are axis-aligned and
    never read them.
    """
    ndim = len(shape)
    for d, n in enumerate(shape):
        lo, hi = g, g + n - 1  # first and last interior index along d
        at = lambda i: P[_index(ndim, d, slice(i, i + 1))]  # noqa: E731  (keeps the dim)
        if periodic[d]:
            for k in range(1, g + 1):
                P[_index(ndim, d, slice(lo - k, lo - k + 1))] = at(hi + 1 - k)
                P[_index(ndim, d, slice(hi + k, hi + k + 1))] = at(lo + k - 1)
            continue
        e_lo, e_hi = at(lo), at(hi)
        if n > 1:
            s_lo = xp.sign(e_lo) * abs(at(lo + 1) - e_lo)
            s_hi = xp.sign(e_hi) * abs(e_hi - at(hi - 1))
        else:
            s_lo = s_hi = 0 * e_lo
        for k in range(1, g + 1):
            P[_index(ndim, d, slice(lo - k, lo - k + 1))] = e_lo + k * s_lo
            P[_index(ndim, d, slice(hi + k, hi + k + 1))] = e_hi + k * s_hi


def pad_into(P, values, shape: tuple[int, ...], g: int, periodic: tuple[bool, ...], xp) -> None:
    """Copy `values` into the interior of P and fill its ghost cells."""
    P[interior(shape, g)] = values
    fill_ghosts(P, shape, g, periodic, xp)
