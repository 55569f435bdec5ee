"""The package tree is the pipeline: each part of neonav_jax/ imports only the parts below it
(docs/interfaces.md, "Module layers"). The layers, lowest first:

    cli, config  <  scenes  <  env  <  models, losses, options  <  tables, rollouts
      <  train (the trainers' core), evaluation  <  train.imitation
      <  train.actor_critic, train.sweeps  <  trainers, evaluate

Parts of one layer import none of each other; each trainer (a subpackage of train/) is a part
of its own. Read with `ast` (test_import_graph's graph: every import statement, lazy ones
too), so nothing is imported."""

from __future__ import annotations

from test_import_graph import graph

LAYERS = (
    ("cli", "config"),  # the command lines' shared parser; config files, overrides, checks
    ("scenes",),
    ("env",),
    ("models", "losses", "options"),  # options: the run config decoded (typed structs)
    ("tables", "rollouts"),  # views, encoder, features, worlds; episodes of a policy
    ("train", "evaluation"),  # the trainers' shared core; tables of a policy, run folders
    ("train.imitation",),
    ("train.actor_critic", "train.sweeps"),  # both build on the imitation learners' world
    ("trainers", "evaluate"),  # the entries that take any run folder
)
LEVEL = {part: i for i, parts in enumerate(LAYERS) for part in parts}
TRAINERS = ("imitation", "actor_critic", "sweeps")  # train/'s subpackages


def part(module: str) -> str | None:
    """``neonav_jax.train.loop`` -> ``train``, ``neonav_jax.train.imitation.trainer`` ->
    ``train.imitation``; None outside neonav_jax's parts."""
    names = module.split(".")
    if names[0] != "neonav_jax" or len(names) < 2:
        return None
    if names[1] == "train" and len(names) > 2 and names[2] in TRAINERS:
        return f"train.{names[2]}"
    return names[1]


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
    """The check can fail: the imports this tree was cut to remove (the encoder running the
    imitation trainer, workdir evaluation importing the baselines), an env module importing
    the trainers' core, models importing losses (one layer), and a trainer importing its
    peer are each named."""
    edges, _ = graph()
    edges = {k: set(v) for k, v in edges.items()}
    edges["neonav_jax.tables.encoder"].add("neonav_jax.train.imitation.learner")
    edges["neonav_jax.evaluation.workdir"].add("neonav_jax.train.actor_critic.baselines")
    edges["neonav_jax.env.core"].add("neonav_jax.train.loop")
    edges["neonav_jax.models.neonav"].add("neonav_jax.losses")
    edges["neonav_jax.train.sweeps.sweep"].add("neonav_jax.train.actor_critic.rl")
    assert violations(edges) == [
        "neonav_jax.env.core -> neonav_jax.train.loop",
        "neonav_jax.evaluation.workdir -> neonav_jax.train.actor_critic.baselines",
        "neonav_jax.models.neonav -> neonav_jax.losses",
        "neonav_jax.tables.encoder -> neonav_jax.train.imitation.learner",
        "neonav_jax.train.sweeps.sweep -> neonav_jax.train.actor_critic.rl",
    ]
