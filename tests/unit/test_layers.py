"""The layers import only what README "Layout and architecture" allows them (read from the source)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[2] / "wfs_ros"

#: layer -> module prefixes it must not import (wfs_ros subpackages and third-party packages)
FORBIDDEN: dict[str, tuple[str, ...]] = {
    "wfs_ros.conventions": ("wfs_ros.",),
    "wfs_ros.capacity": ("wfs_ros.core", "wfs_ros.models", "wfs_ros.ros", "rclpy", "wfs_msgs"),
    "wfs_ros.lp": ("wfs_ros.core", "wfs_ros.models", "wfs_ros.ros", "wfs_ros.sinks", "wfs_ros.apps"),
    "wfs_ros.models": (
        "wfs_ros.core",
        "wfs_ros.lp",
        "wfs_ros.ros",
        "wfs_ros.sinks",
        "wfs_ros.apps",
        "wfs_ros.study",
        "wfs_ros.atlas",
        "rclpy",
        "rerun",
        "ray",
    ),
    "wfs_ros.core": (
        "wfs_ros.models",
        "wfs_ros.ros",
        "wfs_ros.sinks",
        "wfs_ros.apps",
        "wfs_ros.study",
        "wfs_ros.atlas",
        "rclpy",
        "rerun",
        "ray",
        "mujoco",
        "opensim",
        "wfs_msgs",
    ),
    "wfs_ros.sinks": (
        "wfs_ros.core",
        "wfs_ros.lp",
        "wfs_ros.models",
        "wfs_ros.ros",
        "wfs_ros.apps",
        "wfs_ros.study",
        "wfs_ros.atlas",
        "rclpy",
        "ray",
    ),
    "wfs_ros.ros": ("wfs_ros.apps", "wfs_ros.study", "wfs_ros.atlas", "ray"),
    "wfs_ros.study": ("wfs_ros.ros", "wfs_ros.apps", "wfs_ros.atlas", "rclpy", "ray"),
    "wfs_ros.atlas": ("wfs_ros.ros", "wfs_ros.study", "rclpy"),
}


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(source: str, module: str, is_package: bool = False) -> set[str]:
    """Absolute names of every module ``source`` (the text of ``module``) imports."""
    package = module if is_package else module.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                prefix = ".".join(base[: len(base) - (node.level - 1)])
                out.update([f"{prefix}.{node.module}"] if node.module else [f"{prefix}.{a.name}" for a in node.names])
            else:
                out.add(node.module or "")
    return out


def _forbidden(module: str, names: set[str]) -> list[str]:
    layer = _layer(module)
    assert layer is not None
    return sorted(n for n in names for f in FORBIDDEN[layer] if n == f.rstrip(".") or n.startswith(f.rstrip(".") + "."))


def _layer(mod: str) -> str | None:
    for layer in FORBIDDEN:
        if mod == layer or mod.startswith(layer + "."):
            return layer
    return None


MODULES = sorted(p for p in PKG.rglob("*.py") if _layer(_module_name(p)) is not None)


def test_every_layer_has_modules():
    assert {_layer(_module_name(p)) for p in MODULES} == set(FORBIDDEN)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _module_name(p))
def test_imports_follow_the_layers(path):
    module = _module_name(path)
    bad = _forbidden(module, _imports(path.read_text(), module, path.name == "__init__.py"))
    assert not bad, f"{module} ({_layer(module)}) imports {bad}"


def test_the_check_sees_forbidden_imports():
    """Positive control: a core module importing rclpy and the models is caught; conventions is fine."""
    names = _imports(
        "import rclpy\nfrom ..models import load_model\nfrom .. import conventions\n", "wfs_ros.core.probe"
    )
    assert _forbidden("wfs_ros.core.probe", names) == ["rclpy", "wfs_ros.models"]


SURROGATE = sorted((PKG / "models" / "surrogate").glob("*.py"))


def _private_reads(source: str) -> list[str]:
    """``obj._name`` attribute accesses in ``source`` on anything but ``self`` / ``cls`` (dunders allowed)."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Attribute) or not node.attr.startswith("_"):
            continue
        if node.attr.startswith("__") and node.attr.endswith("__"):
            continue
        if isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
            continue
        out.append((node.lineno, f"line {node.lineno}: {ast.unparse(node)}"))
    return [text for _, text in sorted(out)]


def test_surrogate_package_exists():
    assert {p.name for p in SURROGATE} >= {"sampling.py", "build.py", "model.py"}


@pytest.mark.parametrize("path", SURROGATE, ids=lambda p: p.name)
def test_surrogate_reads_no_private_attributes(path):
    """The surrogate samples the OpenSim backend through its public methods only."""
    bad = _private_reads(path.read_text())
    assert not bad, f"{path.name} reads private attributes of other objects: {bad}"


def test_the_check_sees_private_reads():
    """Positive control: a model's private state is caught, own attributes and dunders are not."""
    src = "m._state.x\nself._a = cls._b\nf(m)._paths[0]\nx.__class__\n"
    assert _private_reads(src) == ["line 1: m._state", "line 3: f(m)._paths"]
