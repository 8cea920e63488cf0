"""Every hook is documented in docs/plugins.md and exercised here; the kit's API and checks are documented."""

import inspect
import re
import sys
import types
from pathlib import Path

import pytest

import kit_samples as S
import visreach.testing as kit
from visreach.core import hookspecs
from visreach.core.contracts import KINDS
from visreach.core.hookspecs import hookimpl
from visreach.core.registry import HOOKS, build_registry
from visreach.testing import CHECKS, check_registered

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "plugins.md"
EXAMPLE = ROOT / "examples" / "visreach-pendulum"

SPEC_HOOKS = sorted(n for n, f in vars(hookspecs).items() if callable(f) and hasattr(f, "visreach_spec"))
SAMPLE = {"dynamics": S.GoodDynamics, "sensors": S.GoodSensor, "policies": S.GoodPolicy, "solvers": S.TargetSolver,
          "set_sources": S.HalfPlane}


def test_the_hookspecs_are_the_registry_s_hooks():
    assert SPEC_HOOKS == sorted(HOOKS.values())
    assert set(HOOKS) == set(KINDS) == set(SAMPLE)


@pytest.mark.parametrize("hook", SPEC_HOOKS)
def test_every_hook_is_documented(hook):
    text = DOC.read_text()
    assert re.search(rf"^#+ .*`{hook}\(register\)`", text, re.M), f"docs/plugins.md has no heading for {hook}"


@pytest.mark.parametrize("kind", sorted(HOOKS))
def test_every_hook_registers_a_class_of_its_kind(kind, monkeypatch):
    hook = HOOKS[kind]
    module = types.ModuleType(f"visreach_hooktest_{kind}")

    def impl(register):
        register(SAMPLE[kind])

    impl.__name__ = hook
    setattr(module, hook, hookimpl(impl))
    monkeypatch.setitem(sys.modules, module.__name__, module)
    registry = build_registry(entry_points=False, builtins=(module.__name__,))
    (reg,) = list(registry)
    assert (reg.kind, reg.name, reg.cls) == (kind, SAMPLE[kind].name, SAMPLE[kind])


def test_every_hook_through_an_installed_entry_point(tmp_path, monkeypatch):
    """A distribution as pip installs it, with one module implementing every hook."""
    pkg = tmp_path / "vr_allhooks"
    pkg.mkdir()
    pkg.joinpath("__init__.py").write_text(
        "from visreach.core.hookspecs import hookimpl\n"
        "from kit_samples import GoodDynamics, GoodPolicy, GoodSensor, HalfPlane, TargetSolver\n"
        + "".join(f"@hookimpl\ndef {HOOKS[k]}(register):\n    register({SAMPLE[k].__name__})\n" for k in sorted(HOOKS))
    )
    dist = tmp_path / "vr_allhooks-1.0.dist-info"
    dist.mkdir()
    dist.joinpath("METADATA").write_text("Metadata-Version: 2.1\nName: vr-allhooks\nVersion: 1.0\n")
    dist.joinpath("entry_points.txt").write_text("[visreach]\nallhooks = vr_allhooks\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    for kind, cls in SAMPLE.items():
        check_registered(cls, entry_point="allhooks")
    monkeypatch.setenv("VISREACH_PLUGINS", "allhooks")
    registry = build_registry()
    ours = [r for r in registry if r.source == "vr-allhooks (entry point allhooks)"]
    assert sorted(r.kind for r in ours) == sorted(HOOKS) and all(r.version == "1.0" for r in ours)


@pytest.mark.parametrize("name", kit.__all__)
def test_every_kit_name_is_documented(name):
    assert re.search(rf"`{name}\b|\b{name}\(", DOC.read_text()), f"docs/plugins.md does not mention visreach.testing.{name}"


@pytest.mark.parametrize("check", sorted(CHECKS))
def test_every_check_is_documented(check):
    assert f"`{check}`" in DOC.read_text(), f"docs/plugins.md does not describe the {check!r} check"


def test_every_fixture_of_the_pytest_plugin_is_documented():
    from visreach.testing import pytest_plugin

    fixtures = [n for n, f in vars(pytest_plugin).items() if n.startswith("visreach_") and callable(f)]
    assert fixtures
    for name in fixtures:
        assert f"`{name}" in DOC.read_text()


def test_the_documented_example_files_exist():
    text = DOC.read_text()
    paths = set(re.findall(r"examples/visreach-pendulum/([\w./-]+\.(?:py|toml|yaml|md))", text))
    assert {"pyproject.toml", "specs/pendulum.yaml"} <= paths
    for rel in paths:
        assert (EXAMPLE / rel).is_file(), f"docs/plugins.md names examples/visreach-pendulum/{rel}, which is missing"


def test_the_example_declares_its_entry_point():
    import tomllib

    meta = tomllib.loads((EXAMPLE / "pyproject.toml").read_text())
    assert meta["project"]["entry-points"]["visreach"] == {"pendulum": "visreach_pendulum"}
    module = EXAMPLE / "src" / "visreach_pendulum" / "__init__.py"
    hooks = set(re.findall(r"^def (register_\w+)\(register\):", module.read_text(), re.M))
    assert hooks == {"register_dynamics", "register_sensors", "register_policies"}


def test_the_kit_signatures_match_the_docs():
    text = DOC.read_text()
    for fn in (kit.check_sensor, kit.check_policy, kit.check_dynamics, kit.check_solver, kit.check_set_source):
        params = [p for p in inspect.signature(fn).parameters if p not in ("cls",)]
        for p in params:
            assert p in text, f"docs/plugins.md does not explain {fn.__name__}'s parameter {p!r}"


def test_the_schema_keeps_every_plugin_s_nested_models():
    """Two plugins with different nested models of one name must not share a $defs entry in
    `visreach schema`, or editors would check one plugin's keys against the other's."""
    from visreach.core.schema import plugin_config_schema, spec_schema

    registry = build_registry(entry_points=False)
    defs = spec_schema(registry)["$defs"]
    clashes = []
    for reg in registry:
        _, own = plugin_config_schema(reg.kind, reg.name, reg.cls)
        clashes += [f"{reg.kind} {reg.name!r}: {name}" for name, d in own.items() if defs.get(name) != d]
    assert not clashes, "nested config models whose $defs entry in `visreach schema` is not their own: " + "; ".join(clashes)
    # Two built-ins have a nested model named PoseNames with different defaults; each keeps its own.
    poses = [d for name, d in defs.items() if name.endswith(".PoseNames")]
    assert len(poses) == 2 and poses[0] != poses[1]


def test_the_built_in_table_is_the_registry():
    """docs/plugins.md's table of built-ins lists exactly what the registry has without entry points."""
    from visreach.core.registry import SINGULAR

    text = DOC.read_text()
    table = text[text.index("| kind | built-in |"):].split("\n\n", 1)[0]
    listed = set(re.findall(r"^\| ([a-z ]+) \| `([\w-]+)` \|", table, re.M))
    registered = {(SINGULAR[r.kind], r.name) for r in build_registry(entry_points=False)}
    assert listed == registered, (f"missing from docs/plugins.md: {sorted(registered - listed)}; "
                                  f"listed but not registered: {sorted(listed - registered)}")
