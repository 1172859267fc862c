"""The layers import only what README "Layout and architecture" allows them (read from the source)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[2] / "wfs_ros"

#: layer -> module prefixes it must not import (wfs_ros subpackages and third-party packages)
FORBIDDEN: dict[str, tuple[str, ...]] = {
    "wfs_ros.conventions": ("wfs_ros.",),
    "wfs_ros.rotations": ("wfs_ros.",),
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
    "wfs_ros.bags": (
        "wfs_ros.core",
        "wfs_ros.lp",
        "wfs_ros.models",
        "wfs_ros.ros",
        "wfs_ros.sinks",
        "wfs_ros.apps",
        "wfs_ros.study",
        "wfs_ros.atlas",
        "rclpy",
        "rerun",
        "ray",
    ),
    "wfs_ros.pose": (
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
        "wfs_msgs",
    ),
    "wfs_ros.study": ("wfs_ros.ros", "wfs_ros.apps", "wfs_ros.atlas", "rclpy", "ray"),
    "wfs_ros.atlas": ("wfs_ros.ros", "wfs_ros.study", "wfs_ros.apps", "rclpy"),
}

#: import circles between modules that are known and waiting for a change in a file of the lead's:
#: ros.loop annotates ``spin``'s node argument with ros.node.WFSNode (an import under TYPE_CHECKING)
#: while ros.node imports ros.loop.  A circle that disappears must be removed from here too.
KNOWN_CIRCLES: set[frozenset[str]] = set()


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


def _module_graph(sources: dict[str, tuple[str, bool]]) -> dict[str, set[str]]:
    """module -> the modules of ``sources`` it imports (anywhere in its text: at the top, in
    functions, under TYPE_CHECKING); ``from pkg import sub`` counts as an import of ``pkg.sub``.
    ``sources``: module -> (its text, whether it is a package's __init__)."""
    graph: dict[str, set[str]] = {}
    for module, (source, is_package) in sources.items():
        package = module if is_package else module.rsplit(".", 1)[0]
        out: set[str] = set()
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.Import):
                out.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    prefix = ".".join(base[: len(base) - (node.level - 1)])
                    target = f"{prefix}.{node.module}" if node.module else prefix
                else:
                    target = node.module or ""
                out.update(f"{target}.{a.name}" if f"{target}.{a.name}" in sources else target for a in node.names)
        graph[module] = {m for m in out if m in sources and m != module}
    return graph


def _circles(graph: dict[str, set[str]]) -> set[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: set[frozenset[str]] = set()

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.add(frozenset(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circles():
    """No two modules of the package import each other, directly or through others (a lazy import in a
    function or one under TYPE_CHECKING counts: it is a dependency all the same)."""
    sources = {_module_name(p): (p.read_text(), p.name == "__init__.py") for p in PKG.rglob("*.py")}
    found = _circles(_module_graph(sources))
    assert found - KNOWN_CIRCLES == set(), f"import circles: {sorted(sorted(c) for c in found - KNOWN_CIRCLES)}"
    assert KNOWN_CIRCLES - found == set(), f"gone, remove from KNOWN_CIRCLES: {KNOWN_CIRCLES - found}"


def test_the_check_sees_import_circles():
    """Positive control: a lazy import back (a -> b -> c -> a) and one under TYPE_CHECKING (d <-> e)
    are circles; a package importing its submodule that imports a sibling is not."""
    sources = {
        "p": ("from . import a\n", True),
        "p.a": ("from .b import f\n", False),
        "p.b": ("def f():\n    from . import c\n", False),
        "p.c": ("import p.a\n", False),
        "p.d": ("from .e import E\n", False),
        "p.e": ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .d import D\n", False),
        "p.f": ("from .a import x\n", False),
    }
    assert _circles(_module_graph(sources)) == {frozenset({"p.a", "p.b", "p.c"}), frozenset({"p.d", "p.e"})}
