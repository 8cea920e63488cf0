"""What a solver plugin returns is checked before anything reads it: a third-party solver that breaks
the contract is a plain error naming it, not a NaN read as 'safe' or a traceback far from the cause;
an exception raised inside one says whose it is."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import visreach.api as vr
from visreach.core.contracts import Solver
from visreach.core.errors import UserError
from visreach.core.loader import load_spec
from visreach.core.problem import Solution

from plugin_modules import registry_with

SPEC = Path(__file__).resolve().parents[2] / "specs" / "taxinet-ideal.yaml"
SMALL = ["analysis.solver.type=peer", "analysis.solver.config={}", "system.states.px.points=11",
         "system.states.py.points=5", "system.states.theta.points=11", "report.agreement.states=0"]


def _answer(how: str, problem):
    V, T = np.array(problem.target, dtype=np.float64), problem.horizon
    if how == "nan":
        V[0, 0, 0] = np.nan
    return {
        "target": lambda: Solution(V, T, 1, "horizon"),
        "nan": lambda: Solution(V, T, 1, "horizon"),
        "shape": lambda: Solution(V[:-1], T, 1, "horizon"),
        "int": lambda: Solution((V > 0).astype(np.int64), T, 1, "horizon"),
        "tuple": lambda: (V, T),
        "reason": lambda: Solution(V, T, 1, "done"),
        "time": lambda: Solution(V, 10 * T, 1, "horizon"),
        "snapshot": lambda: Solution(V, T, 1, "horizon", snapshots={T / 2: V[:2]}),
    }[how]()


def _spec(monkeypatch, how: str):
    class Peer(Solver):
        name = "peer"

        def solve(self, problem, progress=None):
            if how == "raise":
                raise ValueError("boom")
            return _answer(how, problem)

    return load_spec(SPEC, SMALL, registry=registry_with(monkeypatch, "visreach_test_peer_solver", solvers=Peer))


def test_a_solver_that_keeps_the_contract_is_read_as_it_answered(monkeypatch, tmp_path):
    spec = _spec(monkeypatch, "target")  # the failure set itself: the value is the target level function
    (result,) = vr.verify(spec, tmp_path / "run", report=False, log=lambda s: None)
    np.testing.assert_array_equal(result.failing, np.asarray(result.target) <= 0)


@pytest.mark.parametrize("how, words", [
    ("nan", "1 non-finite node(s)"),
    ("shape", "a value of shape (10, 5, 11), not the grid's (11, 5, 11)"),
    ("int", "dtype int64, not floating point"),
    ("tuple", "returned a tuple, not a Solution"),
    ("reason", "stop reason 'done'"),
    ("time", "reached t=80 in 1 steps, outside [0, horizon=8]"),
    ("snapshot", "the snapshot at t=4 of shape (2, 5, 11)"),
])
def test_a_solver_that_breaks_the_contract_is_named_with_what_it_broke(monkeypatch, tmp_path, how, words):
    spec = _spec(monkeypatch, how)
    with pytest.raises(UserError) as err:
        vr.verify(spec, tmp_path / "run", report=False, log=lambda s: None)
    assert str(err.value).startswith("solver 'peer' ") and words in str(err.value)


def test_an_exception_inside_a_solver_keeps_its_traceback_and_says_whose(monkeypatch, tmp_path):
    spec = _spec(monkeypatch, "raise")
    with pytest.raises(ValueError, match="boom") as err:
        vr.verify(spec, tmp_path / "run", report=False, log=lambda s: None)
    assert any("solver plugin 'peer'" in note for note in err.value.__notes__)
