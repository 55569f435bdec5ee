"""The package's import graph: no cycles between modules, and no project import hidden in a
function body (the way cycles get dodged). Lazy imports of heavy optional packages
(matplotlib, torch, tensorboardX, ...) are allowed; of `neonav_jax` modules they are not."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "neonav_jax"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _targets(node: ast.ImportFrom | ast.Import, here: str) -> list[str]:
    """The project modules an import statement loads."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        assert not node.level, f"{here}: use absolute imports (STYLE.md)"
        base = node.module or ""
        names = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
    return [n for n in names if n in MODULES]


def _graph() -> tuple[dict[str, set[str]], list[str]]:
    """Module-level import edges, and the project imports found inside functions."""
    edges, hidden = {m: set() for m in MODULES}, []
    for mod, path in MODULES.items():
        tree = ast.parse(path.read_text())
        for node in tree.body:
            if isinstance(node, ast.Import | ast.ImportFrom):
                edges[mod].update(t for t in _targets(node, mod) if t != mod)
        for fn in ast.walk(tree):
            if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                for node in ast.walk(fn):
                    if isinstance(node, ast.Import | ast.ImportFrom) and _targets(node, mod):
                        hidden.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    return edges, hidden


def _cycle(edges: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(edges[m]):
            if state.get(n) == 1:
                return stack[stack.index(n) :] + [n]
            if n not in state and (found := visit(n)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(edges):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_the_graph_sees_the_known_edges():
    edges, _ = _graph()
    assert "neonav_jax.train.loop" in edges["neonav_jax.train.imitation"]
    assert "neonav_jax.train.evaluation" in edges["neonav_jax.train.workdir_eval"]


def test_no_import_cycle_between_modules():
    edges, _ = _graph()
    assert _cycle(edges) is None, " -> ".join(_cycle(edges))


def test_cycle_detection_finds_a_planted_cycle():
    edges, _ = _graph()
    edges = {k: set(v) for k, v in edges.items()}
    edges["neonav_jax.train.evaluation"].add("neonav_jax.train.loop")
    edges["neonav_jax.train.loop"].add("neonav_jax.train.evaluation")
    assert _cycle(edges) is not None


def test_no_project_import_inside_a_function():
    _, hidden = _graph()
    assert not hidden, "move these imports to the module top: " + ", ".join(hidden)
