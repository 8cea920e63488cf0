"""A sensor, policy or dynamics plugin that hands back a batch of the wrong length or shape is an
error naming the plugin and its method, in sampling and in rollouts alike, not a reshape error deep
inside visreach or a field misaligned with its states."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from pydantic import BaseModel

import visreach.api as vr
from visreach.core.contracts import Action, Policy, Sensor
from visreach.core.errors import UserError
from visreach.core.loader import load_spec
from visreach.core.simulate import ClosedLoop

from plugin_modules import registry_with

SPEC = Path(__file__).resolve().parents[2] / "specs" / "taxinet-ideal.yaml"
SMALL = ["system.states.px.points=11", "system.states.py.points=5", "system.states.theta.points=11",
         "report.agreement.states=0"]


class How(BaseModel):  # in the config, so that sampling workers (other processes) misbehave alike
    how: str = "ok"


class PeerSensor(Sensor):
    name = "peer-sensor"
    Config = How

    def observe(self, states):
        b = states.shape[0]
        return {"short": lambda: np.zeros((b - 1, 3)), "none": lambda: None}.get(self.config.how, lambda: states)()


class PeerPolicy(Policy):
    name = "peer-policy"
    Config = How

    def act(self, features, states):
        u = -0.5 * states[:, 2:3]
        return {"short": lambda: Action(u[:-1]), "wide": lambda: Action(np.zeros((len(u), 3))),
                "array": lambda: u, "words": lambda: Action(np.full(u.shape, "a")),
                "diagnostic": lambda: Action(u, {"confidence": np.ones(len(u) + 2)})}.get(self.config.how, lambda: Action(u))()


@pytest.fixture
def registry(monkeypatch):
    return registry_with(monkeypatch, "visreach_test_peer_plugins", sensors=PeerSensor, policies=PeerPolicy)


def _spec(registry, how: str, plugin: str):
    over = SMALL + ["policy.type=peer-policy", f"policy.config={{how: {how if plugin == 'policy' else 'ok'}}}"]
    if plugin == "sensor":
        over += ["sensor.type=peer-sensor", f"sensor.config={{how: {how}}}"]
    return load_spec(SPEC, over, registry=registry)


def test_plugins_that_keep_the_contract_run(registry, tmp_path):
    (result,) = vr.verify(_spec(registry, "ok", "sensor"), tmp_path / "run", report=False, log=lambda s: None)
    assert result.failing.any() and not result.failing.all()


@pytest.mark.parametrize("plugin, how, words", [
    ("sensor", "short", r"sensor 'peer-sensor' observe\(\) gave (\d+) observations for a batch of (\d+) states"),
    ("sensor", "none", r"sensor 'peer-sensor' observe\(\) gave None, not a batch of observations"),
    ("policy", "short", r"policy 'peer-policy' act\(\) gave controls of shape \((\d+), 1\) for (\d+) states"),
    ("policy", "wide", r"act\(\) gave controls of shape \(\d+, 3\) for \d+ states; expected \(\d+, 1\)"),
    ("policy", "array", r"act\(\) returned a ndarray, not a visreach.core.contracts.Action"),
    ("policy", "words", r"act\(\) gave controls that are not numbers"),
    ("policy", "diagnostic", r"act\(\) gave diagnostic 'confidence' with (\d+) values for (\d+) states"),
])
def test_a_plugin_that_breaks_its_contract_is_named_in_sampling_and_in_rollouts(registry, tmp_path, plugin, how,
                                                                               words):
    spec = _spec(registry, how, plugin)
    with pytest.raises(UserError) as sampled:
        vr.verify(spec, tmp_path / "run", report=False, log=lambda s: None)
    loop = ClosedLoop(spec.base)
    with pytest.raises(UserError) as rolled:
        loop.derivative(np.array([[1.0, 120.0, 5.0], [2.0, 130.0, 0.0]]))
    for err in (sampled, rolled):
        found = re.search(words, str(err.value))
        assert found, str(err.value)
        if found.groups():  # the counts told differ: the plugin's against the batch's
            assert found.group(1) != found.group(2)
