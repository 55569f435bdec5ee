"""The import graph of neonav_jax/ and experiments/, read with `ast` (nothing is imported, so
no jax): no cycle between modules, and in neonav_jax no project import hidden in a function
body (the way cycles get dodged; lazy imports of heavy optional packages such as matplotlib or
torch are fine). Every import statement counts for the cycles, a function's too: experiments/
imports lazily so that a command's --help stays fast, and a lazy import that closes a circle
is still a circle.

An edge ``a -> b`` means that importing `a` runs `b`: the module an import names, the
submodules that ``from package import name`` loads, and the packages around them whose
``__init__`` runs first. The packages around `a` itself are running already when `a` runs, so
they count only when `a` reads a name from one (``from package import name``, name not a
submodule). Relative imports resolve against `a`'s package."""

from __future__ import annotations

import ast
import collections
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("neonav_jax", "experiments")


def modules(root: Path, packages=PACKAGES) -> dict[str, Path]:
    """Dotted name -> file, for every ``.py`` under ``root/<package>`` (``__init__.py`` is the
    package itself)."""
    out = {}
    for pkg in packages:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _enclosing(name: str) -> list[str]:
    """``a.b.c`` -> ``[a, a.b]``."""
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def _is_package(name: str, mods: dict[str, Path]) -> bool:
    return mods[name].name == "__init__.py"


def targets(node: ast.Import | ast.ImportFrom, here: str, mods: dict[str, Path]) -> set[str]:
    """The project modules that the statement `node` of module `here` runs (see the module
    docstring)."""
    named, implied = set(), set()
    if isinstance(node, ast.Import):
        for a in node.names:  # ``import a.b.c`` runs a, a.b and a.b.c
            found = [n for n in [*_enclosing(a.name), a.name] if n in mods]
            if found:
                named.add(found[-1])
                implied.update(found[:-1])
    else:
        if node.level:  # relative: against the package of `here` (`here` if a package)
            pkg = here if _is_package(here, mods) else here.rpartition(".")[0]
            pkg = ".".join(pkg.split(".")[: len(pkg.split(".")) - node.level + 1])
            base = f"{pkg}.{node.module}" if node.module else pkg
        else:
            base = node.module or ""
        subs = {f"{base}.{a.name}" for a in node.names}
        named |= subs & mods.keys()
        if base in mods:  # a name that is no submodule is read from base itself
            (named if subs - mods.keys() else implied).add(base)
        implied.update(n for n in _enclosing(base) if n in mods)
    around = {*_enclosing(here), *([here] if _is_package(here, mods) else [])}
    return (named | (implied - around)) - {here}


def graph(root: Path = ROOT, packages=PACKAGES) -> tuple[dict[str, set[str]], list[str]]:
    """Import edges between the modules (every import statement, at module level or not),
    and where a neonav_jax function imports a project module."""
    mods = modules(root, packages)
    edges, hidden = {m: set() for m in mods}, set()
    for mod, path in mods.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                edges[mod] |= targets(node, mod, mods)
        if mod.split(".")[0] != "neonav_jax":
            continue
        for fn in ast.walk(tree):
            if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                for node in ast.walk(fn):
                    if isinstance(node, ast.Import | ast.ImportFrom) and targets(node, mod, mods):
                        hidden.add(f"{path.relative_to(root)}:{node.lineno}")
    return edges, sorted(hidden)


def _components(edges: dict[str, set[str]]) -> list[set[str]]:
    """Strongly connected components (Tarjan)."""
    index, low, on, stack, comps = {}, {}, set(), [], []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while v not in comp:
                comp.add(stack.pop())
            on.difference_update(comp)
            comps.append(comp)

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return comps


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """One cycle ``[a, ..., a]`` per group of modules that import each other: the shortest
    through the group's first module by name."""
    out = []
    for comp in _components(edges):
        if len(comp) < 2:
            continue
        start = min(comp)
        prev, queue = {start: None}, collections.deque([start])
        while queue:
            v = queue.popleft()
            if start in edges[v]:
                path = [v]
                while prev[path[-1]] is not None:
                    path.append(prev[path[-1]])
                out.append([*reversed(path), start])
                break
            for w in sorted(edges[v] & comp):
                if w not in prev:
                    prev[w] = v
                    queue.append(w)
    return sorted(out)


