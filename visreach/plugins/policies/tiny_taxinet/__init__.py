"""TinyTaxiNet, the TaxiNet case study's network: preprocessing, architecture, policy and training.

Registers the `tiny-taxinet` policy. Retrain the shipped weights with
`python -m visreach.plugins.policies.tiny_taxinet.train --out specs/models/tiny_taxinet.pt`.
"""

from visreach.core.hookspecs import hookimpl

from .network import TinyTaxiNet
from .policy import TinyTaxiNetConfig, TinyTaxiNetPolicy
from .preprocess import preprocess


@hookimpl
def register_policies(register):
    register(TinyTaxiNetPolicy)


__all__ = ["TinyTaxiNet", "TinyTaxiNetConfig", "TinyTaxiNetPolicy", "preprocess", "register_policies"]
