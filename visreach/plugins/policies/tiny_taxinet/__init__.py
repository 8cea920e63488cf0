"""TinyTaxiNet, the TaxiNet case study's network: preprocessing, architecture, policy and training.

Registers the `tiny-taxinet` policy by import path, so that registration does not import torch.
Retrain the shipped weights with
`python -m visreach.plugins.policies.tiny_taxinet.train --out specs/models/tiny_taxinet.pt`.
"""

import importlib

from visreach.core.hookspecs import hookimpl
from visreach.core.registry import Deferred

# The preprocessing function is imported from `.preprocess` itself: a lazy name equal to its
# submodule's would be replaced by the submodule as soon as anything imports it.
_EXPORTS = {"TinyTaxiNet": ".network", "TinyTaxiNetConfig": ".policy", "TinyTaxiNetPolicy": ".policy"}


@hookimpl
def register_policies(register):
    register(Deferred("tiny-taxinet", f"{__name__}.policy:TinyTaxiNetPolicy"))


def __getattr__(name):  # the names below, imported on first use (they import torch)
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [*_EXPORTS, "register_policies"]
