"""Shared fixtures. Third-party plugins installed on the machine must not leak into the tests."""

import os
import signal
from pathlib import Path

os.environ["VISREACH_PLUGINS"] = ""  # only the built-ins, whatever is installed

# A suite started in the background by a non-interactive shell (`make test &`) inherits Ctrl-C
# ignored, and so does every command it starts: the Ctrl-C tests then failed, testing nothing of
# visreach. Python's own handler is put back; the commands the tests start get the default again.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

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
