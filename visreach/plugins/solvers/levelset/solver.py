"""The `levelset` solver: the closed-loop HJ PDE dV/dtau = grad V . f(x) on a uniform grid.

See docs/solver.md for the numerics. The time loop lives here; the one-sided derivatives are in
schemes.py, the Runge-Kutta blends in integrators.py, the ghost cells in boundary.py, and the two
backends in kernels.py (numba, CPU) and torch_backend.py (torch, GPU or CPU).
"""

from __future__ import annotations

import math
import os
import sys
import time as _time
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from visreach.core.contracts import Progress, Solver
from visreach.core.errors import UserError
from visreach.core.problem import Problem, Solution

from ..levels import scaled_level
from . import boundary
from .integrators import INTEGRATORS
from .schemes import SCHEMES, constants

# accuracy preset -> (scheme, integrator): hj_reachability's SolverSettings.with_accuracy. (helperOC's
# HJIPDE_solve uses ENO3 rather than WENO3 for 'high'; it has no WENO3.)
PRESETS: dict[str, tuple[str, str]] = {
    "low": ("upwind1", "rk1"),
    "medium": ("eno2", "rk2"),
    "high": ("weno3", "rk3"),
    "very_high": ("weno5", "rk3"),
}


class LevelSetConfig(BaseModel):
    """Settings of the built-in level-set solver."""

    model_config = ConfigDict(extra="forbid")

    accuracy: Literal["low", "medium", "high", "very_high"] = Field(
        "high",
        description="Preset of spatial scheme and time integrator: low = upwind1 + rk1, medium = eno2 + rk2, "
        "high = weno3 + rk3, very_high = weno5 + rk3 (as hj_reachability's with_accuracy).",
    )
    scheme: Literal["upwind1", "eno2", "weno3", "weno5"] | None = Field(
        None, description="One-sided spatial derivative; overrides the preset's when set."
    )
    integrator: Literal["rk1", "rk2", "rk3"] | None = Field(
        None, description="TVD Runge-Kutta order of the time integration; overrides the preset's when set."
    )
    cfl: float = Field(
        0.75, gt=0, le=1,
        description="CFL number: dt = cfl / max over nodes of sum_i |f_i| / dx_i (the last step of each "
        "interval is shortened to land exactly on the horizon and on each output time).",
    )
    converge: float | None = Field(
        None, gt=0,
        description="Stop early when the largest change of the value per unit time, max |dV| / dt over a step, "
        "falls below this (like helperOC's stopConverge); null runs to the horizon.",
    )
    dtype: Literal["float32", "float64"] = Field("float32", description="Floating-point type of the solve.")
    device: Literal["auto", "cpu", "cuda"] = Field(
        "auto", description="Where to solve: cuda when torch sees a GPU (auto), else the CPU."
    )
    backend: Literal["auto", "numba", "torch"] = Field(
        "auto",
        description="CPU implementation: the fused numba kernel (auto, when numba is installed) or vectorised "
        "torch. On cuda the torch backend is always used.",
    )
    threads: int | None = Field(
        None, ge=1, description="CPU threads to use; null uses every core the process may run on."
    )
    levels: Literal["raw", "scaled"] = Field(
        "raw",
        description="brat only: solve with the goal's and the obstacles' level functions as given (raw), or "
        "each divided by its depth on the grid and clipped to [-1, 1] (scaled). The reach-avoid set is the "
        "same in exact arithmetic; scaled keeps the scheme's error from shrinking it where the value jumps "
        "(paths that crash beside paths that reach the goal; docs/solver.md).",
    )
    decrease_only: bool | None = Field(
        None,
        description="Let V only fall over the solve (dV/dtau <= 0 at every Runge-Kutta stage). Always on for brt; "
        "for brat the exact value falls too (reaching within a longer horizon is easier), and holding it keeps "
        "numerical diffusion from eroding the reach-avoid set over a long horizon. null: brt only.",
    )


def _cuda_available() -> bool:
    # Importing torch costs a few hundred MB and a second or two; skip it where no NVIDIA driver is loaded.
    if "torch" not in sys.modules and not os.path.exists("/proc/driver/nvidia"):
        return False
    try:
        import torch
    except ImportError:  # pragma: no cover
        return False
    return bool(torch.cuda.is_available())


def _numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:  # pragma: no cover
        return False
    return True


