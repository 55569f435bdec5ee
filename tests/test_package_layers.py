"""The package tree is the pipeline: each part of neonav_jax/ imports only the parts below it
(docs/interfaces.md, "Module layers"). The layers, lowest first:

    cli  <  scenes  <  env  <  models, losses  <  rollouts  <  train  <  evaluate, video

Parts of one layer import none of each other. Read with `ast` (test_import_graph's graph:
every import statement, lazy ones too), so nothing is imported."""

from __future__ import annotations

from test_import_graph import graph

LAYERS = (
    ("cli",),  # the command lines' shared parser
    ("scenes",),
    ("env",),
    ("models", "losses"),
    ("rollouts",),
    ("train",),
    ("evaluate", "video"),
)
LEVEL = {part: i for i, parts in enumerate(LAYERS) for part in parts}


def part(module: str) -> str | None:
    """``neonav_jax.train.loop`` -> ``train``; None outside neonav_jax's parts."""
    names = module.split(".")
    return names[1] if names[0] == "neonav_jax" and len(names) > 1 else None


def violations(edges: dict[str, set[str]]) -> list[str]:
    """``"a -> b"`` for every import of a part at the same or a higher layer than its own."""
    out = []
    for a, targets in sorted(edges.items()):
        pa = part(a)
        for b in sorted(targets):
            pb = part(b)
            if pa is None or pb is None or pa == pb:
                continue
            if LEVEL[pb] >= LEVEL[pa]:
                out.append(f"{a} -> {b}")
    return out


def test_every_part_has_a_layer():
    edges, _ = graph()
    parts = {part(m) for m in edges} - {None}
    assert parts == set(LEVEL), f"parts without a layer: {parts - set(LEVEL)}"


def test_no_import_runs_up_a_layer():
    edges, _ = graph()
    found = violations(edges)
    assert not found, "imports against the layer order: " + "; ".join(found)


def test_a_planted_upward_import_is_named():
    """The check can fail: an env module importing the trainers, or models importing losses
    (one layer), is named."""
    edges, _ = graph()
    edges = {k: set(v) for k, v in edges.items()}
    edges["neonav_jax.env.views"].add("neonav_jax.train.loop")
    edges["neonav_jax.models.neonav"].add("neonav_jax.losses")
    assert violations(edges) == [
        "neonav_jax.env.views -> neonav_jax.train.loop",
        "neonav_jax.models.neonav -> neonav_jax.losses",
    ]
