"""Shared fixtures. Third-party plugins installed on the machine must not leak into the tests."""

import os
from pathlib import Path

os.environ["VISREACH_PLUGINS"] = ""  # only the built-ins, whatever is installed

import pytest

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "specs"


@pytest.fixture
def specs_dir() -> Path:
    return SPECS


def write_spec(tmp_path: Path, text: str, name: str = "spec.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path
