"""Plugin registration: built-ins, an installed entry-point plugin, duplicates, disabling, breakage."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from visreach.core.errors import UserError
from visreach.core.registry import build_registry

PLUGIN = '''
import numpy as np
from visreach.core.contracts import Sensor
from visreach.core.hookspecs import hookimpl

class DemoSensor(Sensor):
    """Sees twice the state."""
    name = "{name}"
    def observe(self, states):
        return 2 * np.asarray(states)

@hookimpl
def register_sensors(register):
    register(DemoSensor)
'''


def install_plugin(root: Path, package: str, entry: str, name: str, version: str = "0.3", body: str | None = None) -> Path:
    """A distribution as pip leaves it: the package and its dist-info with a `visreach` entry point."""
    (root / package).mkdir(parents=True)
    (root / package / "__init__.py").write_text(body if body is not None else PLUGIN.format(name=name))
    dist = root / f"{package}-{version}.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {package.replace('_', '-')}\nVersion: {version}\n")
    (dist / "entry_points.txt").write_text(f"[visreach]\n{entry} = {package}\n")
    return root


@pytest.fixture
def site(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delenv("VISREACH_PLUGINS", raising=False)
    return tmp_path


def test_builtins_are_registered_through_the_hooks():
    registry = build_registry(entry_points=False)
    names = {(r.kind, r.name) for r in registry}
    assert {("dynamics", "casadi"), ("sensors", "state"), ("policies", "state-feedback"), ("solvers", "levelset")} <= names
    assert all(r.source == "visreach (built-in)" for r in registry)


def test_entry_point_plugin_is_found_with_its_package_and_version(site):
    install_plugin(site, "vr_demo", "demo", "demo-sensor", "0.3")
    reg = build_registry().get("sensors", "demo-sensor")
    assert reg.source == "vr-demo (entry point demo)" and reg.version == "0.3"
    assert reg.cls.__module__ == "vr_demo"


def test_the_test_guard_keeps_installed_plugins_out(site, monkeypatch):
    install_plugin(site, "vr_demo2", "demo2", "demo2-sensor")
    monkeypatch.setenv("VISREACH_PLUGINS", "")
    assert "demo2-sensor" not in build_registry().names("sensors")
    monkeypatch.setenv("VISREACH_PLUGINS", "demo2")
    assert "demo2-sensor" in build_registry().names("sensors")


def test_a_plugin_can_be_disabled(site, monkeypatch):
    install_plugin(site, "vr_demo3", "demo3", "demo3-sensor")
    monkeypatch.setenv("VISREACH_DISABLE_PLUGINS", "demo3")
    assert "demo3-sensor" not in build_registry().names("sensors")


def test_duplicate_names_are_an_error_naming_both(site):
    install_plugin(site, "vr_dup", "dup", "state")
    with pytest.raises(UserError) as info:
        build_registry()
    text = str(info.value)
    assert "visreach.plugins.sensors.state.StateSensor" in text and "vr_dup.DemoSensor" in text
    assert "vr-dup" in text


def test_a_broken_plugin_is_named_and_the_rest_keep_working(site):
    install_plugin(site, "vr_broken", "broken", "x", body="import not_a_module_anywhere\n")
    install_plugin(site, "vr_badreg", "badreg", "x", body=textwrap.dedent('''
        from visreach.core.hookspecs import hookimpl
        @hookimpl
        def register_policies(register):
            register(object)
    '''))
    registry = build_registry()
    assert "state" in registry.names("sensors")
    joined = "\n".join(registry.broken)
    assert "vr-broken" in joined and "not_a_module_anywhere" in joined
    assert "vr-badreg" in joined and "Policy" in joined


def test_unknown_name_lists_the_registered_ones():
    with pytest.raises(UserError, match=r"registered: .*\bstate\b"):
        build_registry(entry_points=False).get("sensors", "nope")


def test_cli_lists_third_party_plugins(site):
    install_plugin(site, "vr_cli", "clidemo", "cli-sensor", "1.2")
    env = dict(os.environ, PYTHONPATH=str(site))
    env.pop("VISREACH_PLUGINS", None)
    out = subprocess.run([sys.executable, "-m", "visreach.cli.main", "plugins", "--json"], env=env,
                         capture_output=True, text=True, check=True).stdout
    rows = {(r["kind"], r["name"]): r for r in json.loads(out)["plugins"]}
    assert rows[("sensor", "cli-sensor")]["version"] == "1.2"
    assert "vr-cli" in rows[("sensor", "cli-sensor")]["source"]
    assert rows[("solver", "levelset")]["source"] == "visreach (built-in)"


def test_deferred_plugins_load_the_class_they_name():
    """Every built-in registered by import path imports to a plugin class of that kind and name."""
    from visreach.core.registry import Deferred

    registry = build_registry(entry_points=False)
    deferred = [r for r in registry if isinstance(r.target, Deferred)]
    assert {r.name for r in deferred} >= {"torch-estimator", "tiny-taxinet", "waypoint-nav", "expert-waypoint"}
    for r in deferred:
        assert r.cls.name == r.name and r.qualname == f"{r.cls.__module__}.{r.cls.__qualname__}"


def test_a_deferred_plugin_whose_package_is_missing_is_a_user_error(tmp_path, monkeypatch):
    from visreach.core.registry import Deferred, Registry

    registry = Registry()
    registry.add("sensors", Deferred("ghost", "visreach_no_such_package.sensor:Ghost"), "test", "0")
    with pytest.raises(UserError, match="needs the Python package 'visreach_no_such_package'"):
        registry.get("sensors", "ghost").cls


def test_an_unknown_visreach_plugins_entry_is_named(monkeypatch):
    monkeypatch.setenv("VISREACH_PLUGINS", "visreach-demo-typo")
    registry = build_registry()
    assert any("VISREACH_PLUGINS names 'visreach-demo-typo'" in b for b in registry.broken)
    with pytest.raises(UserError, match="visreach-demo-typo"):
        registry.get("sensors", "demo")
