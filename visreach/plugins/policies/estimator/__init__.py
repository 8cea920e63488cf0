"""Estimator policies: a network estimates named quantities from the observation, a spec-expression
law gives the controls.

- `policy.py`: `EstimatorPolicy`, the base that built-in architectures (`tiny-taxinet`) subclass;
- `torch_estimator.py`: the `torch-estimator` policy, a user's own network file;
- `models.py`: model files, their formats and loading them without running their code;
- `pt2.py`: inspecting an exported program before torch reads it;
- `preprocess.py`: the built-in preprocessing.

`torch-estimator` is registered by import path in `visreach.plugins.policies`, so that registering
it imports no torch.
"""

from .models import load_model, load_state_dict, resolve_path
from .policy import EstimatorConfig, EstimatorPolicy
from .torch_estimator import TorchEstimatorConfig, TorchEstimatorPolicy


__all__ = [
    "EstimatorConfig",
    "EstimatorPolicy",
    "TorchEstimatorConfig",
    "TorchEstimatorPolicy",
    "load_model",
    "load_state_dict",
    "resolve_path",
]