class LevelSetSolver(Solver):
    """Upwind finite differences (first order, ENO2, WENO3, WENO5) with TVD Runge-Kutta time stepping."""

    name = "levelset"
    Config = LevelSetConfig
    version = "1.1"  # 1.1: the levels option

    # ------------------------------------------------------------------------------------------ choices
    def settings(self) -> dict:
        cfg = self.config
        scheme, integrator = PRESETS[cfg.accuracy]
        scheme = cfg.scheme or scheme
        integrator = cfg.integrator or integrator
        device = cfg.device
        if device == "auto":
            device = "cuda" if _cuda_available() else "cpu"
        if device == "cuda":
            if not _cuda_available():
                raise UserError("solver.device is 'cuda' but torch sees no CUDA device; use 'auto' or 'cpu'")
            backend = "torch"
        elif cfg.backend == "auto":
            backend = "numba" if _numba_available() else "torch"
        else:
            backend = cfg.backend
            if backend == "numba" and not _numba_available():
                raise UserError("solver.backend is 'numba' but numba is not installed (pip install numba)")
        return {"scheme": scheme, "integrator": integrator, "device": device, "backend": backend}

    # ------------------------------------------------------------------------------------------ solve
    def solve(self, problem: Problem, progress: Progress | None = None) -> Solution:
        problem.check()
        s = self.settings()
        started = _time.perf_counter()
        grid = problem.grid
        shape = grid.shape
        dtype = np.dtype(self.config.dtype)
        scheme = SCHEMES[s["scheme"]]
        stages = INTEGRATORS[s["integrator"]]
        g = scheme.ghost
        mode = problem.mode

        # c_d = f_d / dx_d, dimension first; the CFL bound is static because the field is. With candidate
        # fields (optimal control) C is [K, ndim, *shape] and the bound is the fastest candidate's.
        fields = problem.field if problem.choose else problem.field[None]
        C = np.empty((fields.shape[0], grid.ndim) + shape, dtype=dtype)
        for d, dx in enumerate(grid.spacing):
            np.divide(fields[..., d], dx, out=C[:, d], casting="unsafe")
        rate = float(np.abs(C).sum(axis=1, dtype=np.float64).max()) if C.size else 0.0
        if not problem.choose:
            C = C[0]
        dt_cfl = self.config.cfl / rate if rate > 0 else math.inf

        target = np.asarray(problem.target, dtype=dtype)
        neg_obstacle = None
        if mode == "brat" and problem.obstacle is not None:
            neg_obstacle = -np.asarray(problem.obstacle, dtype=dtype)
        if mode == "brat" and self.config.levels == "scaled":
            target = scaled_level(target)
            if neg_obstacle is not None:
                neg_obstacle = -scaled_level(-neg_obstacle)
        V = target.copy()
        if neg_obstacle is not None:
            np.maximum(V, neg_obstacle, out=V)

        engine = _NumbaEngine if s["backend"] == "numba" else _TorchEngine
        restrict = mode == "brt" or (mode == "brat" and bool(self.config.decrease_only))
        eng = engine(shape, g, grid.periodic, C, dtype, scheme.code, stages, restrict,
                     s["device"], self.config.threads, problem.choose)
        del C
        eng.set_value(V)
        eng.set_post(target if mode == "brat" else None, neg_obstacle)

        horizon = float(problem.horizon)
        outs = sorted(set(float(t) for t in problem.output_times))
        snapshots: dict[float, np.ndarray] = {}
        if outs and outs[0] == 0.0:
            snapshots[0.0] = V
        del V, target, neg_obstacle  # the engine holds what it needs
        pending = [t for t in outs if t > 0.0]
        tau, steps, stop_reason, last_rate = 0.0, 0, "horizon", None
        converge = self.config.converge
        while tau < horizon:
            stop = pending[0] if pending else horizon
            dt = stop - tau
            if dt_cfl < dt:
                dt = dt_cfl
                # don't leave a sliver: split the remainder evenly when it would be under a tenth of a step
                if (stop - tau) - dt < 0.1 * dt_cfl:
                    dt = 0.5 * (stop - tau)
                landed = False
            else:
                landed = True
            change = eng.step(dt, want_change=converge is not None)
            steps += 1
            tau = stop if landed else tau + dt
            if landed and pending:
                snapshots[pending.pop(0)] = eng.value()
            if progress is not None:
                progress(tau)
            if converge is not None:
                last_rate = change / dt
                if last_rate < converge:
                    stop_reason = "converged"
                    break
        value = eng.value()
        filled = []
        for t in pending:  # converged before these: the value no longer changes
            snapshots[t] = value.copy()
            filled.append(t)
        info = {
            "solver": "levelset",
            **({"choose": problem.choose, "choices": int(problem.field.shape[0])} if problem.choose else {}),
            "scheme": s["scheme"],
            "integrator": s["integrator"],
            "backend": s["backend"],
            "device": s["device"],
            "dtype": self.config.dtype,
            "threads": eng.threads,
            "cfl": self.config.cfl,
            **({"levels": self.config.levels} if mode == "brat" else {}),
            "dt": dt_cfl if math.isfinite(dt_cfl) else horizon,
            "wall_s": _time.perf_counter() - started,
        }
        if converge is not None:
            info["last_rate"] = last_rate
        if filled:
            info["snapshots_after_convergence"] = filled
        return Solution(value=value, time=tau, steps=steps, stop_reason=stop_reason,
                        snapshots=dict(sorted(snapshots.items())), info=info)


