"""Built-in policies. `torch-estimator` is registered here by import path, so that registering it
does not import torch (see `visreach.core.registry.Deferred`)."""

from visreach.core.hookspecs import hookimpl
from visreach.core.registry import Deferred


@hookimpl
def register_policies(register):
    register(Deferred("torch-estimator", "visreach.plugins.policies.estimator.torch_estimator:TorchEstimatorPolicy"))
