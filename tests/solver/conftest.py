"""Fixtures of the levelset solver's tests (the helpers are in solver_helpers.py)."""

import pytest
from solver_helpers import run


@pytest.fixture
def solve():
    return run