class _NumbaEngine:
    """Three padded arrays (the step's start u0 and two stage buffers), the field, nothing else full-size."""

    def __init__(self, shape, g, periodic, C, dtype, code, stages, restrict, device, threads, choose=None):
        from . import kernels

        self.k = kernels
        self.threads = kernels.set_threads(threads)
        self.shape, self.g, self.periodic, self.dtype = shape, g, periodic, dtype
        self.code, self.stages, self.restrict = code, stages, restrict
        self.pshape = tuple(n + 2 * g for n in shape)
        self.inner = boundary.interior(shape, g)
        self.bufs = [np.zeros(self.pshape, dtype=dtype) for _ in range(3)]
        pstrides = np.array([st // dtype.itemsize for st in self.bufs[0].strides], dtype=np.int64)
        if len(shape) > 1:
            lead = np.indices(shape[:-1]).reshape(len(shape) - 1, -1)
            self.rowoff = ((lead + g) * pstrides[:-1, None]).sum(axis=0).astype(np.int64) + g
        else:
            self.rowoff = np.array([g], dtype=np.int64)
        self.pstrides = pstrides
        self.choose = choose
        lead = C.shape[:2] if choose else C.shape[:1]
        self.C = np.ascontiguousarray(C.reshape(lead + (-1,)))
        self.K = constants(dtype)
        self.rowmax = np.zeros(self.rowoff.shape[0], dtype=dtype)
        self.nblocks = max(1, min(self.rowoff.shape[0], 8 * self.threads))
        self.target = self.neg_obstacle = None

    def set_value(self, V):
        boundary.pad_into(self.bufs[0], V, self.shape, self.g, self.periodic, np)

    def set_post(self, target, neg_obstacle):
        self.target, self.neg_obstacle = target, neg_obstacle

    def step(self, dt, want_change):
        t = self.dtype.type
        u0, x, y = self.bufs
        src = u0
        for i, (a, b) in enumerate(self.stages):
            if i:
                boundary.fill_ghosts(src, self.shape, self.g, self.periodic, np)
            dst = x if i % 2 == 0 else y
            if self.choose:
                self.k.stage_choice(src.reshape(-1), self.rowoff, self.pstrides, self.C, u0.reshape(-1),
                                    dst.reshape(-1), t(a), t(b), t(dt), self.code, self.restrict,
                                    self.choose == "min", self.rowmax, self.K, self.nblocks)
            else:
                self.k.stage(src.reshape(-1), self.rowoff, self.pstrides, self.C, u0.reshape(-1), dst.reshape(-1),
                             t(a), t(b), t(dt), self.code, self.restrict, self.rowmax, self.K, self.nblocks)
            src = dst
        out = src[self.inner]
        change = None
        if self.target is not None:
            np.minimum(out, self.target, out=out)
            if self.neg_obstacle is not None:
                np.maximum(out, self.neg_obstacle, out=out)
            if want_change:
                change = float(np.max(np.abs(out - u0[self.inner])))
        elif want_change:
            change = float(self.rowmax.max())
        boundary.fill_ghosts(src, self.shape, self.g, self.periodic, np)
        # the result becomes the next step's u0
        self.bufs = [src, u0, x if src is y else y]
        return change

    def value(self):
        return self.bufs[0][self.inner].copy()


class _TorchEngine:
    def __init__(self, shape, g, periodic, C, dtype, code, stages, restrict, device, threads, choose=None):
        import torch

        from . import torch_backend

        self.torch, self.tb = torch, torch_backend
        if device == "cpu" and threads is not None:
            torch.set_num_threads(threads)
        self.threads = torch.get_num_threads() if device == "cpu" else None
        self.dev = torch.device(device)
        self.tdtype = getattr(torch, str(dtype))
        self.shape, self.g, self.periodic, self.code = shape, g, periodic, code
        self.stages, self.restrict, self.choose = stages, restrict, choose
        self.C = torch.as_tensor(C, device=self.dev)
        self.P = torch.zeros(tuple(n + 2 * g for n in shape), dtype=self.tdtype, device=self.dev)
        self.V = None
        self.target = self.neg_obstacle = None

    def _t(self, a):
        return torch_as(self.torch, a, self.dev)

    def set_value(self, V):
        self.V = self._t(V).clone()

    def set_post(self, target, neg_obstacle):
        self.target = None if target is None else self._t(target)
        self.neg_obstacle = None if neg_obstacle is None else self._t(neg_obstacle)

    def step(self, dt, want_change):
        torch = self.torch
        with torch.no_grad():
            u0, u = self.V, self.V
            for a, b in self.stages:
                boundary.pad_into(self.P, u, self.shape, self.g, self.periodic, torch)
                if self.choose:
                    L = self.tb.rhs_choice(self.P, self.C, self.shape, self.g, self.code, self.choose == "min", torch)
                else:
                    L = self.tb.rhs(self.P, self.C, self.shape, self.g, self.code, torch)
                if self.restrict:
                    L.clamp_(max=0)
                L.mul_(dt).add_(u)
                if b != 1.0:
                    L.mul_(b)
                if a != 0.0:
                    L.add_(u0, alpha=a)
                u = L
            if self.target is not None:
                torch.minimum(u, self.target, out=u)
                if self.neg_obstacle is not None:
                    torch.maximum(u, self.neg_obstacle, out=u)
            change = float((u - u0).abs().max()) if want_change else None
            self.V = u
        return change

    def value(self):
        return self.V.cpu().numpy().copy()


def torch_as(torch, a, dev):
    return torch.as_tensor(np.ascontiguousarray(a), device=dev)