def _message(found: list[list[str]]) -> str:
    return "import cycle(s): " + "; ".join(" -> ".join(c) for c in found)


def test_the_graph_sees_the_known_edges():
    edges, _ = graph()
    assert "neonav_jax.train.loop" in edges["neonav_jax.train.imitation.learner"]
    assert "neonav_jax.evaluation.workdir" in edges["neonav_jax.trainers"]
    # a lazy import, and a package's __init__ run by the import of its module
    assert "experiments.reproduce.stages" in edges["experiments.reproduce.__main__"]
    assert "neonav_jax.train" in edges["experiments.reproduce.stages"]
    assert "neonav_jax" in edges["experiments.reproduce.stages"]
    rl = edges["neonav_jax.train.actor_critic.rl"]
    assert "neonav_jax.tables" in rl  # another package's __init__, run by its module's import
    assert "neonav_jax.train" not in rl  # an ancestor of its own package


def test_no_import_cycle():
    edges, _ = graph()
    found = cycles(edges)
    assert not found, _message(found)


def test_a_planted_cycle_is_named():
    edges, _ = graph()
    edges = {k: set(v) for k, v in edges.items()}
    edges["neonav_jax.evaluation"].add("experiments.reproduce.stages")
    found = cycles(edges)
    assert len(found) == 1, found
    cycle = found[0]
    assert cycle[0] == cycle[-1] and "experiments.reproduce.stages" in cycle
    assert "neonav_jax.evaluation" in cycle
    assert all(b in edges[a] for a, b in zip(cycle, cycle[1:], strict=False))


def test_relative_imports_and_package_inits(tmp_path):
    """On a small tree: relative imports at each level resolve, a package's __init__ is an
    edge of a module importing from the package, and a cycle through one is found."""
    files = {
        "neonav_jax/__init__.py": "",
        "neonav_jax/a/__init__.py": "from .x import f\n",
        "neonav_jax/a/x.py": "from ..b import y\n",
        "neonav_jax/b/__init__.py": "",
        "neonav_jax/b/y.py": "def g():\n    from neonav_jax.a import f\n",
        "experiments/__init__.py": "",
        "experiments/run.py": "import neonav_jax.b.y\nfrom . import run as again\n",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(textwrap.dedent(text))
    edges, hidden = graph(tmp_path)
    assert edges["neonav_jax.a"] == {"neonav_jax.a.x"}
    assert edges["neonav_jax.a.x"] == {"neonav_jax.b", "neonav_jax.b.y"}
    assert edges["neonav_jax.b.y"] == {"neonav_jax.a"}  # f is read from a's __init__
    assert edges["experiments.run"] == {"neonav_jax", "neonav_jax.b", "neonav_jax.b.y"}
    assert hidden == ["neonav_jax/b/y.py:2"]
    assert cycles(edges) == [["neonav_jax.a", "neonav_jax.a.x", "neonav_jax.b.y", "neonav_jax.a"]]


def test_no_project_import_inside_a_neonav_jax_function():
    _, hidden = graph()
    assert not hidden, "move these imports to the module top: " + ", ".join(hidden)


def test_no_render_module_reaches_a_module_the_render_key_leaves_out():
    """`render_cache` keys rendered tables by the source of the modules a render reads, less
    `_NOT_RENDERING`: a rendering module that came to import one of those (directly or not)
    would be served stale tables after an edit to it."""
    from neonav_jax.env import render_cache

    edges, _ = graph()
    name = lambda f: ".".join(f.relative_to(ROOT).with_suffix("").parts)  # noqa: E731
    rendering = {name(f).removesuffix(".__init__") for f in render_cache.code_files()}
    left_out = {
        "neonav_jax." + p.removesuffix(".py").replace("/", ".") for p in render_cache._NOT_RENDERING
    }
    assert left_out <= set(edges) and rendering <= set(edges)
    seen, todo = set(), list(rendering)
    while todo:  # everything the rendering modules import, transitively
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(edges[m])
    assert not seen & left_out, sorted(seen & left_out)
    # the check sees such an import: features.py itself reaches views.py
    assert "neonav_jax.tables.views" in edges["neonav_jax.tables.features"]
