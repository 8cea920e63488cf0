"""Writing the report's files: each one whole or not at all (core.files.atomic_write: a full disk is a
user error naming the file), and JSON that holds only plain values."""

from __future__ import annotations

import numpy as np

from ..core.files import atomic_write  # noqa: F401 (the report's one way to write a file)


def plain(x):
    """`x` with numpy values made Python ones and non-finite floats made None (JSON has no NaN)."""
    if isinstance(x, dict):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return plain(x.tolist())
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    return x
