"""The package's layers, pinned by reading every module's imports with ``ast`` (function-level imports included).

- kinematics, rod geometry and navigation are numpy (plus the standard library and the package's errors/config);
  navigation never reaches MuJoCo, dm_control, the model, physics, sensing or the suite;
- the model builder never imports navigation;
- backends (the rig's layer) never import navigation or the suite;
- only ``mjsoft/cli/`` composes: no library module imports the CLI or argparse.
"""

from __future__ import annotations

import ast
import pathlib
import sys

import pytest

PKG = pathlib.Path(__file__).resolve().parents[1] / "mjsoft"
STDLIB = set(sys.stdlib_module_names)


def _module_name(path: pathlib.Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: pathlib.Path) -> set[str]:
    """Absolute names of every module ``path`` imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    here = _module_name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1] + ([base] if base else []))
            out.add(base)
            out.update(f"{base}.{alias.name}" for alias in node.names)  # `from mjsoft import physics`
    return out


MODULES = {_module_name(p): _imports(p) for p in sorted(PKG.rglob("*.py"))}


def _modules(prefix: str) -> list[str]:
    return [m for m in MODULES if m == prefix or m.startswith(prefix + ".")]


def _hits(module: str, banned: tuple[str, ...]) -> list[str]:
    return sorted(i for i in MODULES[module] if any(i == b or i.startswith(b + ".") for b in banned))


def _outside_allowed(module: str, allowed: tuple[str, ...]) -> list[str]:
    bad = []
    for name in MODULES[module]:
        top = name.split(".")[0]
        if top in STDLIB or top == "__future__":
            continue
        if name == "mjsoft" or any(name == a or name.startswith(a + ".") for a in allowed):
            continue  # bare "mjsoft" comes with `from mjsoft import x`; x itself is checked
        bad.append(name)
    return sorted(bad)


def test_the_package_is_read():
    for name in ("mjsoft.kinematics", "mjsoft.navigation.policy", "mjsoft.model", "mjsoft.backends.base",
                 "mjsoft.cli.main"):
        assert name in MODULES, name


MATH_ALLOWED = ("numpy", "mjsoft.errors", "mjsoft.config")


@pytest.mark.parametrize("module", ["mjsoft.kinematics", "mjsoft.rod"])
def test_kinematics_is_numpy_only(module):
    if module not in MODULES:
        pytest.skip(f"{module} is not part of the package")
    assert _outside_allowed(module, MATH_ALLOWED + ("mjsoft.kinematics",)) == []


@pytest.mark.parametrize("module", _modules("mjsoft.navigation"))
def test_navigation_is_numpy_only(module):
    allowed = MATH_ALLOWED + ("mjsoft.kinematics", "mjsoft.navigation")
    assert _outside_allowed(module, allowed) == []


@pytest.mark.parametrize("module", _modules("mjsoft.navigation"))
def test_navigation_never_reaches_the_simulator(module):
    banned = ("mujoco", "dm_control", "mjsoft.model", "mjsoft.physics", "mjsoft.plants", "mjsoft.sensing",
              "mjsoft.suite", "mjsoft.episode", "mjsoft.backends", "mjsoft.cli")
    assert _hits(module, banned) == []


def test_the_model_never_imports_navigation():
    assert _hits("mjsoft.model", ("mjsoft.navigation",)) == []


def test_task_files_are_read_without_the_simulator():
    """Task files are data: reading one needs neither MuJoCo nor dm_control (a fresh interpreter)."""
    import subprocess
    import sys
    code = ("import sys, mjsoft.tasks as t; t.load_task('plane'); "
            "print(sorted(m for m in ('mujoco', 'dm_control', 'mjsoft.plants') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_one_list_of_plants():
    from mjsoft import plants, tasks
    assert tuple(plants.PLANTS) == tasks.PLANTS


@pytest.mark.parametrize("module", _modules("mjsoft.backends"))
def test_backends_never_import_navigation_or_the_suite(module):
    banned = ("mjsoft.navigation", "mjsoft.suite", "mjsoft.episode", "mjsoft.cli")
    assert _hits(module, banned) == []


@pytest.mark.parametrize("module", [m for m in MODULES if not m.startswith("mjsoft.cli")
                                    and m not in ("mjsoft.__main__",)])
def test_only_the_cli_composes(module):
    assert _hits(module, ("mjsoft.cli", "argparse")) == []


def test_the_rules_catch_a_violation(tmp_path):
    """The reader itself: a planted navigation module importing mujoco is seen, relative imports resolved."""
    nav = tmp_path / "mjsoft" / "navigation"
    nav.mkdir(parents=True)
    (nav / "__init__.py").write_text("")
    bad = nav / "bad.py"
    bad.write_text("import numpy as np\n\ndef f():\n    import mujoco\n    from ..physics import SoftArmPhysics\n")
    global PKG
    saved, PKG = PKG, tmp_path / "mjsoft"
    try:
        names = _imports(bad)
    finally:
        PKG = saved
    assert {"numpy", "mujoco", "mjsoft.physics", "mjsoft.physics.SoftArmPhysics"} <= names
