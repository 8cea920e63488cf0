"""One-sided (upwind) approximations of a first derivative: first-order upwind, ENO2, WENO3, WENO5.

Every scheme is written once, as a function of five first differences `w1..w5` of the value (not yet
divided by the spacing) ordered from the upwind side to the downwind side of the node:

* left derivative D-V_i:  w1..w5 = d(i-3), d(i-2), d(i-1), d(i), d(i+1)
* right derivative D+V_i: w1..w5 = d(i+2), d(i+1), d(i),   d(i-1), d(i-2)

with d(j) = V(j+1) - V(j). Mirroring the stencil this way turns a right derivative into the same formula
as a left one (Osher & Fedkiw, "Level Set Methods", ch. 3). The result is divided by the spacing by the
caller (the solver folds 1/dx into the field). First-order upwind uses w3 only; ENO2 and WENO3 use
w2..w4; WENO5 uses w1..w5.

The WENO epsilon is relative, eps = 1e-6 * max(w_k^2) + tiny (Osher-Fedkiw's choice, as in the Level
Set Toolbox), so the schemes are invariant to the scale of V and to the spacing. The nonlinear weights
are written as ratios of (beta + eps) so that nothing over- or underflows in float32.

The same formulas exist twice: as scalar numba functions (the CPU kernel, `kernels.py`) and as
vectorised array functions for torch tensors (`torch_backend.py`, used on a GPU).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Scheme:
    name: str
    code: int  # the kernel's switch
    ghost: int  # ghost cells needed on each side
    order: int  # formal order of accuracy in smooth regions


SCHEMES: dict[str, Scheme] = {
    "upwind1": Scheme("upwind1", 1, 1, 1),
    "eno2": Scheme("eno2", 2, 2, 2),
    "weno3": Scheme("weno3", 3, 2, 3),
    "weno5": Scheme("weno5", 5, 3, 5),
}

# Constants handed to the kernel as an array of the solve's dtype, so that float32 arithmetic stays float32.
WENO_REL_EPS = 1e-6
TINY = 1e-30
CONSTANTS = (0.5, 1.5, WENO_REL_EPS, TINY, 1.0, 2.0, 13.0 / 12.0, 0.25, 3.0, 4.0,
             1.0 / 3.0, 7.0 / 6.0, 11.0 / 6.0, 1.0 / 6.0, 5.0 / 6.0, 0.1, 0.6, 0.3, 0.0)
(K_HALF, K_1_5, K_EPS, K_TINY, K_ONE, K_TWO, K_13_12, K_QUARTER, K_THREE, K_FOUR,
 K_THIRD, K_7_6, K_11_6, K_SIXTH, K_5_6, K_D1, K_D2, K_D3, K_ZERO) = range(len(CONSTANTS))


def constants(dtype) -> tuple:
    """The constants as a tuple of scalars of `dtype` (a tuple, not an array: the kernel's loops then
    hold them in registers and vectorise)."""
    t = np.dtype(dtype).type
    return tuple(t(c) for c in CONSTANTS)


# ---------------------------------------------------------------------------------------------------
# Scalar forms (numba). Imported lazily by kernels.py; written as plain Python so that they also serve as
# a readable reference and can be unit-tested without numba.


def eno2(w2, w3, w4, K):
    """ENO2: the first-order difference plus the second difference of smaller magnitude."""
    a = w3 - w2
    b = w4 - w3
    c = a if abs(a) <= abs(b) else b
    return w3 + K[K_HALF] * c


def weno3(w2, w3, w4, K):
    """WENO3 (2nd-order ENO stencils combined with ideal weights 1/3, 2/3)."""
    p0 = K[K_1_5] * w3 - K[K_HALF] * w2
    p1 = K[K_HALF] * (w3 + w4)
    eps = K[K_EPS] * max(w2 * w2, max(w3 * w3, w4 * w4)) + K[K_TINY]
    b0 = w3 - w2
    b1 = w4 - w3
    q = (b0 * b0 + eps) / (b1 * b1 + eps)
    omega0 = K[K_ONE] / (K[K_ONE] + K[K_TWO] * q * q)
    return p1 + omega0 * (p0 - p1)


def weno5(w1, w2, w3, w4, w5, K):
    """WENO5 of Jiang & Peng (2000), the Level Set Toolbox's upwindFirstWENO5a."""
    p1 = K[K_THIRD] * w1 - K[K_7_6] * w2 + K[K_11_6] * w3
    p2 = -K[K_SIXTH] * w2 + K[K_5_6] * w3 + K[K_THIRD] * w4
    p3 = K[K_THIRD] * w3 + K[K_5_6] * w4 - K[K_SIXTH] * w5
    t1 = w1 - K[K_TWO] * w2 + w3
    t2 = w1 - K[K_FOUR] * w2 + K[K_THREE] * w3
    s1 = K[K_13_12] * t1 * t1 + K[K_QUARTER] * t2 * t2
    t1 = w2 - K[K_TWO] * w3 + w4
    t2 = w2 - w4
    s2 = K[K_13_12] * t1 * t1 + K[K_QUARTER] * t2 * t2
    t1 = w3 - K[K_TWO] * w4 + w5
    t2 = K[K_THREE] * w3 - K[K_FOUR] * w4 + w5
    s3 = K[K_13_12] * t1 * t1 + K[K_QUARTER] * t2 * t2
    m = max(max(w1 * w1, w2 * w2), max(max(w3 * w3, w4 * w4), w5 * w5))
    eps = K[K_EPS] * m + K[K_TINY]
    e1 = (s2 + eps) / (s1 + eps)
    e3 = (s2 + eps) / (s3 + eps)
    a1 = K[K_D1] * e1 * e1
    a3 = K[K_D3] * e3 * e3
    a2 = K[K_D2]
    return (a1 * p1 + a2 * p2 + a3 * p3) / (a1 + a2 + a3)


