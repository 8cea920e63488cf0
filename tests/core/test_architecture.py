"""The packages' imports point one way (docs/architecture.md): cli -> report -> analysis -> core,
plugins -> core (and worlds), and the kernel imports none of the applications.

Every module's imports are read with `ast`, those inside functions included, so that a deferred
import cannot hide a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "visreach"

# package -> the visreach packages its modules must not import
APPLICATIONS = ("analysis", "report", "mitigation", "cli", "api")
FORBIDDEN = {
    "core": APPLICATIONS + ("worlds", "testing"),
    "worlds": APPLICATIONS + ("plugins", "testing"),
    "plugins": APPLICATIONS + ("testing",),
    "analysis": ("report", "mitigation", "cli", "api", "testing"),
    "report": ("mitigation", "cli", "api", "testing"),
    "mitigation": ("report", "cli", "api", "testing"),
}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """The absolute names of every module imported anywhere in the file."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            found.add(target)
            # `from visreach import analysis` imports the subpackage
            found.update(f"{target}.{a.name}" for a in node.names)
    return {n for n in found if n == "visreach" or n.startswith("visreach.")}


MODULES = sorted(PACKAGE.rglob("*.py"))


def top(name: str) -> str:
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_every_package_is_covered():
    packages = {top(module_name(p)) for p in MODULES} - {""}
    assert packages <= set(FORBIDDEN) | {"cli", "api", "testing", "__main__"}, "a new package needs its rules here"
    assert {"core", "analysis", "report", "cli", "plugins", "worlds", "testing"} <= packages
    assert len(MODULES) > 50


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_imports_point_one_way(package):
    bad = []
    for path in MODULES:
        name = module_name(path)
        if top(name) != package:
            continue
        for target in sorted(imports_of(path)):
            if top(target) in FORBIDDEN[package]:
                bad.append(f"{name} imports {target}")
    assert not bad, f"visreach.{package} must not import {', '.join(FORBIDDEN[package])}:\n" + "\n".join(bad)


def test_the_kernel_knows_no_plugin_module():
    """core reads only the list of built-in modules (visreach.plugins.BUILTINS) and imports them by name."""
    bad = [f"{module_name(p)} imports {t}" for p in MODULES if top(module_name(p)) == "core"
           for t in imports_of(p) if t.startswith("visreach.plugins.") and t != "visreach.plugins.BUILTINS"]
    assert not bad, "\n".join(bad)


def test_the_reader_finds_deferred_and_relative_imports(tmp_path):
    pkg = tmp_path / "visreach" / "core"
    pkg.mkdir(parents=True)
    (pkg / "x.py").write_text("from ..report import write\n\ndef f():\n    from .sets import union\n"
                              "    import visreach.cli.main\n")
    global ROOT
    saved, ROOT = ROOT, tmp_path
    try:
        assert imports_of(pkg / "x.py") >= {"visreach.report", "visreach.report.write", "visreach.core.sets",
                                             "visreach.cli.main"}
    finally:
        ROOT = saved


def test_the_example_plugin_package_needs_only_the_kernel():
    """A third-party plugin is written against visreach.core alone (the example shows it)."""
    src = ROOT / "examples" / "visreach-pendulum" / "src"
    bad = []
    for path in sorted(src.rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            bad += [f"{path.name} imports {n}" for n in names
                    if (n == "visreach" or n.startswith("visreach.")) and not n.startswith("visreach.core.")]
    assert not bad, "\n".join(bad)
