"""pytest fixtures for plugin authors. Enable them in your tests' conftest.py:

    pytest_plugins = ["visreach.testing.pytest_plugin"]

- `visreach_registry(*entry_points)`: a fresh plugin registry with only the built-ins and the
  named entry points loaded (VISREACH_PLUGINS set for the test's duration);
- `visreach_system`: `make_system`, to build the System your plugin is checked against;
- `visreach_cli(*args, plugins=...)`: run the `visreach` command in a subprocess with only the
  named entry points enabled; returns the CompletedProcess (returncode, stdout, stderr).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from visreach.core import registry as _registry

from .conformance import make_system


@pytest.fixture
def visreach_registry(monkeypatch):
    def build(*entry_points: str):
        monkeypatch.setenv("VISREACH_PLUGINS", ",".join(entry_points))
        _registry.get_registry.cache_clear()
        return _registry.build_registry()

    yield build
    _registry.get_registry.cache_clear()


@pytest.fixture
def visreach_system():
    return make_system


@pytest.fixture
def visreach_cli():
    def run(*args: str, plugins: str | None = None, cwd=None, timeout: float = 900):
        exe = Path(sys.executable).with_name("visreach")
        cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "visreach.cli.main"]
        env = dict(os.environ)
        if plugins is not None:
            env["VISREACH_PLUGINS"] = plugins
        return subprocess.run(cmd + [str(a) for a in args], env=env, capture_output=True, text=True, cwd=cwd,
                              timeout=timeout)

    return run
