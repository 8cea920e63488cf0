"""What the sensor, policy and dynamics plugins hand back, checked where the closed loop reads it
(sampling and rollouts): a batch of the wrong length or shape is an error naming the plugin and the
method, not a reshape error deep inside visreach, or a field silently misaligned with its states."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .contracts import Action
from .errors import UserError


def _length(values) -> int | None:
    shape = getattr(values, "shape", None)
    if shape is not None:
        return int(shape[0]) if len(shape) else None
    try:
        return len(values)
    except TypeError:
        return None


def batch(values, b: int, who: str, what: str):
    """`values` as given, refused unless it holds one entry per state of the batch."""
    n = _length(values)
    if n is None:
        raise UserError(f"{who} gave {'None' if values is None else 'a ' + type(values).__name__}, not a batch "
                        f"of {what}, one per state")
    if n != b:
        raise UserError(f"{who} gave {n} {what} for a batch of {b} states; it must give one per state")
    return values


def controls(action, b: int, m: int, who: str) -> tuple[np.ndarray, Mapping[str, np.ndarray]]:
    """(controls [b, m] float64, diagnostics {name: [b]}) from a policy's act()."""
    if not isinstance(action, Action):
        raise UserError(f"{who} act() returned a {type(action).__name__}, not a visreach.core.contracts.Action")
    try:
        u = np.asarray(action.controls, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise UserError(f"{who} act() gave controls that are not numbers ({exc})") from None
    if u.shape == (b,) and m == 1:
        u = u[:, None]
    if u.shape != (b, m):
        raise UserError(f"{who} act() gave controls of shape {u.shape} for {b} states; expected ({b}, {m}), "
                        "one value per control and state")
    diagnostics = {}
    for name, values in dict(action.diagnostics or {}).items():
        try:
            d = np.asarray(values, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise UserError(f"{who} act() gave diagnostic {name!r} that is not numbers ({exc})") from None
        if d.shape != (b,):
            raise UserError(f"{who} act() gave diagnostic {name!r} with {d.size} values for {b} states")
        diagnostics[name] = d
    return u, diagnostics


def derivatives(values, b: int, n: int, who: str) -> np.ndarray:
    """f(x, u) [b, n] float64 from a dynamics' f()."""
    try:
        f = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise UserError(f"{who} f() gave derivatives that are not numbers ({exc})") from None
    if f.shape != (b, n):
        raise UserError(f"{who} f() gave derivatives of shape {f.shape} for {b} states; expected ({b}, {n})")
    return f


def levels(values, b: int, who: str) -> np.ndarray:
    """level [b] float64 from a set source's level(); a NaN would read as outside the set."""
    try:
        level = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise UserError(f"{who} level() gave values that are not numbers ({exc})") from None
    if level.shape != (b,):
        raise UserError(f"{who} level() gave values of shape {level.shape} for {b} states; expected ({b},)")
    if np.isnan(level).any():
        raise UserError(f"{who} level() gave NaN at {int(np.isnan(level).sum())} of {b} states; give a level "
                        "function (<= 0 inside the set, > 0 outside) everywhere")
    return level
