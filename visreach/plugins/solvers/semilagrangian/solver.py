"""The `semi-lagrangian` solver: the value carried back along the closed loop's characteristics.

A closed loop has no control to optimise, so the value at x after a step of length T is the value at
phi_T(x), where the interpolated field carries x in time T, combined with what the path met on the way
(the least target level for a brt, the reach-avoid combination for a brat). The field does not change,
so every node's characteristic is traced once per step length, and each step is then one multilinear
interpolation of the value per node. A finite-difference scheme interpolates (and so diffuses) once per
CFL step, a fraction of a cell; this one once per step of several cells, which keeps the edges of a
discontinuous closed loop's sets (crashing beside reaching paths) far sharper. docs/solver.md.
"""

from __future__ import annotations

import math
import time as _time
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from visreach.core.contracts import Progress, Solver
from visreach.core.problem import Problem, Solution

from ..levels import scaled_level

MODES = {"brs": 0, "brt": 1, "brat": 2}


class SemiLagrangianConfig(BaseModel):
    """Settings of the built-in semi-Lagrangian solver."""

    model_config = ConfigDict(extra="forbid")

    cells: float = Field(
        16.0, gt=0,
        description="Step length in cells: one step lasts as long as the fastest node takes to cross this many "
        "cells along one axis. Longer steps interpolate the value less often (less smearing) and cost more "
        "tracing once. Ignored when `step` is set.",
    )
    step: float | None = Field(
        None, gt=0, description="Step length in the problem's time units; overrides `cells` when set."
    )
    substep: float = Field(
        0.5, gt=0, le=1,
        description="Largest move of a traced path per midpoint substep, in cells along any axis; the path's "
        "target and obstacle levels are looked at after every substep.",
    )
    levels: Literal["raw", "scaled"] = Field(
        "raw",
        description="brat only: the goal's and the obstacles' level functions as given (raw), or each divided by "
        "its depth on the grid and clipped to [-1, 1] (scaled); the same reach-avoid set, interpolated evenly "
        "across its jumps (docs/solver.md).",
    )
    converge: float | None = Field(
        None, gt=0,
        description="Stop early when max |dV| / dt over a step falls below this; null runs to the horizon.",
    )
    dtype: Literal["float32", "float64"] = Field("float32", description="Floating-point type of the value.")
    threads: int | None = Field(
        None, ge=1, description="CPU threads to use; null uses every core the process may run on."
    )


class SemiLagrangianSolver(Solver):
    """One multilinear interpolation per node and step, along characteristics traced once."""

    name = "semi-lagrangian"
    Config = SemiLagrangianConfig
    version = "1.0"

    def solve(self, problem: Problem, progress: Progress | None = None) -> Solution:
        problem.check()
        from . import kernels

        started = _time.perf_counter()
        cfg = self.config
        grid, mode = problem.grid, problem.mode
        shape = np.array(grid.shape, dtype=np.int64)
        strides = np.array([math.prod(grid.shape[d + 1:]) for d in range(grid.ndim)], dtype=np.int64)
        periodic = np.array(grid.periodic, dtype=np.bool_)
        threads = kernels.set_threads(cfg.threads)
        nodes = grid.size
        nblocks = max(1, min(nodes, 16 * threads))
        dtype = np.dtype(cfg.dtype)

        fields = problem.field if problem.choose else problem.field[None]
        velocity = np.empty((fields.shape[0], nodes, grid.ndim))
        for d, dx in enumerate(grid.spacing):
            velocity[:, :, d] = fields[..., d].reshape(fields.shape[0], -1) / dx
        rate = float(np.abs(velocity).max()) if velocity.size else 0.0

        target = np.asarray(problem.target, dtype=np.float64)
        obstacle = None if mode != "brat" or problem.obstacle is None else np.asarray(problem.obstacle, np.float64)
        if mode == "brat" and cfg.levels == "scaled":
            target = scaled_level(target)
            if obstacle is not None:
                obstacle = -scaled_level(-obstacle)
        levels = np.empty((nodes, 2 if mode == "brat" else 1))
        levels[:, 0] = target.reshape(-1)
        if mode == "brat":
            levels[:, 1] = obstacle.reshape(-1) if obstacle is not None else np.inf
        V = target.copy()
        if obstacle is not None:
            np.maximum(V, -obstacle, out=V)
        V = V.reshape(-1).astype(dtype)

        horizon = float(problem.horizon)
        nominal = cfg.step if cfg.step is not None else (cfg.cells / rate if rate > 0 else max(horizon, 1.0))
        traces: dict[float, tuple] = {}
        trace_s = 0.0

        def traced(T: float):
            nonlocal trace_s
            key = round(T, 12)
            if key not in traces:
                t0 = _time.perf_counter()
                substeps = max(1, math.ceil(rate * T / cfg.substep - 1e-9))
                K = velocity.shape[0]
                end = np.empty((K, nodes, grid.ndim))
                lmin = np.empty((K, nodes))
                gmax = np.empty((K, nodes))
                for c in range(K):
                    kernels.trace(velocity[c], levels, shape, strides, periodic, T / substeps, substeps,
                                  MODES[mode], nblocks, end[c], lmin[c], gmax[c])
                traces[key] = (end, lmin, gmax, substeps)
                trace_s += _time.perf_counter() - t0
            return traces[key]

        outs = sorted(set(float(t) for t in problem.output_times))
        snapshots: dict[float, np.ndarray] = {}
        if outs and outs[0] == 0.0:
            snapshots[0.0] = V.reshape(grid.shape).copy()
        pending = [t for t in outs if t > 0.0]
        out = np.empty_like(V)
        tau, steps, stop_reason, last_rate = 0.0, 0, "horizon", None
        while tau < horizon and stop_reason == "horizon":
            stop = pending[0] if pending else horizon
            n = max(1, math.ceil((stop - tau) / nominal - 1e-9))
            T = (stop - tau) / n
            end, lmin, gmax, _ = traced(T)
            for i in range(n):
                kernels.step(V, end, lmin, gmax, shape, strides, periodic, MODES[mode], problem.choose != "max",
                             nblocks, out)
                steps += 1
                tau = stop if i == n - 1 else tau + T
                change = float(np.max(np.abs(out - V))) if cfg.converge is not None else None
                V, out = out, V
                if progress is not None:
                    progress(tau)
                if change is not None:
                    last_rate = change / T
                    if last_rate < cfg.converge:
                        stop_reason = "converged"
                        break
            if pending and tau == stop:
                snapshots[pending.pop(0)] = V.reshape(grid.shape).copy()
        value = V.reshape(grid.shape).copy()
        filled = []
        for t in pending:  # converged before these: the value no longer changes
            snapshots[t] = value.copy()
            filled.append(t)
        info = {
            "solver": "semi-lagrangian",
            **({"choose": problem.choose, "choices": int(problem.field.shape[0])} if problem.choose else {}),
            # the longest step taken and its substeps (steps are shortened to land on output times)
            "step": max(traces) if traces else 0.0,
            "substeps": traces[max(traces)][3] if traces else 0,
            "cells": cfg.cells if cfg.step is None else None,
            "substep": cfg.substep,
            **({"levels": cfg.levels} if mode == "brat" else {}),
            "dtype": cfg.dtype,
            "threads": threads,
            "trace_s": trace_s,
            "wall_s": _time.perf_counter() - started,
        }
        if last_rate is not None:
            info["last_rate"] = last_rate
        if filled:
            info["snapshots_after_convergence"] = filled
        return Solution(value=value, time=tau, steps=steps, stop_reason=stop_reason,
                        snapshots=dict(sorted(snapshots.items())), info=info)
