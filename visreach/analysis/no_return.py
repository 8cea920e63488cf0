"""The point of no return of a failing rollout: the first step from which the state stays inside the
reference variant's tube, so that even the ideal controller (the true state) could no longer save it.

An explanation picks its frames among the steps before it (those where the policy departs most from
the reference controller): what the camera saw while the loop could still recover is what the
failure is made of; the frames after it show only the end (the aircraft already on the runway's
edge, say), where every controller fails.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class ReferenceTube:
    """Whether states lie in a variant's tube, by its value function interpolated at them."""

    def __init__(self, data, saver: str = "the true state"):
        self.grid, self.value, self.brat = data.grid, np.asarray(data.value), data.mode == "brat"
        self.name = data.name
        # what could no longer save the loop once inside: the true state for the reference variant; for
        # a difference mode's reference (another camera variant), that variant's own loop
        self.saver = saver

    def __call__(self, states: np.ndarray) -> np.ndarray:
        """states [T, n] in the grid's order -> [T] bool, inside the tube."""
        v = self.grid.interpolate(self.value, np.asarray(states, dtype=np.float64))
        return v > 0 if self.brat else v <= 0  # a brat tube: the states that do not reach the goal safely


@dataclass(frozen=True)
class Window:
    """The steps an explanation's frames are chosen from."""

    first: int  # first candidate step
    stop: int  # one past the last candidate step
    no_return: int | None  # the point of no return's step; None where it was not computed
    reference: str | None  # the variant whose tube decides it
    saver: str = "the true state"  # what could no longer save the loop from there (ReferenceTube.saver)

    def steps(self) -> range:
        return range(self.first, self.stop)

    def to_json(self, times: np.ndarray) -> dict:
        last = max(self.stop - 1, self.first)
        return {"from_s": float(times[self.first]), "to_s": float(times[last]),
                "no_return_s": None if self.no_return is None else float(times[self.no_return]),
                "reference": self.reference, "first_step": self.first, "last_step": last}

    def text(self, times: np.ndarray) -> str:
        j = self.to_json(times)
        span = f"frames chosen among t = {j['from_s']:.1f}-{j['to_s']:.1f} s"
        if self.no_return is None:
            return span + " (the whole failing rollout: no reference tube to find its point of no return in)"
        if self.no_return == 0:
            return span + f" (the start is already in the {self.reference} tube: no point of no return before it)"
        return (span + f", before the point of no return at t = {j['no_return_s']:.1f} s (from there the state "
                f"stays in the {self.reference} tube: {self.saver} would no longer save it)")


def no_return_step(inside: np.ndarray) -> int:
    """The first step from which every later state is inside; len(inside) when the last one is not."""
    inside = np.asarray(inside, bool)
    outside = np.flatnonzero(~inside)
    return 0 if len(outside) == 0 else int(outside[-1]) + 1


def window(states: np.ndarray, tube: ReferenceTube | None, frames: int, span: int | None = None) -> Window:
    """The steps of a failing rollout's states [T, n] before its point of no return (the last `span`
    of them where given); the whole rollout when `tube` is None. A start already inside the
    reference tube (no step outside it) keeps the first `frames` steps: there is nothing earlier."""
    t = len(states)
    if tube is None:
        return Window(0, t, None, None)
    stop = no_return_step(tube(states))
    saver = getattr(tube, "saver", "the true state")
    if stop == 0:
        return Window(0, min(t, max(frames, 1)), 0, tube.name, saver)
    first = 0 if span is None else max(0, stop - max(span, frames, 1))
    return Window(first, stop, min(stop, t - 1), tube.name, saver)