# ---------------------------------------------------------------------------------------------------
# Vectorised forms (torch tensors or numpy arrays): the same formulas, elementwise.


def eno2_v(w2, w3, w4, xp):
    a = w3 - w2
    b = w4 - w3
    return w3 + 0.5 * xp.where(abs(a) <= abs(b), a, b)


def weno3_v(w2, w3, w4, xp):
    p0 = 1.5 * w3 - 0.5 * w2
    p1 = 0.5 * (w3 + w4)
    eps = WENO_REL_EPS * xp.maximum(w2 * w2, xp.maximum(w3 * w3, w4 * w4)) + TINY
    q = ((w3 - w2) ** 2 + eps) / ((w4 - w3) ** 2 + eps)
    omega0 = 1.0 / (1.0 + 2.0 * q * q)
    return p1 + omega0 * (p0 - p1)


def weno5_v(w1, w2, w3, w4, w5, xp):
    p1 = w1 / 3.0 - 7.0 / 6.0 * w2 + 11.0 / 6.0 * w3
    p2 = -w2 / 6.0 + 5.0 / 6.0 * w3 + w4 / 3.0
    p3 = w3 / 3.0 + 5.0 / 6.0 * w4 - w5 / 6.0
    s1 = 13.0 / 12.0 * (w1 - 2 * w2 + w3) ** 2 + 0.25 * (w1 - 4 * w2 + 3 * w3) ** 2
    s2 = 13.0 / 12.0 * (w2 - 2 * w3 + w4) ** 2 + 0.25 * (w2 - w4) ** 2
    s3 = 13.0 / 12.0 * (w3 - 2 * w4 + w5) ** 2 + 0.25 * (3 * w3 - 4 * w4 + w5) ** 2
    m = xp.maximum(xp.maximum(w1 * w1, w2 * w2), xp.maximum(xp.maximum(w3 * w3, w4 * w4), w5 * w5))
    eps = WENO_REL_EPS * m + TINY
    e1 = (s2 + eps) / (s1 + eps)
    e3 = (s2 + eps) / (s3 + eps)
    a1 = 0.1 * e1 * e1
    a3 = 0.3 * e3 * e3
    return (a1 * p1 + 0.6 * p2 + a3 * p3) / (a1 + 0.6 + a3)


def one_sided_v(code: int, w, xp):
    """w: sequence (w1..w5) of same-shaped arrays (unused entries may be None) -> derivative * spacing."""
    if code == 1:
        return w[2]
    if code == 2:
        return eno2_v(w[1], w[2], w[3], xp)
    if code == 3:
        return weno3_v(w[1], w[2], w[3], xp)
    if code == 5:
        return weno5_v(w[0], w[1], w[2], w[3], w[4], xp)
    raise ValueError(f"unknown scheme code {code}")
