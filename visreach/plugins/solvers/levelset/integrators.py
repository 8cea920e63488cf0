"""Total-variation-diminishing (strong-stability-preserving) Runge-Kutta schemes of order 1, 2 and 3.

In the Shu-Osher form every stage is an Euler step blended with the step's initial value:

    u(k) = a_k * u0 + b_k * (u(k-1) + dt * L(u(k-1))),   u(0) = u0,

and the step's result is the last stage. The blends are those of the Level Set Toolbox's odeCFL1/2/3
and hj_reachability's *_total_variation_diminishing_runge_kutta (Shu & Osher 1988).
"""

from __future__ import annotations

# name -> ((a_1, b_1), (a_2, b_2), ...)
INTEGRATORS: dict[str, tuple[tuple[float, float], ...]] = {
    "rk1": ((0.0, 1.0),),
    "rk2": ((0.0, 1.0), (0.5, 0.5)),
    "rk3": ((0.0, 1.0), (0.75, 0.25), (1.0 / 3.0, 2.0 / 3.0)),
}
