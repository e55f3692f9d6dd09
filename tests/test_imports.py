"""The package's modules import each other without a cycle and never upward through its layers, deferred
(in-function) imports included."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"


def _modules() -> dict[str, Path]:
    out = {}
    for file in (SRC / "ula").rglob("*.py"):
        parts = file.relative_to(SRC).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = file
    return out


def _imports(file: Path, modules: dict[str, Path]) -> set[str]:
    """ula modules ``file`` imports, at any depth, except under ``if TYPE_CHECKING:`` (never run)."""
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            return
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            submodules = {f"{node.module}.{a.name}" for a in node.names} & modules.keys()
            found.update(submodules)
            if len(submodules) < len(node.names):  # a name from the module itself
                found.add(node.module)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(ast.parse(file.read_text()))
    return found & modules.keys()


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph``, or None (depth-first search)."""
    done: set[str] = set()

    def search(module: str, path: list[str]) -> list[str] | None:
        for dep in sorted(graph[module]):
            if dep in path:
                return path[path.index(dep):] + [dep]
            if dep not in done and (cycle := search(dep, [*path, dep])):
                return cycle
        done.add(module)
        return None

    for module in sorted(graph):
        if module not in done and (cycle := search(module, [module])):
            return cycle
    return None


def test_no_import_cycle():
    modules = _modules()
    graph = {name: _imports(file, modules) - {name} for name, file in modules.items()}
    assert "ula.pipeline" in graph and "ula.latent" in graph["ula.pipeline"]  # the graph is read at all
    assert _cycle(graph) is None, " -> ".join(_cycle(graph))


def test_the_search_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


LAYERS = (
    ("ula", "ula.errors", "ula.settings", "ula.files", "ula.seeds", "ula.provenance", "ula.processes",
     "ula.arguments", "ula.sac_files", "ula.reward"),
    ("ula.envs",),
    ("ula.data", "ula.latent", "ula.checkpoint", "ula.onnx_decoder", "ula.decoders", "ula.demos",
     "ula.lerobot_dataset", "ula.human", "ula.pretrain"),
    ("ula.evaluate", "ula.usability", "ula.teleop"),
    ("ula.study",),
    ("ula.person",),
    ("ula.config", "ula.pipeline", "ula.experiments"),
    ("ula.cli",),
)
"""The package's layers, lowest first: a module may import its own layer's modules and lower ones, never a higher
layer's (an environment never reaches for teleoperation, teleoperation never for the study)."""


def _layer(module: str) -> int:
    top = ".".join(module.split(".")[:2])
    return next(i for i, layer in enumerate(LAYERS) if top in layer)


def _upward(graph: dict[str, set[str]]) -> list[str]:
    return sorted(f"{a} -> {b}" for a, deps in graph.items() for b in deps if _layer(b) > _layer(a))


def test_no_import_runs_upward():
    modules = _modules()
    unplaced = sorted(m for m in modules if not any(".".join(m.split(".")[:2]) in layer for layer in LAYERS))
    assert not unplaced, f"modules in no layer: {unplaced}"
    graph = {name: _imports(file, modules) - {name} for name, file in modules.items()}
    assert _upward(graph) == []


def test_an_upward_import_is_found():
    assert _upward({"ula.teleop.session": {"ula.study.design"}, "ula.study.design": {"ula.envs"}}) == [
        "ula.teleop.session -> ula.study.design"]
