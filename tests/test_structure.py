"""The package's structure: import layering (design, "The house"), shipped data files, one name per class, no dead code.

Static checks parse the source with ``ast``; the runtime checks import the layers in a fresh interpreter.
"""

from __future__ import annotations

import ast
import fnmatch
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

import mobimanip

PACKAGE = Path(mobimanip.__file__).resolve().parent
REPO = PACKAGE.parent
SOURCES = sorted(PACKAGE.rglob("*.py"))

#: What each leaf or layer must not import (module-name prefixes).
FORBIDDEN = {
    "classical": ("mobimanip.sim", "mobimanip.envs", "mobimanip.policies", "mobimanip.training", "mobimanip.robot_io",
                  "mobimanip.cli", "pybullet", "pybullet_utils", "gymnasium", "pettingzoo", "stable_baselines3"),
    "sim": ("mobimanip.classical", "mobimanip.envs", "mobimanip.policies", "mobimanip.training", "mobimanip.robot_io",
            "mobimanip.cli", "gymnasium", "pettingzoo", "stable_baselines3"),
    "maps": ("mobimanip.sim", "mobimanip.classical", "mobimanip.envs", "mobimanip.policies", "mobimanip.training",
             "pybullet"),
    # policies -> robot_io -> envs: a backend knows a stage through gymnasium, and never the policies driving it
    "robot_io": ("mobimanip.policies", "mobimanip.training", "mobimanip.cli", "mobimanip.classical", "mobimanip.sim",
                 "pybullet"),
}

#: The leaves that everyone may import, and all they may import themselves besides the standard library.
LEAVES = {"robot_model": ("mobimanip.robot_model",), "geometry.py": ("numpy",)}


def _imports(path: Path) -> list[tuple[int, str]]:
    """``(line, module)`` of every import in a source file (also inside functions; relative ones resolved)."""
    package = ".".join(path.relative_to(REPO).with_suffix("").parts[:-1])
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parent, base] if base else parent)
            found.append((node.lineno, base))
            found += [(node.lineno, f"{base}.{alias.name}") for alias in node.names if base == "mobimanip"]
    return found


def _files(part: str) -> list[Path]:
    target = PACKAGE / part
    return [target] if target.suffix == ".py" else sorted(target.rglob("*.py"))


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_a_layer_imports_nothing_above_or_beside_it(layer: str) -> None:
    """classical/ and sim/ know nothing of each other; neither imports envs, policies or training."""
    bad = [f"{path.relative_to(REPO)}:{line} imports {module}" for path in _files(layer)
           for line, module in _imports(path)
           if any(module == prefix or module.startswith(prefix + ".") for prefix in FORBIDDEN[layer])]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("leaf", sorted(LEAVES))
def test_a_leaf_imports_only_the_standard_library(leaf: str) -> None:
    """robot_model/ and geometry.py import neither sim nor classical (nor anything but the stdlib and numpy)."""
    allowed, files = LEAVES[leaf], _files(leaf)
    assert files
    bad = [f"{path.relative_to(REPO)}:{line} imports {module}" for path in files
           for line, module in _imports(path)
           if module.split(".")[0] not in sys.stdlib_module_names
           and not any(module == prefix or module.startswith(prefix + ".") for prefix in allowed)]
    assert not bad, "\n".join(bad)


def test_pybullet_is_imported_by_sim_only() -> None:
    bad = [f"{path.relative_to(REPO)}:{line} imports {module}" for path in SOURCES
           if not path.is_relative_to(PACKAGE / "sim") for line, module in _imports(path)
           if module.split(".")[0] in ("pybullet", "pybullet_utils")]
    assert not bad, "\n".join(bad)


def _loaded_after_importing(layer: str) -> set[str]:
    """The modules a fresh interpreter holds after importing every module of ``layer``."""
    modules = [".".join(path.relative_to(REPO).with_suffix("").parts) for path in _files(layer)]
    modules = [m.removesuffix(".__init__") for m in modules if not m.endswith("__main__")]
    code = "import sys\n" + "".join(f"import {m}\n" for m in modules) + "print('\\n'.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO,
                         timeout=120)
    return set(out.stdout.split())


def test_importing_classical_loads_no_simulator() -> None:
    loaded = _loaded_after_importing("classical")
    assert "mobimanip.classical.kinematics" in loaded
    bad = sorted(m for m in loaded if m.split(".")[0] in ("pybullet", "pybullet_utils")
                 or m.startswith(("mobimanip.sim", "mobimanip.envs", "mobimanip.policies")))
    assert not bad, f"importing mobimanip.classical loaded {bad}"


def test_importing_sim_loads_no_algorithm() -> None:
    loaded = _loaded_after_importing("sim")
    assert "mobimanip.sim.robot" in loaded
    bad = sorted(m for m in loaded if m.startswith(("mobimanip.classical", "mobimanip.envs", "mobimanip.policies"))
                 or m.split(".")[0] == "pinocchio")
    assert not bad, f"importing mobimanip.sim loaded {bad}"


def _package_data() -> list[str]:
    """The ``package_data`` globs of ``setup.py`` for the ``mobimanip`` package."""
    tree = ast.parse((REPO / "setup.py").read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == "package_data":
            return list(ast.literal_eval(node.value)["mobimanip"])
    raise AssertionError("setup.py has no package_data")


def test_every_data_file_in_the_package_ships() -> None:
    """Each non-Python file under mobimanip/ (the URDF, scenarios, maps, ...) matches a ``package_data`` glob."""
    globs = _package_data()
    data = [path.relative_to(PACKAGE).as_posix() for path in PACKAGE.rglob("*")
            if path.is_file() and path.suffix not in (".py", ".pyc") and "__pycache__" not in path.parts]
    assert "robot_model/mobile_manipulator.urdf" in data
    unshipped = [name for name in data if not any(fnmatch.fnmatch(name, g) for g in globs)]
    assert not unshipped, f"not in setup.py package_data {globs}: {unshipped}"


def test_class_names_are_unique() -> None:
    """Two classes of one name (as the two ScanMatchingLocalizers were) make imports and docs ambiguous."""
    names = Counter(node.name for path in SOURCES for node in ast.parse(path.read_text(encoding="utf-8")).body
                    if isinstance(node, ast.ClassDef))
    assert not [name for name, count in names.items() if count > 1]


def test_no_public_class_function_or_method_is_unused() -> None:
    """Every public class, function and method of the package is used somewhere in the package or its tests."""
    files = SOURCES + sorted((REPO / "tests").rglob("*.py"))
    trees = {path: ast.parse(path.read_text(encoding="utf-8")) for path in files}
    used = {node.id if isinstance(node, ast.Name) else node.attr for tree in trees.values()
            for node in ast.walk(tree) if isinstance(node, (ast.Name, ast.Attribute))}
    unused = []
    for path in SOURCES:
        for node in trees[path].body:
            members = node.body if isinstance(node, ast.ClassDef) else []
            for item in [node, *members]:
                if (isinstance(item, (ast.ClassDef, ast.FunctionDef)) and not item.name.startswith("_")
                        and item.name not in used):
                    unused.append(f"{path.relative_to(REPO)}:{item.lineno} {item.name}")
    assert not unused, "unused: " + ", ".join(unused)
